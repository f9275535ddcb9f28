"""Where a station's records go: its own SQLite store always, and the line's PostgreSQL when configured.

The local store is also the spool: a run the line database did not take (it
was down, or went down mid-run) is marked pending there, and
:meth:`ResultsWriter.sync` (run automatically at the start and end of every
run, and by `compass-eol results sync`) uploads pending runs later. Uploads
are upserts by run id, so nothing is lost and nothing is stored twice.
While the line is down the station tries it again only every ``retry_s``,
so a dead database costs a run at most one connection timeout, and a line
database that accepts and then goes silent costs at most its statement
timeout plus a second (PostgresStore's socket watchdog). Calls may come from
any thread, one at a time (a lock serialises them).
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

from .record import RunRecord
from .secrets import display_url
from .store import PostgresStore, SqliteStore, StoreError

log = logging.getLogger(__name__)


class ResultsWriter:
    def __init__(self, local_path: str | Path, line_url: str | None = None, retry_s: float = 30.0,
                 busy_timeout_s: float = 10.0, create: bool = True):
        """``create``: make the station's store if it is not there (a station does; ``results sync`` does
        not: MissingStoreError)."""
        self.local = SqliteStore(local_path, create=create, busy_timeout_s=busy_timeout_s)
        self._lock = threading.RLock()
        self.line_url = line_url
        self.retry_s = retry_s
        self._line: PostgresStore | None = None
        self._next_try = 0.0
        self.last_error: str = ""
        #: Whether the line database was reachable at the last try (None: not tried yet): its changes are
        #: the line's events in the log.
        self.line_up: bool | None = None

    def _line_store(self) -> PostgresStore | None:
        if self.line_url is None:
            return None
        if self._line is None:
            if time.monotonic() < self._next_try:
                return None
            try:
                self._line = PostgresStore(self.line_url)
            except StoreError as e:
                self._down(e)
                return None
            if self.line_up is not True:
                log.info("line database %s up", display_url(self.line_url))
            self.line_up = True
        return self._line

    def _down(self, e: Exception) -> None:
        if self.line_up is not False:
            log.info("line database down: %s; runs are spooled in %s, the line retried every %g s", e,
                     self.local.name, self.retry_s)
        self.line_up = False
        self.last_error = str(e)
        if self._line is not None:
            try:
                self._line.close()
            except Exception:           # a broken connection may fail to close; it is gone either way
                pass
        self._line = None
        self._next_try = time.monotonic() + self.retry_s

    def save(self, rec: RunRecord | dict, line: bool = True) -> bool:
        """Store locally; try the line (unless ``line`` is False: the run is then pending for it).
        Returns False if the run is left pending for the line."""
        doc = rec.to_json() if isinstance(rec, RunRecord) else rec
        with self._lock:
            self.local.save(doc)
            if self.line_url is None:
                return True
            store = self._line_store() if line else None
            if store is not None:
                try:
                    store.save(doc)
                    self.local.clear_pending(doc["run_id"])
                    return True
                except StoreError as e:
                    self._down(e)
            self.local.mark_pending(doc["run_id"])
            log.info("run %s spooled for the line database in %s", doc["run_id"], self.local.name)
            return False

    def sync(self, force: bool = False) -> tuple[int, int]:
        """Upload pending runs to the line store; returns (uploaded, still pending)."""
        if self.line_url is None:
            return 0, 0
        with self._lock:
            return self._sync(force)

    def _sync(self, force: bool) -> tuple[int, int]:
        if force:
            self._next_try = 0.0
        pending = self.local.pending()
        line = self._line_store() if pending else None
        done = 0
        for run_id in pending:
            if line is None:
                break
            doc = self.local.record(run_id)
            try:
                if doc is not None:
                    line.save(doc)
                self.local.clear_pending(run_id)
                done += 1
            except StoreError as e:
                self._down(e)
                break
        if done:
            log.info("synced %d run(s) to the line database; %d still pending", done, len(pending) - done)
        return done, len(pending) - done

    def close(self) -> None:
        with self._lock:
            self.local.close()
            if self._line is not None:
                self._line.close()
