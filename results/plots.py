"""The report's plots: heading error against reference heading, per pose, before and after calibration.

Made with matplotlib (no display) as SVG inlined in the HTML, so a report is
one self-contained file. The sample clouds are rasterised inside the SVG
(small files); limit lines, bands and legends stay vector elements with ids
(``max-error-limit``, ``rmse-band``, ``legend``), which a browser, a test or
a screen reader can find.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np


def _png(fig) -> str:
    """The figure as inline SVG markup (the name is kept for its callers: a picture to embed)."""
    import matplotlib
    buf = io.StringIO()
    with matplotlib.rc_context({"svg.fonttype": "none"}):       # text stays text: searchable, accessible
        fig.savefig(buf, format="svg", dpi=90, bbox_inches="tight")
    import matplotlib.pyplot as plt
    plt.close(fig)
    svg = buf.getvalue()
    return svg[svg.index("<svg"):]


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
            a.plot(ds.ref_heading[m], before[m], ".", ms=1.5, color="0.6", label="before (raw)", rasterized=True)
            a.plot(ds.ref_heading[m], after[m], ".", ms=1.5, color="tab:blue", label="after", rasterized=True)
            a.axhline(0, color="k", lw=0.5)
            name = pose_names[pose] if pose_names and pose < len(pose_names) else f"pose {pose}"
            a.set_ylabel(f"{name}\nerror (deg)", fontsize=8)
            a.tick_params(labelsize=7)
    ax[0][1].legend(fontsize=7, markerscale=6, loc="upper right").set_gid("legend")
    return _png(fig)


def verification_plot(run_dir: Path, measurements: list[dict]) -> str | None:
    """The unit's own calibrated heading against the reference, per verification pose.

    Single samples are held to the max-error limits (drawn as red lines); an RMSE limit holds for the
    RMS of a segment, not for a sample, so the segment's own RMS is drawn as a band and the limit is
    named in the legend beside it."""
    f = run_dir / "verification_errors.npz"
    if not f.exists():
        return None
    d = np.load(f, allow_pickle=False)
    if "ref_heading" not in d:
        return None
    names = list(d["pose_names"]) if "pose_names" in d else []
    poses = np.unique(d["pose"])
    by = {m["name"]: m for m in measurements}
    fig, ax = _axes(len(poses), "verification: the unit's own heading error")
    for row, pose in enumerate(poses):
        for col, seg in enumerate(("static", "dynamic")):
            m = np.flatnonzero((d["pose"] == pose) & (d["segment"] == seg))
            a = ax[row][col]
            _segment(a, d["ref_heading"][m], d["error_deg"][m], by.get(f"{seg}_heading_rmse"),
                     by.get(f"{seg}_heading_max_error"))
            name = names[pose] if pose < len(names) else f"pose {pose}"
            a.set_ylabel(f"{name}\nerror (deg)", fontsize=8)
            a.tick_params(labelsize=7)
            a.legend(fontsize=6, markerscale=6, loc="upper right").set_gid("legend")
    return _png(fig)


def _segment(a, heading: np.ndarray, err: np.ndarray, rmse_lim: dict | None, max_lim: dict | None) -> None:
    keep = np.arange(0, len(err), max(1, len(err) // 1500))
    a.plot(heading[keep], err[keep], ".", ms=1.5, color="tab:green", label="samples", rasterized=True)
    if len(err):
        rms = float(np.sqrt(np.mean(err ** 2)))
        lim = f" (limit {rmse_lim['high']:g})" if rmse_lim and rmse_lim.get("high") is not None else ""
        a.axhspan(-rms, rms, color="tab:blue", alpha=0.15, label=f"+-RMSE {rms:.2f} deg{lim}").set_gid("rmse-band")
    if max_lim and max_lim.get("high") is not None:
        h = max_lim["high"]
        a.axhline(h, color="tab:red", lw=0.9, ls="--", label=f"max-error limit +-{h:g} deg").set_gid("max-error-limit")
        a.axhline(-h, color="tab:red", lw=0.9, ls="--").set_gid("max-error-limit")
    a.axhline(0, color="k", lw=0.5)


def raw_plot(run_dir: Path) -> str | None:
    """Each raw magnetometer axis against the field the reference attitude predicts for it (FAIL and
    ERROR runs): a dead or swapped axis, a huge offset, a wrong scale are seen at a glance."""
    from calibration.dataset import read_csv
    from calibration.multiposition import reference_field

    csv = run_dir / "calibration.csv"
    if not csv.exists():
        return None
    ds = read_csv(csv)
    if ds.field is None:
        return None
    expected = reference_field(ds, ds.field)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(3, 1, figsize=(10, 6), sharex=True)
    fig.suptitle("raw magnetometer against the field the reference predicts", fontsize=11)
    keep = np.arange(0, len(ds), max(1, len(ds) // 4000))
    for i, a in enumerate(ax):
        a.plot(ds.t[keep], expected[keep, i], color="0.5", lw=0.8, label="expected from the reference")
        a.plot(ds.t[keep], ds.mag[keep, i], ".", ms=1.2, color="tab:purple", label="raw (unit)", rasterized=True)
        a.set_ylabel(f"mag {'xyz'[i]} (uT)", fontsize=8)
        a.tick_params(labelsize=7)
    ax[0].legend(fontsize=7, markerscale=6, loc="upper right").set_gid("legend")
    ax[-1].set_xlabel("time (s)")
    return _png(fig)
