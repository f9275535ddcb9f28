"""The report's plots: heading error against reference heading, per pose, before and after calibration.

Made with matplotlib (no display) as SVG inlined in the HTML, so a report is
one self-contained file. The sample clouds are rasterised inside the SVG
(small files); limit lines, bands and legends stay vector elements with ids
(``max-error-limit``, ``rmse-band``, ``legend``), which a browser, a test or
a screen reader can find.
"""

from __future__ import annotations

import io

import numpy as np


def inline_svg(fig) -> str:
    """The figure as inline SVG markup, to embed in a page (reports, gauge studies)."""
    import matplotlib
    buf = io.StringIO()
    # text stays text (searchable, accessible); fixed ids and no date: the same data gives the same bytes
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "compass-eol"}):
        fig.savefig(buf, format="svg", dpi=90, metadata={"Date": None})
    import matplotlib.pyplot as plt
    plt.close(fig)
    svg = buf.getvalue()
    return svg[svg.index("<svg"):]


#: Figure margins, inches. Fixed, not bbox_inches="tight": that draws every figure twice to measure it,
#: half of a report's plotting time, and these figures' layout is known.
MARGINS_IN = {"left": 0.8, "right": 0.15, "top": 0.65, "bottom": 0.5, "between_columns": 0.85, "between_rows": 0.12}


def _margins(width_in: float, height_in: float, nrows: int, ncols: int) -> dict:
    """gridspec_kw for MARGINS_IN on a figure of this size."""
    m = MARGINS_IN
    ax_w = (width_in - m["left"] - m["right"] - (ncols - 1) * m["between_columns"]) / ncols
    ax_h = (height_in - m["top"] - m["bottom"] - (nrows - 1) * m["between_rows"]) / nrows
    return {"left": m["left"] / width_in, "right": 1 - m["right"] / width_in, "top": 1 - m["top"] / height_in,
            "bottom": m["bottom"] / height_in, "wspace": m["between_columns"] / ax_w,
            "hspace": m["between_rows"] / ax_h}


