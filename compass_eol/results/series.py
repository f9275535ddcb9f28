"""The data a report plots, thinned and carried in the record, so the report follows the record.

A record stored in the line database can be rendered on any machine of the
line with its plots: each series keeps at most CALIBRATION_POINTS (calibration)
or VERIFICATION_POINTS (verification) samples per pose and segment, evenly
spaced, each number rounded to its SERIES_STEPS step: what the report's plots
can show (docs/results.md, "Plot series: the precision kept"). The raw series
(2.5 x MAX_POINTS samples of 7 numbers) is kept only for a FAIL or ERROR. The
station's own report is drawn from the same series, so both are the same report.
"""

from __future__ import annotations

import numpy as np

#: Samples kept per pose and segment of a series.
MAX_POINTS = 600
#: Of the calibration series (before and after the fit, drawn only as clouds beside each other; no study reads
#: them), since schema 9: a cloud of 100 points shows the same spread and shape (docs/results.md).
CALIBRATION_POINTS = 100
#: Of the verification series: 300, 1 in 3 of a 30 s dwell at 30 Hz, against about 370 px of heading axis.
VERIFICATION_POINTS = 300
SEGMENTS = ("static", "dynamic")
#: The step each column's numbers are rounded to (docs/results.md, "Plot series: the precision kept"): what the
#: report's plots can show, a fraction of a pixel of their axes at 90 dpi. The store keeps exactly these
#: (results/series_codec.py); a column not named is rounded to DEFAULT_STEP.
SERIES_STEPS = {"ref_heading": 0.1, "error_deg": 0.01, "before_deg": 0.01, "after_deg": 0.01, "t": 0.01,
                **{f"{k}_{xyz}": 0.01 for k in ("mag", "expected") for xyz in "xyz"}}
DEFAULT_STEP = 0.001


def _thin(pose: np.ndarray, segment: np.ndarray, points: int = MAX_POINTS) -> np.ndarray:
    keep = []
    for p in np.unique(pose):
        for seg in SEGMENTS:
            m = np.flatnonzero((pose == p) & (segment == seg))
            keep.append(m[np.linspace(0, len(m) - 1, min(len(m), points)).astype(int)] if len(m) else m)
    return np.sort(np.concatenate(keep)) if keep else np.zeros(0, int)


def _pack(keep: np.ndarray, **cols) -> dict:
    out = {}
    for k, v in cols.items():
        v = np.asarray(v)[keep]
        step = SERIES_STEPS.get(k, DEFAULT_STEP)
        out[k] = v.tolist() if v.dtype.kind in "iUSO" else np.round(np.round(v.astype(float) / step) * step,
                                                                       max(0, -int(np.floor(np.log10(step))))).tolist()
    return out


def verification_series(vs, pose_names: list[str]) -> dict:
    """The unit's own heading error against the reference heading, per verification pose and segment."""
    keep = _thin(vs.pose, vs.segment, VERIFICATION_POINTS)
    return {"pose_names": list(pose_names), **_pack(keep, pose=vs.pose.astype(int), segment=vs.segment.astype(str),
                                                      ref_heading=vs.ref_heading, error_deg=vs.error)}


def calibration_series(ds, params) -> dict:
    """Heading error before (raw) and after the fitted model on the calibration data."""
    from compass_eol.calibration.frames import tilt_compensated_heading, wrap180
    from compass_eol.calibration.metrics import heading_error
    before = wrap180(tilt_compensated_heading(ds.mag, ds.acc) - ds.ref_heading)
    after = heading_error(ds, params)
    keep = _thin(ds.pose, ds.segment, CALIBRATION_POINTS)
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
