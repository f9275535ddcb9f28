"""Multi-position calibration: h = A v + c (12 parameters) on static samples.

The reference attitude predicts the field in body axes; a linear least-squares
fit against it recovers hard iron, soft iron, scale and misalignment.
"""

from __future__ import annotations

import numpy as np

from .dataset import Dataset
from .errors import InsufficientDataError
from .field import LocalField
from .frames import body_field

#: The predicted static field directions must vary by at least this fraction of
#: the intensity on every axis, or the 12 parameters are not all determined.
MIN_DIRECTION_SPREAD = 0.05


def reference_field(ds: Dataset, fld: LocalField) -> np.ndarray:
    """Body-frame field the reference attitude predicts for every sample, (n, 3) uT."""
    return body_field(ds.ref_heading, ds.ref_pitch, ds.ref_roll, fld.intensity_uT, fld.inclination_deg)


def check_static_spread(ds: Dataset, h_ref: np.ndarray, fld: LocalField) -> None:
    st = ds.static
    if st.sum() < 24:
        raise InsufficientDataError(f"{ds.source}: {int(st.sum())} static samples; the 12-parameter map "
                                    "needs at least 24")
    hs = h_ref[st] - h_ref[st].mean(axis=0)
    sv = np.linalg.svd(hs / np.sqrt(len(hs)), compute_uv=False)
    if sv[-1] < MIN_DIRECTION_SPREAD * fld.intensity_uT:
        raise InsufficientDataError(
            f"{ds.source}: static samples do not span three field directions (smallest spread "
            f"{sv[-1]:.2f} uT of {fld.intensity_uT:.1f} uT); add tilted poses or static points around the turn")


def fit_multiposition(ds: Dataset, fld: LocalField) -> tuple[np.ndarray, np.ndarray, dict]:
    """Return (A, c, diagnostics) minimising sum ||h_ref - A v - c||^2 over static samples."""
    h_ref = reference_field(ds, fld)
    check_static_spread(ds, h_ref, fld)
    st = ds.static
    x = np.column_stack([ds.mag[st], np.ones(st.sum())])
    scale = np.r_[np.abs(ds.mag[st]).max(axis=0), 1.0]
    theta, *_ = np.linalg.lstsq(x / scale, h_ref[st], rcond=None)
    theta /= scale[:, None]
    return theta[:3].T.copy(), theta[3].copy(), {"condition_number": float(np.linalg.cond(x / scale))}
