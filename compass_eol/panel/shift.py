"""The shift's counters and the station's latest units, read from the results store (a restart keeps them).

The shift starts when the operator resets it; that instant is kept in a small
file under the data directory (written atomically), so a panel restarted in
the middle of a shift counts from the same start. Counts are runs by verdict;
yield and first-pass yield are over units, as `compass-eol results summary`
counts them (results/query.py): ERROR and ABORTED runs are counted apart and
never judge a unit.
"""

from __future__ import annotations

import datetime as dt
import json
from dataclasses import dataclass
from pathlib import Path

from compass_eol.common.fileio import atomic_write_text, read_text
from compass_eol.results.query import unit_yield
from compass_eol.results.record import FINAL, UNIDENTIFIED, run_folder
from compass_eol.results.store import open_store

VERDICTS = FINAL
HISTORY = 20


def utc_now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


@dataclass(frozen=True)
class ShiftBook:
    station_id: str
    data_dir: Path
    store_path: Path

    @property
    def file(self) -> Path:
        return self.data_dir / "panel" / f"shift-{self.station_id}.json"

    def started(self) -> str:
        """The shift's start (UTC, ISO): the last reset, or now for a station that never had one."""
        try:
            return json.loads(read_text(self.file, 4096, "shift file", regular=True))["started_utc"]
        except (ValueError, KeyError, TypeError):      # missing, unreadable (an InputError), or not ours
            return self.reset()

    def reset(self) -> str:
        now = utc_now()
        self.file.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.file, json.dumps({"station_id": self.station_id, "started_utc": now}) + "\n")
        return now

    def read(self) -> dict:
        """Counters since the shift's start and the station's latest units (blocking: call off the loop)."""
        since = self.started()
        if not self.store_path.exists():
            return {"started_utc": since, "counts": dict.fromkeys(VERDICTS, 0), "units": 0, "yield_pct": None,
                    "fpy_pct": None, "history": []}
        store = open_store(self.store_path, create=False)
        try:
            runs = [r for r in store.runs(since=since, station=self.station_id) if r["verdict"] in VERDICTS]
            latest = [r for r in store.runs(station=self.station_id, limit=HISTORY + 5, newest_first=True)
                      if r["verdict"] in VERDICTS][:HISTORY]
        finally:
            store.close()
        y = unit_yield(runs)
        return {"started_utc": since, "counts": {v: sum(r["verdict"] == v for r in runs) for v in VERDICTS},
                "units": y.units, "yield_pct": y.final_yield_pct, "fpy_pct": y.fpy_pct,
                "history": [self._entry(r) for r in latest]}

    def _entry(self, r: dict) -> dict:
        serial = r["serial"] or ""
        folder = self.data_dir / run_folder(serial, r["started_utc"], r["run_id"])
        has_report = (folder / "report.html").is_file()
        return {"serial": serial, "verdict": r["verdict"], "started_utc": r["started_utc"],
                "reason": r["reason"] or "", "phase": r["phase"] or "",
                "report": report_url(serial, folder.name) if has_report else ""}


def report_url(serial: str, folder: str) -> str:
    return f"/runs/{serial or UNIDENTIFIED}/{folder}/report.html"
