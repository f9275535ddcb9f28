"""The golden unit's check: its figures against its baseline, each within its tolerance.

A golden unit is a production unit calibrated and characterised carefully
and kept at the station; run with ``compass-eol run --golden`` it is not
written to: the station logs the poses, fits (for the hard iron it sees and
the fit residual) and verifies the unit's own output, then compares each
figure of the unit's baseline. The check is about the fixture, not the
unit: GOLDEN-PASS or GOLDEN-FAIL, never in yield.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from compass_eol.recipes.recipe import PHASES as RECIPE_PHASES
from compass_eol.recipes.recipe import PhaseName
from compass_eol.results.record import Verdict

from .config import FIGURES, GoldenUnit, QualityConfig

GOLDEN_PASS, GOLDEN_FAIL = Verdict.GOLDEN_PASS, Verdict.GOLDEN_FAIL
#: The phases of a golden check: no write-back (the golden unit keeps its own calibration).
PHASES = tuple(p for p in RECIPE_PHASES if p is not PhaseName.WRITE_BACK)


def judge(values: dict, unit: GoldenUnit) -> tuple[str, str, dict]:
    """(verdict, reason, figures): each figure's value, expected, tolerance, drift and outcome."""
    figures, bad = {}, []
    for name, b in unit.baseline.items():
        v = values.get(name)
        ok = v is not None and math.isfinite(v) and abs(v - b.expected) <= b.tolerance
        drift = None if v is None or not math.isfinite(v) else v - b.expected
        figures[name] = {"value": v, "expected": b.expected, "tolerance": b.tolerance, "drift": drift,
                         "outcome": "PASS" if ok else "FAIL"}
        if not ok:
            bad.append(f"{name} drifted {'(missing)' if drift is None else f'{drift:+.3g}'} "
                       f"(tolerance +-{b.tolerance:g})")
    return (GOLDEN_FAIL if bad else GOLDEN_PASS), "; ".join(bad), figures


class GoldenSettings(Protocol):
    """What a golden unit's refusal reads of a station's config (stations/config.py's StationConfig is one):
    its golden units, and the station and file a refusal names."""

    @property
    def station_id(self) -> str: ...

    @property
    def path(self) -> str: ...

    @property
    def quality(self) -> QualityConfig: ...


def refusal(cfg: GoldenSettings, serial: str, what: str = "serial") -> str | None:
    """Why a production or engineering run may not touch ``serial`` (a golden unit of the station), or None."""
    if cfg.quality.golden.unit(serial) is None:
        return None
    return (f"{what} {serial} is a golden unit of {cfg.station_id} ({cfg.path}: golden.units): a master, not a "
            "product; only `run --golden` runs it, and it is never written to")


#: A proposed tolerance covers the next check as +-4 sigma would if sigma were known (a stable fixture then
#: fails a figure about 1 check in 16,000, normal data); from n runs it is the prediction interval
#: t(n-1) x s x sqrt(1 + 1/n) at that coverage: about 5 s from 25 runs, far wider from a handful.
TOLERANCE_SDS = 4.0
#: Runs below which a characterisation is only a first look (a type 1 study asks for 25).
MIN_CHARACTERISATION_RUNS = 10


@dataclass(frozen=True)
class Proposal:
    figure: str
    n: int
    mean: float
    sd: float

    @property
    def tolerance(self) -> float | None:
        if not self.sd > 0:
            return None
        from scipy import stats
        tail = float(stats.norm.sf(TOLERANCE_SDS))
        return float(stats.t.isf(tail, self.n - 1)) * self.sd * math.sqrt(1.0 + 1.0 / self.n)


def propose(runs: list[dict]) -> list[Proposal]:
    """From the measurements of a golden unit's characterisation runs (no write-back): each figure a golden
    check can follow that every run has, its mean and its spread."""
    out = []
    for name in FIGURES:
        vals = np.array([m["value"] for r in runs for m in r if m["name"] == name and m["value"] is not None], float)
        if vals.size == len(runs) and vals.size >= 2 and np.isfinite(vals).all():
            out.append(Proposal(name, int(vals.size), float(vals.mean()), float(vals.std(ddof=1))))
    return out


def proposal_toml(serial: str, props: list[Proposal]) -> str:
    """The [[golden.units]] table to paste into the station config, each figure with its n, mean and sd."""
    lines = ["[[golden.units]]", f'serial = "{serial}"']
    for p in props:
        if p.tolerance is None:         # left out: a tolerance of 0 would fail the first check that differs
            lines.append(f"# {p.figure}: every run gave {p.mean:.6g}; add it with a tolerance from its resolution")
            continue
        lines.append(f"[golden.units.baseline.{p.figure}]          # n {p.n}, sd {p.sd:.4g}")
        lines.append(f"expected = {p.mean:.6g}")
        lines.append(f"tolerance = {p.tolerance:.4g}")
    return "\n".join(lines) + "\n"
