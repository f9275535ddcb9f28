"""Retention (``results prune``): a PASS production unit's plot series and raw data files go once it is
older than the station's ``results.keep_pass_data_months``; everything else stays.

Kept for every run: its row, its record (in the store and on disk), its measurements and its report; kept
whole: every run that did not PASS (a FAIL, an ERROR, an ABORTED, a golden check: the evidence a quality
engineer goes back to), and engineering runs. Removed from an old PASS: its plot series in the store
(``run_series``) and, on the station, the raw data files its record lists (the calibration dataset and
streams, the verification streams and errors), each only inside the station's data directory. What was
removed is written to the ``pruned`` table, so a run is pruned once and a report drawn later can say why
its plots are missing.
"""

from __future__ import annotations

import datetime as dt
import json
from dataclasses import dataclass, field
from pathlib import Path

from .store import RECORD_SQL, record_doc

#: The record's ``files`` entries that are raw data (params.json, the record and the report stay).
RAW_FILES = ("calibration_dataset", "calibration_streams", "verification_streams", "verification_errors")
BATCH = 500


def months_before(now: dt.datetime, months: int) -> str:
    """``now`` minus calendar months (the day held to the month's length), in the stored UTC form."""
    y, m = divmod(now.year * 12 + now.month - 1 - months, 12)
    day = min(now.day, [31, 29 if y % 4 == 0 and (y % 100 or y % 400 == 0) else 28, 31, 30, 31, 30, 31, 31, 30,
                        31, 30, 31][m])
    return now.replace(year=y, month=m + 1, day=day).astimezone(dt.UTC).isoformat(timespec="seconds")


@dataclass
class Pruned:
    runs: int = 0
    series: int = 0
    series_bytes: int = 0
    files: int = 0
    file_bytes: int = 0
    #: Files a record names that were not removed, and why (outside the data directory, a bad name).
    refused: list[str] = field(default_factory=list)


def prune(store, before: str, data_dir: Path | None, dry_run: bool = False) -> Pruned:
    """Prune the PASS production runs started before ``before`` that were not pruned yet. ``data_dir``: the
    station's (its raw files go too), or None (the line database: the series only)."""
    out, after = Pruned(), ("", "")
    while batch := _batch(store, before, after):
        after = batch[-1][:2]
        sizes = dict(store._rows(f"SELECT run_id, length(series) FROM run_series WHERE run_id IN "
                                 f"({', '.join('?' * len(batch))})", [b[1] for b in batch]))
        done = []
        for _, run_id, *record in batch:
            files = _raw_files(record_doc(*record), data_dir, out) if data_dir is not None else []
            out.runs += 1
            out.series += run_id in sizes
            out.series_bytes += int(sizes.get(run_id) or 0)
            out.files += len(files)
            out.file_bytes += sum(f.stat().st_size for f in files)
            done.append((run_id, int(sizes.get(run_id) or 0), files))
        if not dry_run:
            _apply(store, done)
    return out


def _batch(store, before: str, after: tuple[str, str]) -> list[tuple]:
    return store._rows(f"SELECT r.started_utc, r.run_id, {RECORD_SQL.format(t='r.')} FROM runs r WHERE "
                       "r.verdict = 'PASS' AND (r.mode IS NULL OR r.mode = 'production') AND r.started_utc < ? AND "
                       "(r.started_utc > ? OR "
                       "(r.started_utc = ? AND r.run_id > ?)) AND NOT EXISTS (SELECT 1 FROM pruned p WHERE "
                       f"p.run_id = r.run_id) ORDER BY r.started_utc, r.run_id LIMIT {BATCH}",
                       (before, after[0], after[0], after[1]))


def _raw_files(doc: dict, data_dir: Path, out: Pruned) -> list[Path]:
    """The run's raw data files that exist, each checked to lie inside the data directory."""
    base = data_dir.resolve()
    run_dir = Path(doc.get("run_dir") or "")
    files = []
    for key in RAW_FILES:
        entry = (doc.get("files") or {}).get(key)
        if not entry:
            continue
        name = str(entry.get("path", ""))
        p = (run_dir / name).resolve()
        if "/" in name or name.startswith(".") or not p.is_relative_to(base):
            out.refused.append(f"{run_dir / name}: not a file of the data directory {base}; left as it is")
            continue
        if p.is_file():
            files.append(p)
    return files


def _apply(store, done: list[tuple]) -> None:
    """The files first, then the store (series gone, the run marked pruned): a prune cut short between the
    two is finished by the next one (a file already gone is not listed again)."""
    for _, _, files in done:
        for f in files:
            f.unlink(missing_ok=True)
    now = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
    with store._tx():
        cur = store.db.cursor()
        for run_id, nbytes, files in done:
            cur.execute(store._sql("DELETE FROM run_series WHERE run_id = ?"), (run_id,))
            cur.execute(store._sql("INSERT INTO pruned VALUES (?, ?, ?, ?)"),
                        (run_id, now, nbytes, json.dumps([f.name for f in files])))