def _axes(nrows: int, title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    size = (10, 2.2 * nrows + 0.6)
    fig, ax = plt.subplots(nrows, 2, figsize=size, squeeze=False, sharex=True,
                           gridspec_kw=_margins(*size, nrows, 2))
    fig.suptitle(title, fontsize=11)
    for a, t in zip(ax[0], ("static", "dynamic"), strict=False):
        a.set_title(t, fontsize=10)
    for a in ax[-1]:
        a.set_xlabel("reference heading (deg)")
        a.set_xlim(0, 360)
        a.set_xticks(range(0, 361, 90))
    return fig, ax


def _a(series: dict, key: str) -> np.ndarray:
    return np.asarray(series[key])


def calibration_plot(series: dict, pose_names: list[str] | None = None) -> str | None:
    """Before (raw, uncorrected) and after (the fitted model) on the calibration data."""
    if not series or not series.get("pose"):
        return None
    pose, seg, heading = _a(series, "pose"), _a(series, "segment"), _a(series, "ref_heading")
    before, after = _a(series, "before_deg"), _a(series, "after_deg")
    poses = np.unique(pose)
    fig, ax = _axes(len(poses), f"calibration data: heading error before and after the {series.get('method')} model")
    for row, p in enumerate(poses):
        for col, sg in enumerate(("static", "dynamic")):
            m = np.flatnonzero((pose == p) & (seg == sg))
            a = ax[row][col]
            a.plot(heading[m], before[m], ".", ms=1.5, color="0.6", label="before (raw)", rasterized=True)
            a.plot(heading[m], after[m], ".", ms=1.5, color="tab:blue", label="after", rasterized=True)
            a.axhline(0, color="k", lw=0.5)
            name = pose_names[p] if pose_names and p < len(pose_names) else f"pose {p}"
            a.set_ylabel(f"{name}\nerror (deg)", fontsize=8)
            a.tick_params(labelsize=7)
    ax[0][1].legend(fontsize=7, markerscale=6, loc="upper right").set_gid("legend")
    return inline_svg(fig)


def verification_plot(series: dict, measurements: list[dict]) -> str | None:
    """The unit's own calibrated heading against the reference, per verification pose.

    Single samples are held to the max-error limits (drawn as red lines); an RMSE limit holds for the
    RMS of a segment, not for a sample, so the segment's own RMS is drawn as a band and the limit is
    named in the legend beside it."""
    if not series or not series.get("pose"):
        return None
    pose, seg = _a(series, "pose"), _a(series, "segment")
    names = list(series.get("pose_names", []))
    by = {m["name"]: m for m in measurements}
    fig, ax = _axes(len(np.unique(pose)), "verification: the unit's own heading error")
    for row, p in enumerate(np.unique(pose)):
        for col, sg in enumerate(("static", "dynamic")):
            m = np.flatnonzero((pose == p) & (seg == sg))
            a = ax[row][col]
            _segment(a, _a(series, "ref_heading")[m], _a(series, "error_deg")[m], by.get(f"{sg}_heading_rmse"),
                     by.get(f"{sg}_heading_max_error"))
            name = names[p] if p < len(names) else f"pose {p}"
            a.set_ylabel(f"{name}\nerror (deg)", fontsize=8)
            a.tick_params(labelsize=7)
            a.legend(fontsize=6, markerscale=6, loc="upper right").set_gid("legend")
    return inline_svg(fig)


def _segment(a, heading: np.ndarray, err: np.ndarray, rmse_lim: dict | None, max_lim: dict | None) -> None:
    a.plot(heading, err, ".", ms=1.5, color="tab:green", label="samples", rasterized=True)
    if len(err):
        rms = float(np.sqrt(np.mean(err ** 2)))
        lim = f" (limit {rmse_lim['high']:g})" if rmse_lim and rmse_lim.get("high") is not None else ""
        a.axhspan(-rms, rms, color="tab:blue", alpha=0.15, label=f"+-RMSE {rms:.2f} deg{lim}").set_gid("rmse-band")
    if max_lim and max_lim.get("high") is not None:
        h = max_lim["high"]
        a.axhline(h, color="tab:red", lw=0.9, ls="--", label=f"max-error limit +-{h:g} deg").set_gid("max-error-limit")
        a.axhline(-h, color="tab:red", lw=0.9, ls="--").set_gid("max-error-limit")
    a.axhline(0, color="k", lw=0.5)


def raw_plot(series: dict | None) -> str | None:
    """Each raw magnetometer axis against the field the reference attitude predicts for it (FAIL and
    ERROR runs): a dead or swapped axis, a huge offset, a wrong scale are seen at a glance."""
    if not series or not series.get("t"):
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(3, 1, figsize=(10, 6), sharex=True, gridspec_kw=_margins(10, 6, 3, 1))
    fig.suptitle("raw magnetometer against the field the reference predicts", fontsize=11)
    t = _a(series, "t")
    for i, a in enumerate(ax):
        xyz = "xyz"[i]
        a.plot(t, _a(series, f"expected_{xyz}"), color="0.5", lw=0.8, label="expected from the reference")
        a.plot(t, _a(series, f"mag_{xyz}"), ".", ms=1.2, color="tab:purple", label="raw (unit)", rasterized=True)
        a.set_ylabel(f"mag {xyz} (uT)", fontsize=8)
        a.tick_params(labelsize=7)
    ax[0].legend(fontsize=7, markerscale=6, loc="upper right").set_gid("legend")
    ax[-1].set_xlabel("time (s)")
    return inline_svg(fig)


def golden_trend_plot(doc: dict) -> str | None:
    """A golden unit's figures over its checks on the station (earlier ones and this one), each against its
    baseline and tolerance band: the stability of the fixture at a glance."""
    golden, hist = doc.get("golden") or {}, doc.get("golden_history") or []
    if not golden or not hist:
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = list(golden)
    size = (10, 1.6 * len(names) + 0.8)
    fig, axes = plt.subplots(len(names), 1, figsize=size, squeeze=False, sharex=True)
    n = np.arange(1, len(hist) + 2)
    for a, name in zip(axes[:, 0], names, strict=True):
        f = golden[name]
        y = [h["values"].get(name, np.nan) for h in hist] + [f["value"] if f["value"] is not None else np.nan]
        a.axhspan(f["expected"] - f["tolerance"], f["expected"] + f["tolerance"], color="0.9")
        a.axhline(f["expected"], color="green", lw=1)
        a.plot(n, np.asarray(y, float), "o-", ms=3, lw=0.8)
        a.plot(n[-1], y[-1], "o", ms=7, mfc="none", color="red" if f["outcome"] != "PASS" else "green")
        a.set_ylabel(name, fontsize=7)
    axes[-1, 0].set_xlabel("golden check (this one last)")
    fig.suptitle("golden unit: each figure over its checks, with its baseline and tolerance band", fontsize=10)
    return inline_svg(fig)
