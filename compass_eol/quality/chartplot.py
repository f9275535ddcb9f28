"""An I-MR chart as inline SVG: the individuals with their centre and limits, the moving ranges with theirs,
the screened baseline points, the alarms (active red, acknowledged grey) and where the baseline starts."""

from __future__ import annotations

import numpy as np

from .drift import StationChart


def chart_svg(sc: StationChart) -> str:
    from compass_eol.results.plots import inline_svg
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    c = sc.chart
    x = np.array([r["value"] for r in sc.rows], float)
    n = np.arange(1, x.size + 1)
    fig, (ind, mr) = plt.subplots(2, 1, figsize=(10, 4.2), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    ind.plot(n, x, "o-", ms=3, lw=0.8, color="C0")
    mr.plot(n[1:], np.abs(np.diff(x)), "o-", ms=3, lw=0.8, color="C0")
    if c.centre is not None:
        lo, hi = c.limits()
        for y, style in ((c.centre, "-"), (lo, "--"), (hi, "--")):
            ind.axhline(y, color="green" if style == "-" else "red", ls=style, lw=1)
        mr.axhline(c.mr_bar, color="green", lw=1)
        mr.axhline(c.mr_limit(), color="red", ls="--", lw=1)
        ind.axvspan(c.start + 0.5, c.start + c.baseline + 0.5, color="0.9", zorder=0, label="baseline")
    if c.screened:
        ind.plot(np.array(c.screened) + 1, x[list(c.screened)], "x", color="orange", ms=7, label="screened out")
    active = {a.index for a in c.active}
    for a in c.alarms:
        ind.plot(a.index + 1, x[a.index], "o", ms=7, mfc="none", color="red" if a.index in active else "0.5")
    ind.set_title(f"{c.name}: {c.state}", fontsize=10)
    if c.centre is not None or c.screened:
        ind.legend(fontsize=7, loc="upper left")
    mr.set_xlabel("unit (test order)")
    mr.set_ylabel("MR", fontsize=8)
    return inline_svg(fig)
