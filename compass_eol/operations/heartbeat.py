"""The station's heartbeat and live state in the line database (its row of station_state), from a
thread of its own.

The station says what it is doing with :meth:`Heartbeat.set`, which never blocks and never raises: the
latest state wins, and the thread writes it at once, then again every ``results.heartbeat_s``. A line
database that is down, slow or silent costs this thread one bounded call per beat (PostgresStore's
connect timeout, statement timeout and socket watchdog) and never reaches the loop, the fixture or the
run. :meth:`Heartbeat.stop` writes the station's last state ("stopped", and why) once, bounded, so a
dashboard shows a station that was stopped as down at once; a station that dies without stopping shows
down once its heartbeat is two intervals old (results/line.py). The thread is never killed: it is told
to stop and finishes its one call.
"""

from __future__ import annotations

import enum
import os
import socket
import threading

from compass_eol.results.store import PostgresStore

#: Wall seconds stop() waits for the last write: connect (3 s) and a statement (5 s), with the watchdog.
STOP_WAIT_S = 10.0


class StationState(enum.StrEnum):
    IDLE = "idle"
    RUNNING = "running"
    #: The fixture needs a person (stations/attention.py) or the station cannot start a run.
    DOWN = "down"
    #: The station's process has ended (or its station object was closed).
    STOPPED = "stopped"


class Heartbeat:
    """Writes one station's state to the line database; a no-op without one (``url`` None)."""

    def __init__(self, url: str | None, station_id: str, line_id: str, interval_s: float, about: dict):
        self.url, self.station_id, self.line_id, self.interval_s = url, station_id, line_id, interval_s
        self._lock = threading.Lock()
        self._state = StationState.IDLE
        self._doc = {"host": socket.gethostname(), "pid": os.getpid(), **about}
        self._wake, self._stopping = threading.Event(), threading.Event()
        self._thread: threading.Thread | None = None
        #: Beats written, and why the last one failed ("" if it did not).
        self.beats, self.last_error = 0, ""

    def start(self) -> Heartbeat:
        if self.url is not None and self._thread is None:
            self._thread = threading.Thread(target=self._beat, name=f"heartbeat {self.station_id}", daemon=True)
            self._thread.start()
        return self

    def set(self, state: StationState, **fields) -> None:
        """The station's state now, with what goes with it (unit, phase, why down); written at once."""
        with self._lock:
            self._state = state
            keep = {k: v for k, v in self._doc.items() if k in ("host", "pid", "recipe", "slots", "planned_cycle_s",
                                                               "last", "golden", "drift")}
            self._doc = {**keep, **fields}
        self._wake.set()

    def update(self, **fields) -> None:
        """Fields added to the state as it is (the last verdicts, the drift state)."""
        with self._lock:
            self._doc = {**self._doc, **fields}
        self._wake.set()

    def snapshot(self) -> tuple[StationState, dict]:
        with self._lock:
            return self._state, dict(self._doc)

    def stop(self, why: str = "the station was closed") -> None:
        """The last state (stopped, and why), written once, then the thread ends."""
        self.set(StationState.STOPPED, detail=why)
        self._stopping.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(STOP_WAIT_S)     # a daemon: if the database hangs past that, it goes with us
            self._thread = None

    def _beat(self) -> None:
        store = None
        while True:
            self._wake.wait(self.interval_s)
            self._wake.clear()
            last = self._stopping.is_set()
            state, doc = self.snapshot()
            try:
                store = store or PostgresStore(self.url)
                store.put_state(self.station_id, self.line_id, str(state), self.interval_s, doc)
                self.beats, self.last_error = self.beats + 1, ""
            except Exception as e:      # a heartbeat never dies of its database: StoreError, or anything else
                self.last_error = str(e).splitlines()[0] if str(e) else type(e).__name__
                if store is not None:
                    store.close()
                store = None
            if last:
                break
        if store is not None:
            store.close()
