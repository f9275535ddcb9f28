"""Measurement system analysis: the type 1 gauge study and the crossed gauge R&R (ANOVA method).

Followed: AIAG MSA 4th edition for the crossed study (two-way ANOVA with
interaction, variance components from the mean squares, negative estimates
set to 0, 6 sigma study variation, ndc = floor(1.41 PV / GRR)), with the
interaction pooled into repeatability when its p-value is above 0.25, as
Minitab does; checked against Minitab's published worked example on the
AIAG data set (tests/test_quality.py). The type 1 study as Minitab and the
Bosch booklet 10 define it: Cg = (K/100 T) / (L s), Cgk = (K/200 T - |bias|)
/ (L/2 s), K = 20 % and L = 6 by default, with the bias's t-test and 95 %
interval as in the AIAG bias study; checked against the AIAG manual's bias
example and a published worked type 1 example (tests/test_quality.py). For a
one-sided limit (an RMSE <= 0.5 deg) the tolerance is the limit minus the
natural bound 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

#: Interaction p-value above which it is pooled into repeatability (AIAG, Minitab).
POOL_ALPHA = 0.25


class StudyError(ValueError):
    """The data cannot make the study asked for; the message says why."""


@dataclass(frozen=True)
class Type1:
    n: int
    mean: float
    s: float
    reference: float | None
    tolerance: float
    k_pct: float
    width: float
    cg: float
    cgk: float | None
    bias: float | None
    t: float | None
    p: float | None
    #: The bias's 95 % confidence interval (AIAG's independent-sample bias study), or None.
    bias_ci: tuple[float, float] | None = None

    @property
    def capable(self) -> bool | None:
        """Cg and Cgk at least 1.33 (the usual acceptance); None without a reference."""
        return None if self.cgk is None else (self.cg >= 1.33 and self.cgk >= 1.33)


def type1(values, tolerance: float, reference: float | None = None, k_pct: float = 20.0,
          width: float = 6.0) -> Type1:
    x = np.asarray(values, float)
    x = x[np.isfinite(x)]
    if x.size < 10:
        raise StudyError(f"a type 1 study needs at least 10 measurements (25 or more recommended), got {x.size}")
    if not tolerance > 0:
        raise StudyError(f"tolerance {tolerance!r} must be positive")
    m, s = float(x.mean()), float(x.std(ddof=1))
    if s == 0:
        raise StudyError("every measurement is the same: the gauge's resolution is too coarse to study")
    cg = (k_pct / 100.0 * tolerance) / (width * s)
    if reference is None:
        return Type1(x.size, m, s, None, tolerance, k_pct, width, cg, None, None, None, None)
    bias = m - reference
    cgk = (k_pct / 200.0 * tolerance - abs(bias)) / (width / 2.0 * s)
    se = s / math.sqrt(x.size)
    t = bias / se
    half = float(stats.t.ppf(0.975, x.size - 1)) * se
    return Type1(x.size, m, s, reference, tolerance, k_pct, width, cg, cgk, bias, t,
                 float(2 * stats.t.sf(abs(t), x.size - 1)), (bias - half, bias + half))


@dataclass(frozen=True)
class AnovaRow:
    source: str
    df: int
    ss: float
    ms: float
    f: float | None = None
    p: float | None = None


@dataclass(frozen=True)
class Crossed:
    parts: int
    operators: int
    repeats: int
    #: The full two-way table (part, operator, interaction, repeatability, total).
    anova: tuple[AnovaRow, ...]
    #: The table the components come from: the full one, or without interaction when it was pooled.
    model: tuple[AnovaRow, ...]
    pooled: bool
    #: Variances: repeatability, operator, interaction, reproducibility, grr, part, total.
    variance: dict
    tolerance: float | None
    width: float

    def sd(self, k: str) -> float:
        return math.sqrt(self.variance[k])

    def pct_contribution(self, k: str) -> float:
        return 100.0 * self.variance[k] / self.variance["total"]

    def pct_study_var(self, k: str) -> float:
        return 100.0 * self.sd(k) / self.sd("total")

    def pct_tolerance(self, k: str) -> float | None:
        return None if not self.tolerance else 100.0 * self.width * self.sd(k) / self.tolerance

    @property
    def ndc(self) -> int:
        g = self.sd("grr")
        return int(math.floor(1.41 * self.sd("part") / g)) if g > 0 else 0

    @property
    def verdict(self) -> str:
        """AIAG: under 10 % acceptable, 10-30 % may be acceptable, over 30 % not (of study variation)."""
        v = self.pct_study_var("grr")
        return "acceptable" if v < 10 else ("may be acceptable" if v <= 30 else "not acceptable")


def crossed(y, tolerance: float | None = None, pool_alpha: float = POOL_ALPHA, width: float = 6.0) -> Crossed:
    """``y[part, operator, repeat]``, balanced, at least 2 parts, 2 operators (or stations), 2 repeats."""
    y = np.asarray(y, float)
    if y.ndim != 3 or min(y.shape) < 2:
        raise StudyError(f"a crossed study needs parts x operators x repeats, each at least 2; got {y.shape}")
    if not np.isfinite(y).all():
        raise StudyError("a crossed study needs every cell measured (a missing value is not a zero)")
    p, o, r = y.shape
    g = y.mean()
    mp, mo, mc = y.mean(axis=(1, 2)), y.mean(axis=(0, 2)), y.mean(axis=2)
    ss_p = o * r * float(np.sum((mp - g) ** 2))
    ss_o = p * r * float(np.sum((mo - g) ** 2))
    ss_po = r * float(np.sum((mc - mp[:, None] - mo[None, :] + g) ** 2))
    ss_e = float(np.sum((y - mc[:, :, None]) ** 2))
    df_p, df_o, df_po, df_e = p - 1, o - 1, (p - 1) * (o - 1), p * o * (r - 1)
    ms_p, ms_o, ms_po, ms_e = ss_p / df_p, ss_o / df_o, ss_po / df_po, ss_e / df_e
    f_po = ms_po / ms_e if ms_e > 0 else math.inf
    p_po = float(stats.f.sf(f_po, df_po, df_e))
    full = (_row("part", df_p, ss_p, ms_p, ms_po, df_po), _row("operator", df_o, ss_o, ms_o, ms_po, df_po),
            AnovaRow("part x operator", df_po, ss_po, ms_po, f_po, p_po), AnovaRow("repeatability", df_e, ss_e, ms_e),
            AnovaRow("total", p * o * r - 1, ss_p + ss_o + ss_po + ss_e, math.nan))
    pooled = p_po > pool_alpha
    if pooled:
        df_r, ss_r = df_po + df_e, ss_po + ss_e
        ms_r = ss_r / df_r
        model = (_row("part", df_p, ss_p, ms_p, ms_r, df_r), _row("operator", df_o, ss_o, ms_o, ms_r, df_r),
                 AnovaRow("repeatability", df_r, ss_r, ms_r), full[-1])
        var = {"repeatability": ms_r, "operator": max(0.0, (ms_o - ms_r) / (p * r)), "interaction": 0.0,
               "part": max(0.0, (ms_p - ms_r) / (o * r))}
    else:
        model = full
        var = {"repeatability": ms_e, "operator": max(0.0, (ms_o - ms_po) / (p * r)),
               "interaction": max(0.0, (ms_po - ms_e) / r), "part": max(0.0, (ms_p - ms_po) / (o * r))}
    var["reproducibility"] = var["operator"] + var["interaction"]
    var["grr"] = var["repeatability"] + var["reproducibility"]
    var["total"] = var["grr"] + var["part"]
    if var["total"] <= 0:
        raise StudyError("no variation at all in the data: nothing to study")
    return Crossed(p, o, r, full, model, pooled, var, tolerance, width)


def _row(source, df, ss, ms, ms_den, df_den) -> AnovaRow:
    f = ms / ms_den if ms_den > 0 else math.inf
    return AnovaRow(source, df, ss, ms, f, float(stats.f.sf(f, df, df_den)))
