"""After the safe state: each unit's verdict judged, its files hashed, its report and record written, the
store told; a run no unit answered is the station's event, logged and not filed.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from compass_eol.recipes.recipe import PhaseName
from compass_eol.results.record import Mode, RunRecord, Verdict, run_folder
from compass_eol.results.report import write_report

from . import verdict as verdicts
from compass_eol.streams.files import sha256
from .offloop import off_loop
from .phases import Outcome
from .reserve import disk_full
from .runstore import RunStore

if TYPE_CHECKING:
    from .attention import Attention
    from .config import StationConfig
    from .context import RunContext
    from .cycle import Cycle
    from .keeper import RecordKeeper
    from .verdict import Measurement

log = logging.getLogger(__name__)
#: A simulated fixture whose clock stood still this long (wall s) during a run gets a note on its ERROR.
SLIP_NOTE_S = 0.05


def _log_end(rec: RunRecord, level: int, who: str) -> None:
    """A run's verdict line in the log, and each problem of its safe state."""
    log.log(level, "%s: %s%s%s", who, rec.verdict, f" in {rec.phase}" if rec.phase else "",
            f": {rec.reason}" if rec.reason else "")
    for problem in rec.safe_state_problems:
        log.error("%s: safe state: %s", who, problem)


@dataclasses.dataclass
class RunResult:
    record: RunRecord
    #: None when no unit answered: nothing was filed (Filing._unfiled).
    run_dir: Path | None
    report: Path | None
    #: Problems with the store or report that did not change the verdict (shown to the operator).
    problems: list[str]
    #: The stores that took the run (RunStore.took); a line database missing from it has it spooled.
    stored: list[str] = dataclasses.field(default_factory=list)
    #: A fault of the fixture that needs a person before the next unit (stations/attention.py), or None.
    attention: Attention | None = None
    #: No store took the run, and its record was noted in DATA_DIR/.unstored/ for the next start.
    spooled: bool = False

    @property
    def record_file(self) -> Path | None:
        """record.json, if it was written (a full disk or a failed write leaves none)."""
        path = self.run_dir / "record.json" if self.run_dir is not None else None
        return path if path is not None and path.is_file() else None


