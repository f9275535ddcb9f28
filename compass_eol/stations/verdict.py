"""Measurements and the verdict that follows from them (OpenHTF style: a failed limit is data).

Every measurement the station takes is recorded; those the recipe limits get
an outcome, and the unit passes only if every limited measurement is within
its limit. A limit on a measurement that was not taken fails, unless the
run stopped before it (a FAIL inside a phase: a dead axis in the fit): then
it is NOT_MEASURED (OpenHTF's UNSET), neither pass nor failure. Exceptions are
not verdicts of the unit: they end the run as ERROR (with the phase) or
ABORTED.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from compass_eol.recipes.recipe import MEASUREMENTS, Recipe
from compass_eol.results.record import MeasurementEntry, Outcome, Verdict

PASS, FAIL, ERROR, ABORTED = Verdict.PASS, Verdict.FAIL, Verdict.ERROR, Verdict.ABORTED
NOT_MEASURED = Outcome.NOT_MEASURED


@dataclass(frozen=True)
class Measurement:
    name: str
    value: float | None
    units: str
    low: float | None = None
    high: float | None = None
    #: PASS or FAIL for a limited measurement, NOT_MEASURED for one the run did not reach, RECORDED ("") for
    #: one recorded only.
    outcome: Outcome = Outcome.RECORDED
    limit: str = ""
    #: The limit's explanation from the recipe (`doc`), shown beside it in reports.
    doc: str = ""

    def to_json(self) -> MeasurementEntry:
        """As the record holds it: the outcome as its text."""
        return {**asdict(self), "outcome": str(self.outcome)}


def judge(values: dict[str, float | None], recipe: Recipe, stopped: bool = False) -> list[Measurement]:
    """Every limited measurement against its limit, and those recorded without one. ``stopped``: the run
    ended inside a phase (a FAIL there), so a limited measurement without a value was never reached:
    NOT_MEASURED, not FAIL."""
    out = []
    for name in list(MEASUREMENTS):
        lim = recipe.limit(name)
        if name not in values and lim is None:
            continue
        v = values.get(name)
        if lim is None:
            out.append(Measurement(name, v, MEASUREMENTS[name]))
        else:
            outcome = Outcome.NOT_MEASURED if stopped and v is None else \
                Outcome.PASS if lim.check(v) else Outcome.FAIL
            out.append(Measurement(name, v, lim.units, lim.low, lim.high, outcome, str(lim), lim.doc))
    return out


def recorded(values: dict[str, float | None]) -> list[Measurement]:
    """Values taken before a run ended in ERROR or ABORTED: kept for failure analysis, not judged."""
    return [Measurement(n, values[n], MEASUREMENTS[n]) for n in MEASUREMENTS if n in values]


def verdict_of(measurements: list[Measurement]) -> Verdict:
    return FAIL if any(m.outcome == Outcome.FAIL for m in measurements) else PASS


def failed_reason(measurements: list[Measurement]) -> str:
    bad = [m for m in measurements if m.outcome == Outcome.FAIL]
    return "; ".join(f"{m.name} = {'missing' if m.value is None else f'{m.value:.3g}'} {m.units} (limit {m.limit})"
                     .replace("  ", " ") for m in bad)
