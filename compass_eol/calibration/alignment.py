"""Time alignment of the reference stream to the compass's samples.

The reference's attitude reaches the station late or early by a constant
delay d (its filter latency, transport, a missing sync wire). A heading
error from d is omega x d: 20 ms at 60 deg/s is 1.2 deg. The delay is
estimated from the tilt moves between poses, through the compass's
accelerometer: the magnetometer cannot tell a stream delay from its own lag
(at the turn's low frequencies a first-order lag is a delay), but the
accelerometer has no such lag, and tilting changes the gravity it sees. For
each candidate d the reference pitch and roll are resampled at t + d and the
accelerometer's pitch and roll are fitted to them (gain and offset, which
absorb accelerometer bias); the residual is smallest at the true d, and a
parabola through the best grid point and its neighbours gives d to a
fraction of a sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InsufficientDataError
from .frames import tilt_from_accel

#: Tilt rate (deg/s) above which a reference sample counts as "tilting".
TILT_RATE_DPS = 2.0


@dataclass(frozen=True)
class DelayEstimate:
    #: Reference delay, s: the reference sample stamped t + delay describes the attitude at t.
    delay_s: float
    #: Candidate delays (s) and the residual RMS (deg) of each, for reports.
    grid_s: np.ndarray
    residual_deg: np.ndarray
    #: Samples that took part (tilting).
    samples: int

    @property
    def at_edge(self) -> bool:
        """The minimum is at the edge of the search: the true delay may lie outside it."""
        i = int(np.nanargmin(self.residual_deg))
        return i in (0, len(self.grid_s) - 1)


def unwrap_deg(heading: np.ndarray) -> np.ndarray:
    return np.degrees(np.unwrap(np.radians(heading)))


def resample_reference(t_ref: np.ndarray, heading: np.ndarray, pitch: np.ndarray, roll: np.ndarray,
                       t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reference attitude at times t (linear interpolation; heading unwrapped first)."""
    h = np.interp(t, t_ref, unwrap_deg(heading)) % 360.0
    return h, np.interp(t, t_ref, pitch), np.interp(t, t_ref, roll)


def estimate_delay(t: np.ndarray, acc: np.ndarray, t_ref: np.ndarray, ref_pitch: np.ndarray,
                   ref_roll: np.ndarray, max_delay_s: float = 0.1, step_s: float | None = None,
                   min_samples: int = 50) -> DelayEstimate:
    """Delay of the reference behind the compass (s), searched over [-max_delay_s, max_delay_s].

    ``t``/``acc``: compass sample times and raw specific force; ``t_ref`` and the
    angles: the reference on the same clock. Only samples taken while the stage
    tilts (reference tilt rate above 2 deg/s) are used; raises
    InsufficientDataError if there are fewer than ``min_samples`` of them.
    """
    t = np.asarray(t, float)
    if len(t) < max(min_samples, 2):            # no sample rate to search with, let alone a tilt to match
        raise InsufficientDataError(f"time alignment needs {min_samples} samples taken while the stage tilts, "
                                    f"got {len(t)} in all")
    fs = 1.0 / np.median(np.diff(t))
    if not np.isfinite(fs) or fs <= 0:
        raise InsufficientDataError("time alignment: the compass sample times do not advance")
    step = step_s or 0.25 / fs
    grid = np.arange(-max_delay_s, max_delay_s + step / 2, step)
    rate = np.hypot(np.gradient(ref_pitch, t_ref), np.gradient(ref_roll, t_ref))
    moving = np.interp(t, t_ref, rate) > TILT_RATE_DPS
    # widen by the search range so every candidate sees the whole move
    k = int(np.ceil(max_delay_s * fs)) + 1
    moving = np.convolve(moving, np.ones(2 * k + 1), "same") > 0
    sel = moving & (t - max_delay_s >= t_ref[0]) & (t + max_delay_s <= t_ref[-1])
    if sel.sum() < min_samples:
        raise InsufficientDataError(f"time alignment needs {min_samples} samples taken while the stage tilts, "
                                    f"got {int(sel.sum())}")
    p_acc, r_acc = tilt_from_accel(acc[sel])
    y = np.column_stack([p_acc, r_acc])
    res = np.empty(len(grid))
    for i, d in enumerate(grid):
        tk = t[sel] + d
        X = np.column_stack([np.interp(tk, t_ref, ref_pitch), np.interp(tk, t_ref, ref_roll), np.ones(len(tk))])
        coef, *_ = np.linalg.lstsq(X, y, rcond=None)
        res[i] = np.sqrt(np.mean((X @ coef - y) ** 2))
    j = int(np.argmin(res))
    d = grid[j]
    if 0 < j < len(grid) - 1:
        y0, y1, y2 = res[j - 1] ** 2, res[j] ** 2, res[j + 1] ** 2
        den = y0 - 2 * y1 + y2
        if den > 0:
            d += 0.5 * step * (y0 - y2) / den
    return DelayEstimate(float(d), grid, res, int(sel.sum()))
