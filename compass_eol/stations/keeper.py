"""The one owner of a unit's run record (OpenHTF's ``TestState.finalize_*`` and ``PhaseState.finalize``):
the record is started here and moved on by named transitions, and only this module sets its verdict.

A run's record goes: started (INCOMPLETE, the recipe, the station, the fixture, the mode) -> identified
(the unit's serial) -> each phase entered -> settled (the safe state reached, or its problems, and the
phases as they went) -> judged (the verdict of the phases and the measurements, once) -> filed (the
record phase done), with a record phase that could not write the record turning it into an ERROR
(``failed_filing``). The steps in stations/cycle.py and filing.py decide what each transition carries;
they call it rather than writing the record's fields (tests/test_house.py keeps the verdict here).
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from typing import TYPE_CHECKING

from compass_eol.results.record import Mode, PhaseEntry, RunRecord, Verdict, utc_now

if TYPE_CHECKING:
    from compass_eol.recipes.recipe import Recipe

    from .verdict import Measurement


class RecordKeeper:
    """A unit's run record and the transitions that change its state."""

    def __init__(self, rec: RunRecord):
        self.rec = rec

    @classmethod
    def started(cls, recipe: Recipe, station_id: str, line_id: str, *, operator: str, software: str,
                fixture: dict, serial_entered: str, trace: dict, mode: Mode, approved_by: str,
                gates: Sequence[str], slot: dict | None = None) -> RecordKeeper:
        """A new run of one unit, INCOMPLETE until its record is on disk; ``slot``: its slot of a multi-slot
        fixture."""
        r = recipe
        rec = RunRecord(str(uuid.uuid4()), "", station_id, line_id,
                        {"name": r.name, "version": r.version, "sha256": r.sha256, "path": r.path,
                         "poses": [p.name for p in r.poses], "phases": list(r.phases),
                         "prompt_pictures_sha256": [p.picture_sha256 for p in r.prompts if p.picture]}, utc_now(),
                        operator=operator, software=software, fixture=fixture, verdict=Verdict.INCOMPLETE,
                        serial_entered=serial_entered, trace=trace, mode=mode, gates=list(gates), slot=slot or {})
        rec.recipe["approved_by"] = approved_by
        return cls(rec)

    def identified(self, serial: str, model: str, firmware: str) -> None:
        """The unit answered its identification with a usable serial."""
        self.rec.serial = serial
        self.rec.unit = {"model": model, "firmware": firmware}

    def phase_entered(self, name: str) -> None:
        self.rec.phase_now = name

    def settled(self, safe_state_problems: Sequence[str], phases: Sequence[PhaseEntry]) -> None:
        """The fixture made safe (or not: its problems), with the phases as they went, the safe state last."""
        self.rec.safe_state_problems = list(safe_state_problems)
        self.rec.phases = list(phases)

    def judged(self, verdict: Verdict, reason: str, measurements: Sequence[Measurement], *, phase: str = "",
               golden: dict | None = None) -> None:
        """The run's verdict, once the phases are over and the unit settled: what ended the phases (``phase``:
        where an ERROR, an ABORTED or a FAIL inside a phase happened) or the measurements' limits, or a golden
        unit's figures against its baseline; the run ends here."""
        rec = self.rec
        rec.measurements = [m.to_json() for m in measurements]
        rec.verdict, rec.reason = verdict, reason
        if phase:
            rec.phase = phase
        if golden is not None:
            rec.golden = golden
        rec.ended_utc = utc_now()

    def failed_filing(self, reason: str) -> None:
        """The record phase could not write what a verdict needs (the data disk full, no record): an ERROR of
        the station in phase record, whatever the phases said."""
        self.rec.verdict, self.rec.phase, self.rec.reason = Verdict.ERROR, "record", reason

    def problem(self, text: str) -> None:
        """Something that went wrong around the verdict without changing it."""
        self.rec.problems.append(text)

    def filed(self, seconds: float) -> None:
        """The record phase done (its files, report and record written, or their problems noted)."""
        self.rec.phases.append({"name": "record", "status": "done", "seconds": round(seconds, 4)})
