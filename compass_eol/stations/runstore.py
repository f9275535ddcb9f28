"""The results store as the station uses it during a run: every call off the loop and bounded.

The record file (record.json) is the truth; the store is the index. A run's
row says INCOMPLETE, with the phase reached, until its record is on disk;
only then does the row get the verdict. A final save that fails (store
locked, disk full) is named and noted in ``.unstored/`` under the data
directory, and imported from the record file at the next start. Each cycle
opens with space kept on the data disk for its records (stations/reserve.py):
a disk that fills during the run still takes the record and that note. A run that
is killed leaves a ``.current-run`` marker; the next start removes the
temporary files it left (``cut_short`` names that run before then, for a front end
that must say so).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from compass_eol.common.fileio import atomic_write_text, read_text
from compass_eol.results.writer import ResultsWriter

from compass_eol.results.record import Verdict

from compass_eol.streams.files import remove_leftovers
from .offloop import off_loop
from .reserve import DiskReserve

INCOMPLETE = Verdict.INCOMPLETE
#: Wall seconds the loop waits for one store call: local SQLite (busy timeout 2 s) plus the line
#: database (connect 3 s, statement 5 s, socket watchdog 6 s).
STORE_CALL_S = 15.0
LOCAL_BUSY_S = 2.0
#: The run marker and a note of an unstored run hold one path; a record, its runs' series included.
MARKER_BYTES, RECORD_BYTES = 64 << 10, 256 << 20


def store_doc(rec, final: bool) -> dict:
    """The record as the store keeps it: INCOMPLETE (with the phase reached) unless ``final``. A progress
    row leaves out the plot series: copying them is most of its cost (tens of ms per unit and phase, on the
    event loop, with eight units), only the final row's report draws them, and a run that never gets one
    has its data files (results/report.py draws from those)."""
    if final:
        return rec.to_json()
    doc = dataclasses.replace(rec, series={}).to_json()
    doc["verdict"] = INCOMPLETE
    doc["phase"] = rec.phase_now
    return doc


@dataclasses.dataclass(frozen=True)
class CutShort:
    """A run begun and never finished (the program killed, the power lost): its row stays INCOMPLETE with
    the phase it reached, since no record was written and no verdict is made up for it."""

    serial: str
    #: Its run id (the run folder's name if the store has no row for it).
    run_id: str
    phase: str
    run_dir: str


def cut_short(data_dir: Path, store_path: Path) -> CutShort | None:
    """The run the ``.current-run`` marker names, if the local store does not hold it finished (blocking:
    call it off the loop). None when there is no marker, or its run was stored with a verdict (killed
    after the store took it: only the marker was left)."""
    from compass_eol.results.record import run_folder
    from compass_eol.results.store import SqliteStore
    marker = Path(data_dir) / ".current-run"
    if not marker.is_file():
        return None
    run_dir = Path(read_text(marker, MARKER_BYTES, "run marker", regular=True).strip())
    serial, row = run_dir.parent.name, None
    if Path(store_path).is_file():
        store = SqliteStore(store_path, create=False, busy_timeout_s=LOCAL_BUSY_S)
        try:         # an INCOMPLETE row has no run_dir yet: its folder is named by its start and id
            row = next((r for r in store.history(serial)
                        if run_folder(serial, r["started_utc"], r["run_id"]).name == run_dir.name), None)
        finally:
            store.close()
    if row is not None and row["verdict"] != INCOMPLETE:
        return None
    phase = (row or {}).get("phase") or ""
    return CutShort(serial, row["run_id"] if row else run_dir.name, phase, str(run_dir))


class RunStore:
    def __init__(self, writer: ResultsWriter, data_dir: Path, reserve: DiskReserve | None = None):
        self.w = writer
        self.data_dir = Path(data_dir)
        self.reserve = reserve or DiskReserve(data_dir, 0)
        self.problems: list[str] = []
        #: The stores that took the last final record (the local file, the line database's URL).
        self.took: list[str] = []
        #: Whether the last final record that no store took was noted in .unstored/ for the next start.
        self.spooled = False

    @classmethod
    async def open(cls, store_path: Path, line_url: str | None, data_dir: Path,
                   reserve_bytes: int = 0) -> RunStore:
        """The stores, and the space kept on the data disk for this cycle's records (DataDiskFull if the
        disk cannot give it: before any motion)."""
        reserve = DiskReserve(data_dir, reserve_bytes)
        await off_loop(f"keeping space on the data disk of {data_dir}", STORE_CALL_S, reserve.ensure)
        w = await off_loop(f"opening the results store {store_path}", STORE_CALL_S,
                           lambda: ResultsWriter(store_path, line_url, busy_timeout_s=LOCAL_BUSY_S))
        return cls(w, data_dir, reserve)

    async def release_reserve(self) -> bool:
        """The data disk is full: the space kept for the records given back (True if there was some)."""
        try:
            return await off_loop("releasing the space kept for the record", STORE_CALL_S, self.reserve.release)
        except Exception as e:
            self.problems.append(f"releasing the space kept for the record: {e}")
            return False

    # -- start of a run ----------------------------------------------------------------
    def _recover(self) -> list[str]:
        """Clean after a killed run, import records whose final save failed, sync the line."""
        notes = []
        marker = self.data_dir / ".current-run"
        for half_written in self.data_dir.glob("..current-run.*.tmp"):     # killed while writing the marker
            half_written.unlink(missing_ok=True)
        if marker.exists():
            run_dir = Path(read_text(marker, MARKER_BYTES, "run marker", regular=True).strip())
            n = remove_leftovers(run_dir) if run_dir.is_dir() else 0
            notes.append(f"an earlier run was cut short in {run_dir} ({n} temporary file(s) removed)")
            marker.unlink(missing_ok=True)
        spool = self.data_dir / ".unstored"
        for p in sorted(spool.glob("*.json")) if spool.is_dir() else []:
            rec_path = Path(json.loads(read_text(p, MARKER_BYTES, "note of an unstored run", regular=True))["record"])
            if rec_path.exists():
                self.w.save(json.loads(read_text(rec_path, RECORD_BYTES, "record", regular=True)))
            p.unlink()
            notes.append(f"stored the record {rec_path} that an earlier run could not store")
        self.w.sync()
        return notes

    async def recover(self) -> list[str]:
        try:
            return await off_loop("recovering the results store", 3 * STORE_CALL_S, self._recover)
        except Exception as e:          # the run can go on; the problem is in the record
            self.problems.append(f"results store recovery: {e}")
            return []

    async def mark_running(self, run_dir: Path) -> None:
        def write():
            self.data_dir.mkdir(parents=True, exist_ok=True)
            atomic_write_text(self.data_dir / ".current-run", str(run_dir.resolve()) + "\n")
        await self._try("marking the run", write)

    # -- during and at the end of a run ------------------------------------------------
    async def _try(self, what: str, fn, *args) -> bool:
        try:
            await off_loop(what, STORE_CALL_S, fn, *args)
            return True
        except Exception as e:
            self.problems.append(f"{what}: {str(e).splitlines()[0] if str(e) else type(e).__name__}")
            return False

    async def progress(self, rec, line: bool = False) -> None:
        """The run's row, INCOMPLETE with the phase it is in (best effort; the line database only if ``line``:
        at the start of the run, so the line sees it in progress, not at every phase)."""
        await self._try("storing the run's progress", self.w.save, store_doc(rec, False), line)
        if line and self.w.line_url is not None and self.w.line_up is False:     # the line's event, in the record
            note = (f"line database down ({self.w.last_error.splitlines()[0] if self.w.last_error else 'unreachable'}):"
                    f" the run is spooled in {self.w.local.name} for a later sync")
            if note not in rec.problems:
                rec.problems.append(note)

    async def final(self, rec, record_path: Path) -> bool:
        """The row with its verdict (the record is on disk); on failure the run is noted for the next start."""
        ok = await self._try(f"storing the verdict in {self.w.local.name}", self.w.save, store_doc(rec, True))
        self.spooled = False
        if not ok and record_path.is_file():
            self.spooled = await self._try("noting the unstored run", self._note_unstored, rec.run_id, record_path)
        await self._try("syncing the line database", self.w.sync)
        (self.data_dir / ".current-run").unlink(missing_ok=True)
        self.took = [self.w.local.name] if ok else []
        if ok and self.w.line_url is not None:
            try:
                pending = await off_loop("asking what the line database took", STORE_CALL_S, self.w.local.pending)
            except Exception:
                pending = [rec.run_id]
            if rec.run_id not in pending:
                self.took.append(self.w.line_url)
        return ok

    async def history(self, rec) -> list[dict]:
        """The serial's runs in the local store for the report (best effort: none if it is busy)."""
        try:
            runs = await off_loop("reading the unit's history", STORE_CALL_S, self.w.local.history_dirs, rec.serial)
        except Exception as e:
            self.problems.append(f"reading the unit's history: {str(e).splitlines()[0] if str(e) else type(e)}")
            return []
        runs = [h for h in runs if h["run_id"] != rec.run_id]
        return runs + [{"run_id": rec.run_id, "started_utc": rec.started_utc, "verdict": rec.verdict,
                        "station_id": rec.station_id, "run_dir": rec.run_dir}]

    async def suspects(self, rec) -> list[dict]:
        """A failed golden check's suspect units from the local store (best effort: none if it is busy)."""
        from compass_eol.quality.containment import suspects_before
        try:
            runs = await off_loop("reading the station's runs", STORE_CALL_S, self.w.local.runs, None, None,
                                  rec.station_id)
        except Exception as e:
            self.problems.append(f"listing the suspect units: {str(e).splitlines()[0] if str(e) else type(e)}")
            return []
        return suspects_before(runs, rec.started_utc)

    async def golden_history(self, rec, figures: list[str], last: int = 50) -> list[dict]:
        """The golden unit's earlier checks on this station, oldest first (best effort: none if it is busy)."""
        try:
            rows = await off_loop("reading the golden unit's checks", STORE_CALL_S, self.w.local.values, figures,
                                  rec.station_id)
        except Exception as e:
            self.problems.append(f"reading the golden unit's checks: {str(e).splitlines()[0] if str(e) else e}")
            return []
        checks: dict[str, dict] = {}
        for r in rows:
            mine = r["serial"] == rec.serial and r["run_id"] != rec.run_id
            if mine and r["verdict"] in ("GOLDEN-PASS", "GOLDEN-FAIL"):
                c = checks.setdefault(r["run_id"], {"run_id": r["run_id"], "started_utc": r["started_utc"],
                                                    "verdict": r["verdict"], "values": {}})
                c["values"][r["name"]] = r["value"]
        return sorted(checks.values(), key=lambda c: c["started_utc"])[-last:]

    def _note_unstored(self, run_id: str, record_path: Path) -> None:
        spool = self.data_dir / ".unstored"
        spool.mkdir(parents=True, exist_ok=True)
        atomic_write_text(spool / f"{run_id}.json", json.dumps({"record": str(record_path.resolve())}) + "\n")

    async def close(self) -> None:
        await self._try("closing the results store", self.w.close)
