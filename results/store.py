"""The station's results store: SQLite under the data directory (no server needed).

One row per run (append-only: a retest of a serial is a new run), its
measurements in their own table. The record is stored when the run starts
(verdict INCOMPLETE) and updated at every phase, so a crash leaves an
INCOMPLETE run rather than nothing. The schema version is kept in the
database; docs/results.md documents the tables.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

from .record import RunRecord

SCHEMA_VERSION = 1
SCHEMA = """
CREATE TABLE IF NOT EXISTS schema_version (version INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    run_id TEXT PRIMARY KEY,
    serial TEXT NOT NULL,
    station_id TEXT NOT NULL,
    recipe_name TEXT NOT NULL,
    recipe_version TEXT NOT NULL,
    recipe_sha256 TEXT NOT NULL,
    started_utc TEXT NOT NULL,
    ended_utc TEXT,
    verdict TEXT NOT NULL,
    phase TEXT,
    reason TEXT,
    record TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS runs_serial ON runs (serial, started_utc);
CREATE TABLE IF NOT EXISTS measurements (
    run_id TEXT NOT NULL REFERENCES runs (run_id),
    name TEXT NOT NULL,
    value REAL,
    units TEXT NOT NULL,
    low REAL,
    high REAL,
    outcome TEXT NOT NULL,
    PRIMARY KEY (run_id, name)
);
"""


class SqliteStore:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(self.path, timeout=10.0)
        self.db.execute("PRAGMA journal_mode=WAL")
        with self.db:
            self.db.executescript(SCHEMA)
            row = self.db.execute("SELECT version FROM schema_version").fetchone()
            if row is None:
                self.db.execute("INSERT INTO schema_version VALUES (?)", (SCHEMA_VERSION,))
            elif row[0] > SCHEMA_VERSION:
                raise ValueError(f"{self.path}: results schema {row[0]} is newer than this software's "
                                 f"{SCHEMA_VERSION}; upgrade compass-eol")

    def close(self) -> None:
        self.db.close()

    def save(self, rec: RunRecord) -> None:
        """Insert or update one run (its measurements replaced), in one transaction."""
        doc = rec.to_json()
        r = rec.recipe
        with self.db:
            self.db.execute(
                "INSERT INTO runs VALUES (?,?,?,?,?,?,?,?,?,?,?,?) ON CONFLICT (run_id) DO UPDATE SET "
                "serial=excluded.serial, ended_utc=excluded.ended_utc, verdict=excluded.verdict, "
                "phase=excluded.phase, reason=excluded.reason, record=excluded.record",
                (rec.run_id, rec.serial, rec.station_id, r.get("name", ""), r.get("version", ""),
                 r.get("sha256", ""), rec.started_utc, rec.ended_utc or None, rec.verdict or "INCOMPLETE",
                 rec.phase or None, rec.reason or None, json.dumps(doc, default=str)))
            self.db.execute("DELETE FROM measurements WHERE run_id = ?", (rec.run_id,))
            self.db.executemany("INSERT INTO measurements VALUES (?,?,?,?,?,?,?)",
                                [(rec.run_id, m["name"], m["value"], m["units"], m["low"], m["high"], m["outcome"])
                                 for m in rec.measurements])

    def history(self, serial: str) -> list[dict]:
        rows = self.db.execute("SELECT run_id, started_utc, verdict, phase, reason FROM runs WHERE serial = ? "
                               "ORDER BY started_utc, run_id", (serial,)).fetchall()
        return [dict(zip(("run_id", "started_utc", "verdict", "phase", "reason"), r)) for r in rows]

    def record(self, run_id: str) -> dict | None:
        row = self.db.execute("SELECT record FROM runs WHERE run_id = ?", (run_id,)).fetchone()
        return None if row is None else json.loads(row[0])
