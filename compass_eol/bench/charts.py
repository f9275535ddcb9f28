"""`compass-eol bench charts`: how fast the drift charts catch a shift, and how often they cry wolf.

Average run length (ARL, in units after the baseline) to the first alarm,
by Monte Carlo on normal data: in control and after a step of 1, 2 and 3
sigma, for rule 1 alone, for Western Electric rules 1-4 and with the moving
range's limit (rule 5, the default set), with the limits
known (a long baseline) and with the 25-unit baseline the station uses by
default. Published values for known limits: rule 1 ARL0 370, ARL(1 sigma)
44; rules 1-4 ARL0 92, ARL(1 sigma) about 10.
"""

from __future__ import annotations

import numpy as np

from compass_eol.quality.charts import chart

SERIES = 400
CAP = 1500


def arl(shift: float, rules, baseline: int, seed: int = 0) -> float:
    rng = np.random.default_rng([seed, int(shift * 10), len(rules), baseline])
    out = []
    for _ in range(SERIES):
        x = np.concatenate([rng.normal(0, 1, baseline), rng.normal(shift, 1, CAP)])
        c = chart("x", x, baseline, rules)
        out.append(c.alarms[0].index - baseline + 1 if c.alarms else CAP)
    return float(np.mean(out))


def run(progress=print) -> tuple[str, bool]:
    rows, ok = [], True
    for rules, label in (((1,), "rule 1"), ((1, 2, 3, 4), "rules 1-4"), ((1, 2, 3, 4, 5), "rules 1-5 (default)")):
        for baseline, blabel in ((1000, "known limits"), (25, "25-unit baseline")):
            vals = [arl(s, rules, baseline) for s in (0.0, 1.0, 2.0, 3.0)]
            progress(f"bench charts: {label}, {blabel}: {vals}")
            rows.append(f"| {label} | {blabel} | " + " | ".join(f"{v:.1f}" for v in vals) + " |")
            if baseline == 1000 and rules == (1, 2, 3, 4):
                ok &= 70 < vals[0] < 120 and vals[3] < 3.0      # the published 92 and about 2
    md = (f"Average run length in units after the baseline ({SERIES} series each, capped at {CAP}); a step in units of "
          "the figure's sigma.\n\n| rules | limits from | in control | 1 sigma | 2 sigma | 3 sigma |\n|---|---|---|---|"
          "---|---|\n" + "\n".join(rows) +
          "\n\nThe simulated units' hard iron is uniform in +-15 uT per axis (sigma 8.7 uT): a magnetised table of "
          "26 uT is a 3-sigma step, caught within about 2 units by rules 1-4; 60 uT (the test's) is about 7 sigma, "
          "caught at the first unit. With limits from only 25 units the limits are themselves uncertain: "
          "the in-control run length moves (here longer for rule 1 alone, shorter for rules 1-4) and varies much "
          "more from one baseline to another; a quality engineer who wants fewer false alarms gives "
          "drift.baseline_units more units or runs fewer rules.")
    return md, ok
