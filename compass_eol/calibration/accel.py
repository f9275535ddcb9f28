"""Linear accelerometer correction from static samples against the reference gravity direction.

Tilt errors feed straight into heading: at inclination I a tilt error e gives
up to tan(I) e of heading, so the accelerometer is corrected before tilt
compensation in every method.
"""

from __future__ import annotations

import numpy as np

from .dataset import Dataset
from .errors import InsufficientDataError
from .frames import body_specific_force, tilt_from_accel
from .model import AccelCorrection

#: The static samples must tilt at least this far apart (deg) on both axes to
#: separate the accelerometer's scale from its bias.
MIN_TILT_SPREAD_DEG = 10.0


def fit_accel(ds: Dataset) -> AccelCorrection:
    """Least-squares f_ref = A f_raw + c over the static samples.

    .. math:: \\min_{A, c} \\sum_k \\| f^{ref}_k - A f_k - c \\|^2,
              \\quad f^{ref} = C_{nb}^T (0, 0, -g)

    Raises InsufficientDataError when the static samples do not tilt on both axes.
    """
    st = ds.static
    if st.sum() < 20:
        raise InsufficientDataError(f"{ds.source}: {int(st.sum())} static samples; the accelerometer "
                                    "correction needs at least 20")
    pitch, roll = ds.ref_pitch[st], ds.ref_roll[st]
    spread = min(np.ptp(pitch), np.ptp(roll))
    if spread < MIN_TILT_SPREAD_DEG:
        raise InsufficientDataError(
            f"{ds.source}: static samples span {np.ptp(pitch):.1f} deg of pitch and {np.ptp(roll):.1f} deg "
            f"of roll; the calibration needs at least {MIN_TILT_SPREAD_DEG:g} deg on both (tilted poses)")
    target = body_specific_force(pitch, roll)
    x = np.column_stack([ds.acc[st], np.ones(st.sum())])
    theta, *_ = np.linalg.lstsq(x, target, rcond=None)
    return AccelCorrection(A=theta[:3].T.copy(), c=theta[3].copy())


def tilt_residual_deg(ds: Dataset, corr: AccelCorrection) -> float:
    """RMS of (pitch, roll) after correction against the reference on static samples, deg."""
    st = ds.static
    p, r = tilt_from_accel(corr.apply(ds.acc[st]))
    return float(np.sqrt(np.mean(np.concatenate([p - ds.ref_pitch[st], r - ds.ref_roll[st]]) ** 2)))
