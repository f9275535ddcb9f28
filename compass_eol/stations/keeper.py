"""The one owner of a unit's run record (OpenHTF's ``TestState.finalize_*`` and ``PhaseState.finalize``):
the record is started here and moved on by named transitions, and only this module sets its verdict.

A run's record goes: started (INCOMPLETE, the recipe, the station, the fixture, the mode) -> identified
(the unit's serial) -> each phase entered, and inside the phases what they found (held before, self-checked,
plotted, calibrated, writing and committed, verification aligned, measured) -> settled (the safe state
reached, or its problems, and the phases as they went; an in-flight write-back committed or failed, what
the unit holds) -> judged (the verdict of the phases and the measurements, once) -> the record phase
(golden compared, suspects named, foldered, hashed, a full disk's series dropped) -> filed, with a record
phase that could not write the record turning it into an ERROR (``failed_filing``). The steps in
stations/cycle.py, the controller and filing.py decide what each transition carries; they call it rather
than writing the record's fields (tests/test_house.py: only this module sets a verdict, and only this
module assigns a record's fields or items in stations/).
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

    def held_before(self, block: dict) -> None:
        """The parameter block the unit holds before anything is written (the report's "before")."""
        self.rec.params_before = block

    def self_checked(self, alarms_cleared: list, reference: dict, field: dict) -> None:
        """The fixture's self-check for this unit: the drive alarms it cleared, the reference's identity and
        the local field the unit is judged in."""
        self.rec.alarms_cleared = alarms_cleared
        self.rec.fixture["reference"].update(reference)
        self.rec.trace["field"] = field

    def plotted(self, series: dict) -> None:
        """Plot series for the report (the calibration's from the fit, the verification's from its scoring)."""
        self.rec.series.update(series)

    def calibrated(self, fits: list, alignment: dict) -> None:
        """The fit done: each fit tried, and how the streams were aligned for it."""
        self.rec.fits, self.rec.alignment = fits, alignment

    def writing(self, params: dict) -> None:
        """The parameter block about to be written (not committed until ``committed``)."""
        self.rec.params = params

    def written(self, identity: int) -> None:
        """The block was written and read back; ``identity`` is what the driver named it (its CRC32, or the
        unit's version)."""
        self.rec.params["written_crc32"] = f"{identity:#010x}"

    def committed(self, crc32: int) -> None:
        """The unit committed the block written, with this CRC (in the write-back, or its in-flight job
        finished in the settle step)."""
        self.rec.params.update({"crc32": f"{crc32:#010x}", "committed": True})

    def write_back_failed(self, error: str) -> None:
        self.rec.params["write_back_error"] = error

    def held(self, held: dict, committed: bool | None = None) -> None:
        """What the unit holds at the end, as it reports it (or why it could not be read); ``committed``:
        after a lost or late commit reply, what the unit's report says of the commit."""
        self.rec.params["held"] = held
        if committed is not None:
            self.rec.params["committed"] = committed

    def verification_aligned(self, delay_ms: float | None) -> None:
        """A paired slot's delay estimated again on the verification (None: too few tilt moves for it)."""
        self.rec.alignment["verification_delay_ms"] = delay_ms

    def verification_paired(self, clock_ratio_ppm: float) -> None:
        """A paired slot's clock ratio as its verification measured it (the calibration's is ``clock_ratio_ppm``)."""
        self.rec.alignment["verification_clock_ratio_ppm"] = clock_ratio_ppm

    def measured(self, per_pose: dict) -> None:
        """The verification scored: each pose's scores (the measurements come with ``judged``)."""
        self.rec.per_pose = per_pose

    def golden_compared(self, history: list) -> None:
        """A golden unit's earlier checks, for its report."""
        self.rec.golden_history = history

    def suspects_named(self, suspects: list) -> None:
        """The units a failed golden check puts under suspicion."""
        self.rec.suspects = suspects

    def foldered(self, run_dir: str) -> None:
        """Where the run's files, report and record go."""
        self.rec.run_dir = run_dir

    def hashed(self, files: dict) -> None:
        """The run's files with their hashes."""
        self.rec.files = files

    def series_dropped(self, why: str) -> None:
        """The plot series left out of the record (a full data disk), and why, in its problems."""
        self.rec.series = {}
        self.problem(why)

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
