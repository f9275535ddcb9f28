"""A run as an OpenHTF test record, field for field as OpenHTF 1.6's ``json_factory`` output callback writes
one, for the tools that import OpenHTF output (tests/test_openhtf.py writes a real OpenHTF record of the
same measurements and compares the two key for key).

- The run's phases in order, each with the measurements it takes (the verification's on ``verification``,
  the others on ``fit``); a phase the run never reached but whose measurements the record holds (a FAIL in
  the fit: the verification's limits) is there as OpenHTF records a skipped phase, outcome SKIP.
- A phase's outcome follows from its measurements as OpenHTF's does: FAIL when one of them is FAIL or UNSET.
- Measurement outcomes: PASS, FAIL, UNSET for one the run did not take (NOT_MEASURED, or no value), PASS for
  one recorded without a limit; ``measured_value`` only when taken; units as OpenHTF's UNECE descriptors.
- Times in epoch milliseconds: the record keeps its start and end in whole seconds and each phase's
  duration, so the phases follow each other from the start and the end is never before the last one's.

`from_openhtf` reads one back (the measurements and the outcome)."""

from __future__ import annotations

import datetime as dt
import enum
from dataclasses import dataclass

from compass_eol.recipes.recipe import PHASES, VERIFICATION_MEASUREMENTS
from compass_eol.results.record import Outcome

#: The run's verdict as OpenHTF's test outcome (a golden check is about the fixture: its PASS or FAIL).
OUTCOMES = {"PASS": "PASS", "FAIL": "FAIL", "ERROR": "ERROR", "ABORTED": "ABORTED", "GOLDEN-PASS": "PASS",
            "GOLDEN-FAIL": "FAIL", "INCOMPLETE": "ERROR"}
#: A phase's status in the record as OpenHTF's phase outcome (before its measurements are looked at).
PHASE_OUTCOMES = {"done": "PASS", "fail": "FAIL", "error": "ERROR", "aborted": "ERROR"}
#: A limited measurement the run did not reach (OpenHTF's UNSET).
NOT_MEASURED = Outcome.NOT_MEASURED


class HtfOutcome(enum.StrEnum):
    """OpenHTF's measurement outcomes (openhtf.core.measurements.Outcome) this export writes."""

    PASS = "PASS"
    FAIL = "FAIL"
    UNSET = "UNSET"


@dataclass(frozen=True)
class Unit:
    """An OpenHTF unit descriptor (openhtf.util.units: the UNECE recommendation 20 code)."""

    name: str
    code: str
    suffix: str

    def to_json(self) -> dict:
        return {"name": self.name, "code": self.code, "suffix": self.suffix}


#: The units the station's measurements are in (recipes/recipe.py MEASUREMENTS), as OpenHTF names them.
UNITS = {"deg": Unit("degree [unit of angle]", "DD", "\u00b0"), "uT": Unit("microtesla", "D81", "\u00b5T"),
         "ms": Unit("millisecond", "C26", "ms"), "s": Unit("second [unit of time]", "SEC", "s")}
#: OpenHTF's phase options as a phase without any writes them.
PHASE_OPTIONS = {"name": None, "timeout_s": None, "run_if": None, "requires_state": False, "force_repeat": False,
                 "repeat_on_measurement_fail": False, "repeat_on_timeout": False, "repeat_limit": None,
                 "run_under_pdb": False, "phase_name_case": "KEEP", "stop_on_measurement_fail": False}
CODE_INFO = {"name": "", "docstring": None, "sourcecode": ""}


def _millis(text: str) -> int:
    return int(round(dt.datetime.fromisoformat(text).timestamp() * 1000))


def _number(x: float) -> str:
    return f"{x}"                   # as OpenHTF's validators format a limit: 0.0 <= x <= 1.0


def validators(m: dict) -> list[str]:
    """The limit as OpenHTF's in_range validator writes itself: '0.5 <= x', 'x <= 0.9', '0.1 <= x <= 0.9'."""
    low, high = m.get("low"), m.get("high")
    if low is None and high is None:
        return []
    if low is not None and low == high:
        return [f"x == {_number(low)}"]
    return [(f"{_number(low)} <= " if low is not None else "") + "x"
            + (f" <= {_number(high)}" if high is not None else "")]


def htf_outcome(m: dict) -> HtfOutcome:
    """NOT_MEASURED (or no value at all) is UNSET; FAIL is FAIL; PASS and a recorded one are PASS."""
    if m.get("outcome") == NOT_MEASURED or m.get("value") is None:
        return HtfOutcome.UNSET
    return HtfOutcome.FAIL if m.get("outcome") == "FAIL" else HtfOutcome.PASS


def measurement(m: dict) -> dict:
    """One measurement with OpenHTF's keys: ``measured_value`` only if taken, ``validators``, ``units`` and
    ``docstring`` only if it has them."""
    outcome = htf_outcome(m)
    out: dict = {"name": m["name"], "outcome": str(outcome)}
    if validators(m):
        out["validators"] = validators(m)
    if m.get("doc"):
        out["docstring"] = m["doc"]
    unit = UNITS.get(m.get("units") or "")
    if unit is not None:
        out["units"] = unit.to_json()
    if outcome is not HtfOutcome.UNSET:
        out["measured_value"] = m["value"]
    return out


