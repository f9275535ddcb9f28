"""Attribute agreement of the verdict (AIAG MSA 4th edition, attribute study).

Units tested repeatedly, each test a PASS or FAIL: the station's agreement
with itself (every trial of a unit the same; Fleiss' kappa over the
trials) and, given a reference decision per unit, with the reference
(Cohen's kappa over every trial; effectiveness = correct decisions / all
decisions; miss rate = FAIL units judged PASS / decisions on FAIL units;
false-alarm rate = PASS units judged FAIL / decisions on PASS units).
AIAG's guidance: effectiveness >= 90 % acceptable (80-90 % marginal),
miss rate <= 2 % (2-5 % marginal), false alarms <= 5 % (5-10 % marginal);
kappa > 0.75 good agreement, < 0.40 poor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .msa import StudyError

PASS, FAIL = "PASS", "FAIL"


@dataclass(frozen=True)
class Agreement:
    units: int
    trials: int
    #: Units whose trials all agree, of all units.
    self_agreed: int
    kappa_within: float | None
    with_reference: int | None = None
    kappa_reference: float | None = None
    effectiveness: float | None = None
    miss_rate: float | None = None
    false_alarm_rate: float | None = None
    #: Why a kappa is undefined (every decision the same category), or "".
    why: str = ""


def agreement(trials: dict[str, list[str]], reference: dict[str, str] | None = None) -> Agreement:
    """``trials[serial]``: the unit's verdicts in order (each PASS or FAIL); the first m of each, m the
    smallest count (at least 2). ``reference[serial]``: the reference decision."""
    if len(trials) < 2:
        raise StudyError(f"an attribute study needs 2 or more units tested 2 or more times, got {len(trials)}")
    m = min(len(v) for v in trials.values())
    if m < 2:
        raise StudyError("every unit of an attribute study is tested at least twice (run --repeat 2 or more)")
    serials = sorted(trials)
    y = np.array([[v == PASS for v in trials[s][:m]] for s in serials])
    agreed = int(np.sum(y.all(axis=1) | (~y).all(axis=1)))
    kw, why = _fleiss(y)
    if reference is None:
        return Agreement(len(serials), m, agreed, kw, why=why)
    missing = [s for s in serials if s not in reference]
    if missing:
        raise StudyError(f"no reference decision for {missing[0]} ({len(missing)} unit(s) without one)")
    ref = np.array([reference[s] == PASS for s in serials])
    with_ref = int(np.sum((y == ref[:, None]).all(axis=1)))
    decisions = y.size
    correct = int(np.sum(y == ref[:, None]))
    bad, good = ~ref, ref
    miss = float(np.sum(y[bad])) / (bad.sum() * m) if bad.any() else None
    false_alarm = float(np.sum(~y[good])) / (good.sum() * m) if good.any() else None
    kr, why_r = _cohen(y.ravel(), np.repeat(ref, m))
    return Agreement(len(serials), m, agreed, kw, with_ref, kr, correct / decisions, miss, false_alarm,
                     why or why_r)


def _fleiss(y: np.ndarray) -> tuple[float | None, str]:
    n, m = y.shape
    counts = np.stack([y.sum(axis=1), (~y).sum(axis=1)], axis=1).astype(float)
    p_i = (np.sum(counts * (counts - 1), axis=1)) / (m * (m - 1))
    p_j = counts.sum(axis=0) / (n * m)
    p_e = float(np.sum(p_j ** 2))
    if p_e >= 1.0:
        return None, "undefined: every decision is the same (a kappa needs both PASS and FAIL)"
    return (float(p_i.mean()) - p_e) / (1.0 - p_e), ""


def _cohen(a: np.ndarray, b: np.ndarray) -> tuple[float | None, str]:
    p_o = float(np.mean(a == b))
    p_e = float(np.mean(a) * np.mean(b) + np.mean(~a) * np.mean(~b))
    if p_e >= 1.0:
        return None, "undefined: every decision is the same (a kappa needs both PASS and FAIL)"
    return (p_o - p_e) / (1.0 - p_e), ""


def _rate(v: float | None, good: float, marginal: float, high_is_good: bool = False) -> str:
    if v is None:
        return "- (no such units)"
    ok = v >= good if high_is_good else v <= good
    fair = v >= marginal if high_is_good else v <= marginal
    return f"{100 * v:.1f} % ({'acceptable' if ok else 'marginal' if fair else 'not acceptable'})"


def text(a: Agreement, scope: str) -> str:
    def k(v):
        return "undefined" if v is None else f"{v:.3f} ({'good' if v > 0.75 else 'poor' if v < 0.4 else 'fair'})"
    out = [f"attribute agreement of the verdict: {a.units} units x {a.trials} trials", scope,
           f"within the station: {a.self_agreed} of {a.units} units judged the same every time "
           f"({100 * a.self_agreed / a.units:.1f} %); Fleiss' kappa {k(a.kappa_within)}"]
    if a.with_reference is not None:
        out += [f"against the reference: {a.with_reference} of {a.units} units always right "
                f"({100 * a.with_reference / a.units:.1f} %); Cohen's kappa {k(a.kappa_reference)}",
                f"effectiveness {_rate(a.effectiveness, 0.9, 0.8, True)}; miss rate "
                f"{_rate(a.miss_rate, 0.02, 0.05)}; false-alarm rate {_rate(a.false_alarm_rate, 0.05, 0.10)}"]
    if a.why:
        out.append(f"kappa {a.why}")
    return "\n".join(x for x in out if x)
