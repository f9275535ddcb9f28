"""The report's plots: heading error against reference heading, per pose, before and after calibration.

Made with matplotlib's Agg backend (no display) and embedded in the HTML as
PNG data URIs, so a report is one self-contained file.
"""

from __future__ import annotations

import base64
import io
from pathlib import Path

import numpy as np


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    import matplotlib.pyplot as plt
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _axes(nrows: int, title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(nrows, 2, figsize=(10, 2.2 * nrows + 0.6), squeeze=False, sharex=True)
    fig.suptitle(title, fontsize=11)
    for a, t in zip(ax[0], ("static", "dynamic")):
        a.set_title(t, fontsize=10)
    for a in ax[-1]:
        a.set_xlabel("reference heading (deg)")
        a.set_xlim(0, 360)
        a.set_xticks(range(0, 361, 90))
    return fig, ax


def calibration_plot(run_dir: Path, pose_names: list[str] | None = None) -> str | None:
    """Before (raw, uncorrected) and after (the fitted model) on the calibration data."""
    from calibration.dataset import read_csv
    from calibration.frames import tilt_compensated_heading, wrap180
    from calibration.metrics import heading_error
    from calibration.model import ArxParams

    csv, params = run_dir / "calibration.csv", run_dir / "params.json"
    if not csv.exists() or not params.exists():
        return None
    ds = read_csv(csv)
    p = ArxParams.load(params)
    before = wrap180(tilt_compensated_heading(ds.mag, ds.acc) - ds.ref_heading)
    after = heading_error(ds, p)
    poses = ds.poses
    fig, ax = _axes(len(poses), f"calibration data: heading error before and after the {p.method} model")
    for row, pose in enumerate(poses):
        for col, seg in enumerate(("static", "dynamic")):
            m = np.flatnonzero((ds.pose == pose) & (ds.segment == seg))
            m = m[::max(1, len(m) // 1500)]          # enough points to see the curve; keeps the report quick
            a = ax[row][col]
            a.plot(ds.ref_heading[m], before[m], ".", ms=1.5, color="0.6", label="before (raw)")
            a.plot(ds.ref_heading[m], after[m], ".", ms=1.5, color="tab:blue", label="after")
            a.axhline(0, color="k", lw=0.5)
            name = pose_names[pose] if pose_names and pose < len(pose_names) else f"pose {pose}"
            a.set_ylabel(f"{name}\nerror (deg)", fontsize=8)
            a.tick_params(labelsize=7)
    ax[0][1].legend(fontsize=7, markerscale=6, loc="upper right")
    return _png(fig)


def verification_plot(run_dir: Path, limits: dict[str, float]) -> str | None:
    """The unit's own calibrated heading against the reference, per verification pose."""
    f = run_dir / "verification_errors.npz"
    if not f.exists():
        return None
    d = np.load(f, allow_pickle=False)
    if "ref_heading" not in d:
        return None
    names = list(d["pose_names"]) if "pose_names" in d else []
    poses = np.unique(d["pose"])
    fig, ax = _axes(len(poses), "verification: the unit's own heading error")
    for row, pose in enumerate(poses):
        for col, seg in enumerate(("static", "dynamic")):
            m = np.flatnonzero((d["pose"] == pose) & (d["segment"] == seg))
            m = m[::max(1, len(m) // 1500)]
            a = ax[row][col]
            a.plot(d["ref_heading"][m], d["error_deg"][m], ".", ms=1.5, color="tab:green")
            lim = limits.get(f"{seg}_heading_rmse")
            if lim is not None:
                for s in (-1, 1):
                    a.axhline(s * lim, color="tab:red", lw=0.8, ls="--")
            a.axhline(0, color="k", lw=0.5)
            name = names[pose] if pose < len(names) else f"pose {pose}"
            a.set_ylabel(f"{name}\nerror (deg)", fontsize=8)
            a.tick_params(labelsize=7)
    return _png(fig)