class Filing:
    """The record phase of one station's cycles."""

    def __init__(self, ctx: RunContext):
        self.ctx = ctx

    @property
    def cfg(self) -> StationConfig:
        return self.ctx.cfg

    def _judge(self, cyc: Cycle, out: Outcome) -> None:
        """The run's verdict (its keeper's judged): what ended the phases, else the limits, else a golden
        unit's baseline."""
        rec = cyc.rec
        judged = out.verdict in (None, verdicts.FAIL)
        ms = verdicts.judge(cyc.values, self.ctx.recipe, stopped=out.verdict == verdicts.FAIL) if judged \
            else verdicts.recorded(cyc.values)
        if out.measurement is not None:
            ms = [m for m in ms if m.name != out.measurement.name] + [out.measurement]
        if out.verdict is None and rec.mode == Mode.GOLDEN and self._has_baseline(rec.serial):
            self._judge_golden(cyc, ms)
        elif out.verdict is None:
            cyc.keeper.judged(verdicts.verdict_of(ms), verdicts.failed_reason(ms), ms)
        else:
            reason = out.reason if out.verdict != verdicts.FAIL else _phase_fail_reason(ms, out)
            if out.verdict == verdicts.ERROR and out.exc is not None and disk_full(out.exc):
                reason = f"the data disk of {self.cfg.data_dir.resolve()} is full: {reason}"
            elif out.verdict == verdicts.ERROR:
                reason += self._slip_note(cyc)
            cyc.keeper.judged(out.verdict, reason, ms, phase=out.phase)
        if out.traceback:
            cyc.keeper.problem(out.traceback)

    def _slip_note(self, cyc: Cycle) -> str:
        """What a simulated fixture lost while the run went on: on a host too busy to run the simulator, a
        late reply or a short move is the host's, not the device's."""
        now = self.ctx.slipped_now()
        if now is None or cyc.slipped_at_start is None:
            return ""
        lost = now - cyc.slipped_at_start
        if lost < SLIP_NOTE_S:
            return ""
        return (f" (the simulated fixture's clock stood still {lost:.2f} s during this run: this host did not run the "
                "simulator, or read its ports, in time, so the device named may not be at fault)")

    def _has_baseline(self, serial: str) -> bool:
        """A golden unit without a baseline yet is being characterised: its runs are judged on the recipe's
        limits (PASS/FAIL, mode golden, never in yield: no golden check); any other serial is an ERROR."""
        unit = self.cfg.quality.golden.unit(serial)
        return unit is None or bool(unit.baseline)

    def _judge_golden(self, cyc: Cycle, ms: list[Measurement]) -> None:
        """Every phase ran on a golden unit: its figures against its baseline (the recipe's limits are
        recorded beside them but do not decide: the check is about the fixture)."""
        from compass_eol.quality import golden
        rec = cyc.rec
        unit = self.cfg.quality.golden.unit(rec.serial)
        if unit is None:
            cyc.keeper.judged(verdicts.ERROR, f"{rec.serial} is not a golden unit of {self.cfg.station_id} "
                              f"({self.cfg.path}: golden.units)", ms, phase=PhaseName.SELF_CHECK)
            return
        verdict, reason, figures = golden.judge(cyc.values, unit)
        cyc.keeper.judged(verdict, reason, ms, golden=figures)

    async def finish(self, done: list[tuple[Cycle, Outcome]], store: RunStore,
                     late: Callable[[], list[str]] = list) -> list[RunResult]:
        """Every slot's verdict and record: the store one slot at a time, the reports side by side (in the
        fit workers: N reports' plots are most of the record phase). ``late``: the stop requests that came
        after the safe state began (RunGuard.late), noted in each record written after them."""
        results = {id(c): self._station_event(c, o) for c, o in done if self._unfiled(c)}
        ready = [(c, *await self._closing(c, o, store)) for c, o in done if id(c) not in results]
        reports = await asyncio.gather(*(self._write_files(c, d, h, store, late) for c, d, h in ready))
        for (c, d, _), rep in zip(ready, reports, strict=False):
            results[id(c)] = await self._stored(c, d, rep, store)
        for c, o in done:
            results[id(c)].attention = o.attention
        return [results[id(c)] for c, _ in done]

    @staticmethod
    def _unfiled(cyc: Cycle) -> bool:
        """No unit answered (its port, line or bus was lost before it was identified, or nothing sits
        there): there is no unit run to file under a serial, only the station's event."""
        return not cyc.unit_answered

    def _station_event(self, cyc: Cycle, out: Outcome) -> RunResult:
        """The verdict of a run no unit answered: judged and logged (ERROR), nothing stored or written."""
        rec = cyc.rec
        self._judge(cyc, out)
        _log_end(rec, logging.ERROR, "station event, no unit run stored (no unit answered)")
        self.ctx.progress.end()
        return RunResult(rec, None, None, [p for p in rec.problems if "\n" not in p], [])

    async def _closing(self, cyc: Cycle, out: Outcome, store: RunStore) -> tuple[Path, list]:
        """The verdict judged, the run's folder, and the serial's history for its report."""
        rec = cyc.rec
        self._judge(cyc, out)
        cyc.keeper.phase_entered("record")
        self.ctx.progress.say("record")
        if rec.verdict not in (verdicts.FAIL, verdicts.ERROR):
            rec.series.pop("raw", None)         # raw data is plotted for a FAIL or an ERROR only
        if rec.golden:
            cyc.keeper.golden_compared(await store.golden_history(rec, list(rec.golden)))
        if rec.verdict == Verdict.GOLDEN_FAIL:
            cyc.keeper.suspects_named(await store.suspects(rec))
        run_dir = cyc.run_dir or self.cfg.data_dir / run_folder("", rec.started_utc, rec.run_id)
        cyc.keeper.foldered(str(run_dir.resolve()))
        return run_dir, (await store.history(rec) if rec.serial else [])

    async def _stored(self, cyc: Cycle, run_dir: Path, report: Path | None, store: RunStore) -> RunResult:
        rec = cyc.rec
        about_the_unit = (Verdict.PASS, Verdict.FAIL, Verdict.GOLDEN_PASS, Verdict.GOLDEN_FAIL)
        level = logging.INFO if rec.verdict in about_the_unit else logging.WARNING
        _log_end(rec, level, f"{rec.serial or '(unidentified)'} run {rec.run_id}")
        await store.final(rec, run_dir / "record.json")    # a failure is in store.problems; the record is the truth
        rec_problems = store.problems + [p for p in rec.problems if "\n" not in p]
        self.ctx.progress.end()
        return RunResult(rec, run_dir, report, rec_problems, list(store.took), spooled=store.spooled)

    async def _write_files(self, cyc: Cycle, run_dir: Path, history: list[dict], store: RunStore,
                           late: Callable[[], list[str]] = list) -> Path | None:
        """The run's data files, its report, then its record. A write that finds the data disk full makes
        the run an ERROR naming the disk and gives the record the space kept for it (stations/reserve.py)."""
        rec, t0 = cyc.rec, time.monotonic()
        full: list[str] = []                # what could not be written: the data disk was full
        figures = await self._data_files(cyc, run_dir, full)
        if full:                            # before the report: it shows the ERROR
            await self._disk_full(cyc.keeper, full, store)
        report = await self._report(rec, run_dir, history, figures, full)
        shown = rec.verdict
        if full and shown != verdicts.ERROR:
            await self._disk_full(cyc.keeper, full, store)
        cyc.keeper.filed(time.monotonic() - t0)
        _note_late_stops(rec, late())
        if await self._save_record(cyc.keeper, run_dir, full, store) and report is not None and rec.verdict != shown:
            report = await self._report(rec, run_dir, history, figures, [])     # its verdict is the record's
        return report

    async def _data_files(self, cyc: Cycle, run_dir: Path, full: list[str]) -> dict:
        """The calibration data and verification streams written, the run's files hashed; the figures."""
        rec, figures = cyc.rec, {}
        if cyc.data_job is not None:
            try:
                files, figures = await cyc.data_job.wait(60.0)
                cyc.files.update(files)
            except Exception as e:
                _problem(rec, full, "the calibration data", e)
        if cyc.stream_job is not None:
            try:
                cyc.files.update(await cyc.stream_job.wait(60.0))
            except Exception as e:
                _problem(rec, full, "the verification streams", e)
        try:
            cyc.keeper.hashed(await off_loop("hashing the run's files", 60.0, _hashes, cyc.files, run_dir))
        except Exception as e:
            rec.problems.append(f"hashing the run's files: {e}")
        return figures

    async def _report(self, rec: RunRecord, run_dir: Path, history: list[dict], figures: dict,
                      full: list[str]) -> Path | None:
        try:
            return await self.ctx.workers.run("writing the report", 120.0, write_report, rec,
                                              run_dir / "report.html", history, figures)
        except Exception as e:
            _problem(rec, full, "the report", e)
            return None

    async def _disk_full(self, keeper: RecordKeeper, full: list[str], store: RunStore) -> None:
        """The data disk is full: the run is an ERROR naming it, and the space kept for the record is
        given back for it."""
        rec = keeper.rec
        where = f"the data disk of {self.cfg.data_dir.resolve()} is full: {', '.join(full)} could not be written"
        if rec.verdict != verdicts.ERROR or (rec.phase == "record" and rec.reason.startswith("the data disk of ")):
            keeper.failed_filing(where)     # or what else the record phase could not write
        else:                               # a phase's ERROR stands (it may be the disk's too); named beside it
            keeper.problem(where)
        released = await store.release_reserve()
        log.error("%s run %s: %s; %s", rec.serial or "(unidentified)", rec.run_id, where,
                  "the space kept for the record released" if released else "no space was kept for the record")

    async def _save_record(self, keeper: RecordKeeper, run_dir: Path, full: list[str], store: RunStore) -> bool:
        """record.json, first of all. On a full disk: the reserve released (if it was not yet), then the
        record without its plot series (the store and the data files keep them); without its record a
        verdict is not final: the run is an ERROR."""
        rec, released = keeper.rec, False
        while True:
            try:
                await off_loop("writing the record", 30.0, rec.save, run_dir / "record.json")
                return True
            except Exception as e:
                if disk_full(e) and not released:   # into the space kept for it (its first write failed)
                    released = True
                    await self._disk_full(keeper, full or ["the record (at first)"], store)
                    continue
                if disk_full(e) and rec.series:
                    keeper.series_dropped("the record was written without its plot series: the data disk is full")
                    continue
                keeper.problem(f"the record could not be written: {e}")
                keeper.failed_filing((f"the data disk of {self.cfg.data_dir.resolve()} is full: " if disk_full(e)
                                      else "") + f"the record could not be written to {run_dir}: "
                                     f"{str(e).splitlines()[0]}")
                log.error("%s run %s: NO RECORD: %s; the unit holds %s", rec.serial or "(unidentified)", rec.run_id,
                          rec.reason, rec.params.get("held", "what it held before"))
                return False


