"""The data a report plots, thinned and carried in the record, so the report follows the record.

A record stored in the line database can be rendered on any machine of the
line with its plots: each series keeps at most MAX_POINTS samples per pose
and segment (evenly spaced, values rounded to 0.001), about 8 bytes of JSON
a number. Calibration: poses x 2 x MAX_POINTS x 5 numbers (quick.toml 115 kB,
five_pose.toml about 190 kB, the 24-pose maximum 1.4 MB); verification likewise
with 4 numbers (30 kB a pose); the raw series (2.5 x MAX_POINTS x 7 numbers, 90 kB) is kept
only for a FAIL or ERROR. The station's own report is drawn from the same
series, so both are the same report.
"""

from __future__ import annotations

import numpy as np

#: Samples kept per pose and segment of a series.
MAX_POINTS = 600
SEGMENTS = ("static", "dynamic")


def _thin(pose: np.ndarray, segment: np.ndarray) -> np.ndarray:
    keep = []
    for p in np.unique(pose):
        for seg in SEGMENTS:
            m = np.flatnonzero((pose == p) & (segment == seg))
            keep.append(m[np.linspace(0, len(m) - 1, min(len(m), MAX_POINTS)).astype(int)] if len(m) else m)
    return np.sort(np.concatenate(keep)) if keep else np.zeros(0, int)


def _pack(keep: np.ndarray, **cols) -> dict:
    out = {}
    for k, v in cols.items():
        v = np.asarray(v)[keep]
        out[k] = v.tolist() if v.dtype.kind in "iUSO" else np.round(v.astype(float), 3).tolist()
    return out


def verification_series(vs, pose_names: list[str]) -> dict:
    """The unit's own heading error against the reference heading, per verification pose and segment."""
    keep = _thin(vs.pose, vs.segment)
    return {"pose_names": list(pose_names), **_pack(keep, pose=vs.pose.astype(int), segment=vs.segment.astype(str),
                                                      ref_heading=vs.ref_heading, error_deg=vs.error)}


def calibration_series(ds, params) -> dict:
    """Heading error before (raw) and after the fitted model on the calibration data."""
    from compass_eol.calibration.frames import tilt_compensated_heading, wrap180
    from compass_eol.calibration.metrics import heading_error
    before = wrap180(tilt_compensated_heading(ds.mag, ds.acc) - ds.ref_heading)
    after = heading_error(ds, params)
    keep = _thin(ds.pose, ds.segment)
    return {"method": params.method, **_pack(keep, pose=ds.pose.astype(int), segment=ds.segment.astype(str),
                                             ref_heading=ds.ref_heading, before_deg=before, after_deg=after)}


def raw_series(ds) -> dict | None:
    """Each raw magnetometer axis and the field the reference attitude predicts for it, over time."""
    from compass_eol.calibration.multiposition import reference_field
    if ds.field is None:
        return None
    expected = reference_field(ds, ds.field)
    keep = np.unique(np.linspace(0, len(ds) - 1, min(len(ds), int(2.5 * MAX_POINTS))).astype(int))
    return _pack(keep, t=ds.t, mag_x=ds.mag[:, 0], mag_y=ds.mag[:, 1], mag_z=ds.mag[:, 2],
                 expected_x=expected[:, 0], expected_y=expected[:, 1], expected_z=expected[:, 2])
