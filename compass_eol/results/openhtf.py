"""A run as an OpenHTF-style test record (the JSON OpenHTF's output callback writes), for the tools that
import OpenHTF output: dut_id, start and end in epoch milliseconds, the outcome, and the phases in order,
the run's measurements on its verification phase (or a phase of their own), each with its measured value,
outcome, validators and units. `from_openhtf` reads one back (the measurements and the outcome)."""

from __future__ import annotations

import datetime as dt

#: The run's verdict as OpenHTF's test outcome (a golden check is about the fixture: its PASS or FAIL).
OUTCOMES = {"PASS": "PASS", "FAIL": "FAIL", "ERROR": "ERROR", "ABORTED": "ABORTED", "GOLDEN-PASS": "PASS",
            "GOLDEN-FAIL": "FAIL", "INCOMPLETE": "ERROR"}
PHASE_OUTCOMES = {"done": "PASS", "fail": "FAIL", "error": "ERROR", "aborted": "ERROR"}


def _millis(text: str) -> int:
    return int(dt.datetime.fromisoformat(text).timestamp() * 1000)


def _measurement(m: dict) -> dict:
    validators = [v for v in (f"{m['low']:g} <= x" if m.get("low") is not None else "",
                              f"x <= {m['high']:g}" if m.get("high") is not None else "") if v]
    outcome = m.get("outcome") or ("PASS" if m.get("value") is not None else "UNSET")
    return {"name": m["name"], "measured_value": m.get("value"), "outcome": outcome, "validators": validators,
            "units": {"name": m.get("units") or "", "suffix": m.get("units") or ""}, "docstring": m.get("doc", "")}


def to_openhtf(doc: dict) -> dict:
    start = _millis(doc["started_utc"])
    end = _millis(doc["ended_utc"]) if doc.get("ended_utc") else start
    phases, t = [], start
    for p in doc.get("phases", []):
        took = int(round(1000 * float(p.get("seconds") or 0.0)))
        phases.append({"name": p["name"], "start_time_millis": t, "end_time_millis": t + took,
                       "outcome": PHASE_OUTCOMES.get(p.get("status"), "ERROR"), "measurements": {},
                       "attachments": {}})
        t += took
    home = next((p for p in phases if p["name"] == "verification"), None)
    if home is None:
        home = {"name": "measurements", "start_time_millis": t, "end_time_millis": t, "outcome": "PASS",
                "measurements": {}, "attachments": {}}
        phases.append(home)
    home["measurements"] = {m["name"]: _measurement(m) for m in doc.get("measurements", [])}
    details = [{"code": doc.get("phase") or doc["verdict"], "description": doc["reason"]}] if doc.get("reason") else []
    recipe = doc.get("recipe", {})
    return {"dut_id": doc["serial"], "station_id": doc["station_id"], "start_time_millis": start,
            "end_time_millis": end, "outcome": OUTCOMES.get(doc["verdict"], "ERROR"), "outcome_details": details,
            "metadata": {"test_name": recipe.get("name", ""), "recipe_version": recipe.get("version", ""),
                         "run_id": doc["run_id"], "verdict": doc["verdict"], "mode": doc.get("mode") or "production",
                         "operator": doc.get("operator") or ""},
            "code_info": {}, "phases": phases, "log_records": []}


def from_openhtf(rec: dict) -> tuple[str, dict[str, tuple[float | None, str]]]:
    """(outcome, {measurement: (measured_value, outcome)}) of an OpenHTF-style record."""
    ms = {name: (m.get("measured_value"), m.get("outcome")) for p in rec.get("phases", [])
          for name, m in (p.get("measurements") or {}).items()}
    return rec["outcome"], ms
