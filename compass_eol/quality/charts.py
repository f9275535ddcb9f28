"""Individuals and moving-range (I-MR) charts with Western Electric rules: drift of a station across units.

Centre line and sigma come from a baseline period (the first units):
sigma = mean moving range / 1.128. Rules (Western Electric, on the I chart):
1 one point beyond 3 sigma; 2 two of three consecutive beyond 2 sigma on
the same side; 3 four of five beyond 1 sigma on the same side; 4 eight in a
row on the same side of the centre line. Only points after the baseline are
judged. The false-alarm and detection rates of the rules as run here are
measured by ``compass-eol bench charts`` (docs/benchmarks.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

D2 = 1.128
RULES = {1: "one point beyond 3 sigma", 2: "two of three beyond 2 sigma on one side",
         3: "four of five beyond 1 sigma on one side", 4: "eight in a row on one side of the centre"}


@dataclass(frozen=True)
class Alarm:
    rule: int
    index: int                  # the point (0-based, in the series) that completed the rule

    @property
    def text(self) -> str:
        return f"rule {self.rule} ({RULES[self.rule]})"


@dataclass(frozen=True)
class Chart:
    name: str
    n: int
    baseline: int
    centre: float | None
    sigma: float | None
    alarms: tuple[Alarm, ...]

    @property
    def state(self) -> str:
        if self.centre is None:
            return f"baseline: {self.n} of {self.baseline} units"
        if not self.alarms:
            return "in control"
        a = self.alarms[0]
        return f"OUT OF CONTROL: {a.text} at unit {a.index + 1}"

    def limits(self) -> tuple[float, float] | None:
        if self.centre is None:
            return None
        return self.centre - 3 * self.sigma, self.centre + 3 * self.sigma


def chart(name: str, values, baseline: int, rules=(1, 2, 3, 4)) -> Chart:
    x = np.asarray(values, float)
    x = x[np.isfinite(x)]
    if x.size < baseline or baseline < 2:
        return Chart(name, int(x.size), baseline, None, None, ())
    base = x[:baseline]
    centre = float(base.mean())
    sigma = float(np.mean(np.abs(np.diff(base))) / D2)
    if sigma == 0:
        sigma = float(np.finfo(float).eps * max(1.0, abs(centre)))
    z = (x - centre) / sigma
    return Chart(name, int(x.size), baseline, centre, sigma, tuple(_alarms(z, baseline, rules)))


def _alarms(z: np.ndarray, start: int, rules) -> list[Alarm]:
    """Every point from ``start`` on that completes a rule (a window may reach back into the baseline)."""
    out = []
    for i in range(start, z.size):
        for r in rules:
            if _broken(z, i, r):
                out.append(Alarm(r, i))
                break
    return out


def _broken(z: np.ndarray, i: int, rule: int) -> bool:
    if rule == 1:
        return abs(z[i]) > 3
    k, need, level = {2: (3, 2, 2.0), 3: (5, 4, 1.0), 4: (8, 8, 0.0)}[rule]
    if i + 1 < k:
        return False
    w = z[i + 1 - k:i + 1]
    side = np.sign(z[i])
    if side == 0:
        return False
    return int(np.sum(side * w > level)) >= need and side * z[i] > level
