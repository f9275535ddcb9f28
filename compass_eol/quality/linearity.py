"""Bias and linearity (AIAG MSA 4th edition), and the stability of a master over time.

Bias and linearity: reference values across the operating range, each
measured repeatedly; bias = measured - reference per reading; a
least-squares line of bias against reference value, its slope and
intercept with their t-tests (n - 2 degrees of freedom). The measurement
system is linear when neither differs from 0 at 95 % (the bias = 0 line
inside the fitted line's confidence band); linearity = |slope| x the
process variation, %linearity = 100 |slope|. Each reference value's bias
is tested against 0 as in the AIAG bias study. For a station the
reference values are the headings the turntable dwells at, the reference
module's heading the reference value and the unit's own calibrated
heading the reading (every static verification sample of the runs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from .msa import StudyError


@dataclass(frozen=True)
class ReferenceBias:
    reference: float
    n: int
    bias: float
    t: float | None
    p: float | None


@dataclass(frozen=True)
class Linearity:
    n: int
    slope: float
    intercept: float
    s: float
    r_squared: float
    t_slope: float
    t_intercept: float
    p_slope: float
    p_intercept: float
    mean_bias: float
    per_reference: tuple[ReferenceBias, ...]
    process_variation: float | None = None

    @property
    def linear(self) -> bool:
        """Neither slope nor intercept differs from 0 at 95 % (AIAG's acceptance)."""
        return self.p_slope >= 0.05 and self.p_intercept >= 0.05

    @property
    def linearity(self) -> float | None:
        return None if self.process_variation is None else abs(self.slope) * self.process_variation

    @property
    def pct_linearity(self) -> float:
        return 100.0 * abs(self.slope)


def linearity(reference, measured, process_variation: float | None = None) -> Linearity:
    """``reference[i]`` and ``measured[i]`` per reading; at least 2 reference values, 3 readings."""
    x, y = np.asarray(reference, float), np.asarray(measured, float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    refs = np.unique(x)
    if refs.size < 2 or x.size < 3:
        raise StudyError(f"a linearity study needs readings at 2 or more reference values (5 usual), got "
                         f"{refs.size} value(s) and {x.size} reading(s)")
    bias = y - x
    n, xm = x.size, x.mean()
    sxx = float(np.sum((x - xm) ** 2))
    slope = float(np.sum((x - xm) * (bias - bias.mean())) / sxx)
    intercept = float(bias.mean() - slope * xm)
    resid = bias - (intercept + slope * x)
    s = math.sqrt(float(np.sum(resid ** 2)) / (n - 2)) if n > 2 else 0.0
    if s == 0:
        raise StudyError("the bias lies exactly on a line: no repeatability to test the line against")
    t_a = abs(slope) / (s / math.sqrt(sxx))
    t_b = abs(intercept) / (s * math.sqrt(1.0 / n + xm ** 2 / sxx))
    sst = float(np.sum((bias - bias.mean()) ** 2))
    per = tuple(_bias_at(r, bias[x == r]) for r in refs)
    return Linearity(n, slope, intercept, s, 1.0 - float(np.sum(resid ** 2)) / sst if sst > 0 else 0.0,
                     t_a, t_b, float(2 * stats.t.sf(t_a, n - 2)), float(2 * stats.t.sf(t_b, n - 2)),
                     float(bias.mean()), per, process_variation)


def _bias_at(reference: float, b: np.ndarray) -> ReferenceBias:
    if b.size < 2 or b.std(ddof=1) == 0:
        return ReferenceBias(float(reference), int(b.size), float(b.mean()), None, None)
    t = float(b.mean() / (b.std(ddof=1) / math.sqrt(b.size)))
    return ReferenceBias(float(reference), int(b.size), float(b.mean()), t, float(2 * stats.t.sf(abs(t), b.size - 1)))


def dwell_readings(records: list[dict], gap_deg: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """(reference heading, unit heading) per static verification sample of the records, the reference
    values being the turntable's dwell headings (the reference headings clustered, each cluster's mean)."""
    refs, errs = [], []
    for d in records:
        v = (d.get("series") or {}).get("verification") or {}
        seg = np.asarray(v.get("segment", []), str)
        m = seg == "static"
        refs.append(np.asarray(v.get("ref_heading", []), float)[m])
        errs.append(np.asarray(v.get("error_deg", []), float)[m])
    ref = np.concatenate(refs) if refs else np.zeros(0)
    err = np.concatenate(errs) if errs else np.zeros(0)
    if ref.size == 0:
        raise StudyError("these runs carry no static verification samples (their records' verification series)")
    order = np.argsort(ref)
    cluster = np.concatenate([[0], np.cumsum(np.diff(ref[order]) > gap_deg)])
    dwell = np.empty_like(ref)
    for k in np.unique(cluster):
        dwell[order[cluster == k]] = ref[order[cluster == k]].mean()
    dwell = np.round(dwell, 1)
    return dwell, dwell + err          # the reading: the unit's heading at the dwell, as its error says


def text(lin: Linearity, what: str, scope: str) -> str:
    bad = [k for k, p in (("the slope", lin.p_slope), ("the intercept", lin.p_intercept)) if p < 0.05]
    verdict = ("linear: neither slope nor intercept differs from 0 (95 %)" if lin.linear else
               f"NOT linear: {' and '.join(bad)} {'differ' if len(bad) > 1 else 'differs'} from 0 (95 %)")
    out = [f"bias and linearity of {what}: {lin.n} readings at {len(lin.per_reference)} reference values", scope,
           f"bias = {lin.intercept:+.5g} {lin.slope:+.5g} x reference; s {lin.s:.5g}, R-sq {100 * lin.r_squared:.1f} %",
           f"slope t {lin.t_slope:.3f} (p {lin.p_slope:.3g}); intercept t {lin.t_intercept:.3f} "
           f"(p {lin.p_intercept:.3g})",
           f"%linearity {lin.pct_linearity:.3g}" + ("" if lin.linearity is None else
                                                     f"; linearity {lin.linearity:.4g} (|slope| x process variation)"),
           f"average bias {lin.mean_bias:+.5g}; {verdict}",
           f"{'reference':>10} {'n':>5} {'bias':>10} {'t':>8} {'p':>7}"]
    for r in lin.per_reference:
        out.append(f"{r.reference:>10.4g} {r.n:>5} {r.bias:>+10.5f} {'' if r.t is None else f'{r.t:8.3f}':>8} "
                   f"{'' if r.p is None else f'{r.p:7.3f}':>7}")
    return "\n".join(out)