def phase_of(name: str) -> str:
    """The phase that takes a measurement: the verification's own, the fit every other."""
    return "verification" if name in VERIFICATION_MEASUREMENTS else "fit"


def _phase(name: str, start: int, end: int, outcome: str, result: str, index: int) -> dict:
    return {"measurements": {}, "options": dict(PHASE_OPTIONS), "diagnosers": [], "subtest_name": None,
            "start_time_millis": start, "end_time_millis": end, "attachments": {}, "diagnosis_results": [],
            "failure_diagnosis_results": [], "result": {"phase_result": result}, "outcome": outcome,
            "marginal": None, "descriptor_id": index, "name": name, "codeinfo": dict(CODE_INFO)}


def phases(doc: dict, start: int) -> list[dict]:
    """The run's phases, one after the other from ``start``, each holding its measurements; a phase not
    reached whose measurements the record holds put in its place as SKIP (OpenHTF's skipped phase)."""
    out, t = [], start
    for p in doc.get("phases", []):
        took = int(round(1000 * float(p.get("seconds") or 0.0)))
        outcome = PHASE_OUTCOMES.get(p.get("status"), "ERROR")
        out.append(_phase(p["name"], t, t + took, outcome, "CONTINUE" if outcome != "ERROR" else "STOP", 0))
        t += took
    for m in doc.get("measurements", []):
        name = phase_of(m["name"])
        home = next((p for p in out if p["name"] == name), None)
        if home is None:
            home = _skipped(out, name, t)
        home["measurements"][m["name"]] = measurement(m)
    for i, p in enumerate(out):
        judged = [v["outcome"] for v in p["measurements"].values()]
        if p["outcome"] == "PASS" and any(o != HtfOutcome.PASS for o in judged):
            p["outcome"] = "FAIL"                  # as OpenHTF: a FAIL or UNSET measurement fails its phase
        p["marginal"] = False if p["outcome"] == "PASS" else None
        p["descriptor_id"] = i
    return out


def _skipped(out: list[dict], name: str, end: int) -> dict:
    """A SKIP phase ``name`` put before the first phase that runs after it (the record's own phase last)."""
    rank = {n: i for i, n in enumerate(PHASES)}
    at = next((i for i, p in enumerate(out) if rank.get(p["name"], len(PHASES)) > rank[name]), len(out))
    t = out[at]["start_time_millis"] if at < len(out) else end
    phase = _phase(name, t, t, "SKIP", "SKIP", 0)
    out.insert(at, phase)
    return phase


def outcome_details(doc: dict) -> list[dict]:
    """Why a run ended early, as OpenHTF records it: ABORTED as its abort, an ERROR with the exception's
    class when the record names it (an internal error), else StationError; a PASS or FAIL has none."""
    reason = (doc.get("reason") or "").strip()
    where = f"{doc['phase']}: " if doc.get("phase") else ""
    if doc["verdict"] == "ABORTED":
        return [{"code": "ABORTED", "description": where + (reason or "aborted")}]
    if doc["verdict"] not in ("ERROR", "INCOMPLETE"):
        return []
    code = "StationError"
    if reason.startswith("internal error: "):
        code = reason.removeprefix("internal error: ").split(":", 1)[0].strip() or code
    return [{"code": code if doc["verdict"] == "ERROR" else "INCOMPLETE", "description": where + reason}]


def to_openhtf(doc: dict) -> dict:
    start = _millis(doc["started_utc"])
    steps = phases(doc, start)
    end = max(_millis(doc["ended_utc"]) if doc.get("ended_utc") else start,
              max((p["end_time_millis"] for p in steps), default=start))
    recipe, outcome = doc.get("recipe") or {}, OUTCOMES.get(doc["verdict"], "ERROR")
    config = {"station_id": doc["station_id"], "allow_unset_measurements": False, "stop_on_first_failure": True}
    return {"dut_id": doc["serial"], "start_time_millis": start, "end_time_millis": end, "outcome": outcome,
            "outcome_details": outcome_details(doc), "marginal": False if outcome == "PASS" else None,
            "metadata": {"test_name": recipe.get("name", ""), "test_version": recipe.get("version", ""),
                         "config": config, "run_id": doc["run_id"], "verdict": doc["verdict"],
                         "mode": doc.get("mode") or "production", "operator": doc.get("operator") or "",
                         "phase": doc.get("phase") or "", "reason": doc.get("reason") or ""},
            "phases": steps, "subtests": [], "branches": [], "diagnosers": [], "diagnoses": [], "log_records": [],
            "station_id": doc["station_id"], "code_info": dict(CODE_INFO)}


def from_openhtf(rec: dict) -> tuple[str, dict[str, tuple[float | None, str]]]:
    """(outcome, {measurement: (measured_value, outcome)}) of an OpenHTF-style record."""
    ms = {name: (m.get("measured_value"), m.get("outcome")) for p in rec.get("phases", [])
          for name, m in (p.get("measurements") or {}).items()}
    return rec["outcome"], ms
