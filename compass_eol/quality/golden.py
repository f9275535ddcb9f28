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

from compass_eol.results.record import Verdict

from .config import GoldenUnit

GOLDEN_PASS, GOLDEN_FAIL = Verdict.GOLDEN_PASS, Verdict.GOLDEN_FAIL
#: The phases of a golden check: no write-back (the golden unit keeps its own calibration).
PHASES = ("self-check", "home", "calibration", "fit", "verification")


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