def _problem(rec: RunRecord, full: list[str], what: str, e: BaseException) -> None:
    """A file of the run that could not be written: in the record's problems, and in ``full`` if the data
    disk was full."""
    rec.problems.append(f"writing {what}: {str(e).splitlines()[0] if str(e) else type(e).__name__}")
    if disk_full(e):
        full.append(what)


def _note_late_stops(rec: RunRecord, reasons: list[str]) -> None:
    """A stop asked for after the safe state began ends no phase: the unit's verdict stands, and its record
    says the request came (the front end starts no other unit)."""
    for reason in dict.fromkeys(reasons):
        rec.problems.append(f"{reason} after the safe state had begun: the run was finished and recorded; "
                            "no other unit is started")


def _phase_fail_reason(ms: list, out: Outcome) -> str:
    """A unit failed inside a phase (a dead axis in the fit): what failed first, then that the rest were not
    taken (NOT_MEASURED: neither pass nor failure, and not the cause)."""
    if out.measurement is None:
        return verdicts.failed_reason(ms) or out.reason
    missing = sum(1 for m in ms if m.outcome == verdicts.NOT_MEASURED)
    rest = f"; the run stopped in {out.phase}: {missing} later measurement(s) not taken" if missing else ""
    return verdicts.failed_reason([out.measurement]) + rest


def _hashes(files: dict, run_dir: Path) -> dict:
    return {k: {"path": str(Path(v).relative_to(run_dir)), "sha256": sha256(v)}
            for k, v in files.items() if Path(v).exists()}
