"""The line dashboard (``compass-eol line``): every station of a line from its PostgreSQL database, read
only, in the browser, served like the panel (the same access rules: loopback without a token, a token
otherwise; no state-changing route at all).

One :class:`LineBoard` reads the database off the event loop: the stations' heartbeats every
``STATES_S`` (so a station that stops shows down within its heartbeat interval), the line's figures
(results/line.py) every ``FIGURES_S`` and whenever a station's state changes. Viewers get the board as
server-sent events: the whole board on connect, then each new one.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import threading

from compass_eol.quality.config import DEFAULT_DRIFT_FIGURES
from compass_eol.results import line
from compass_eol.results.store import PostgresStore, StoreError
from compass_eol.stations.offloop import off_loop

from .events import Hub

#: Seconds between reads of the heartbeats, and between reads of the figures when nothing changes.
STATES_S = 1.0
FIGURES_S = 10.0
#: Seconds between boards sent when nothing but the heartbeats' ages changed.
PUBLISH_S = 5.0
#: Wall seconds one read of the board may take before the board says the database is not answering.
READ_TIMEOUT_S = 30.0
CHART_POINTS = 60


class LineBoard:
    def __init__(self, url: str, shifts: line.Shifts | None = None, hours: int = 24,
                 figures=DEFAULT_DRIFT_FIGURES, states_s: float = STATES_S, figures_s: float = FIGURES_S):
        self.url, self.shifts, self.hours, self.figures = url, shifts or line.Shifts(), hours, tuple(figures)
        self.states_s, self.figures_s = states_s, figures_s
        self.hub = Hub()
        self.board: dict = {"stations": [], "figures": {}, "error": "connecting to the line database"}
        self._store: PostgresStore | None = None
        self._lock = threading.Lock()           # one query at a time on the one connection
        self._task: asyncio.Task | None = None

    # -- reading (in a worker thread) ----------------------------------------------------
    def query(self, fn):
        """``fn(store)`` on the board's connection (opened again after a failure)."""
        with self._lock:
            try:
                self._store = self._store or PostgresStore(self.url)
                return fn(self._store)
            except StoreError:
                if self._store is not None:
                    self._store.close()
                self._store = None
                raise

    def figures_now(self, states: list[dict]) -> dict:
        return self.query(lambda store: line.board_figures(store, states, self.shifts, self.hours, self.figures,
                                                           CHART_POINTS))

    # -- the poll (on the loop) -----------------------------------------------------------
    async def poll(self) -> None:
        """Heartbeats every ``states_s``; the figures every ``figures_s`` and when a station changes; the board
        to the viewers when either was read anew, and every ``PUBLISH_S`` for the heartbeats' ages."""
        last_states, next_figures, next_publish = None, 0.0, 0.0
        loop = asyncio.get_running_loop()
        while True:
            try:
                states = await off_loop("reading the stations' heartbeats", READ_TIMEOUT_S, self.query,
                                        line.station_states)
                changed, figures = _essence(states) != last_states, None
                if changed or loop.time() >= next_figures:
                    figures = await off_loop("reading the line's figures", READ_TIMEOUT_S, self.figures_now, states)
                    next_figures = loop.time() + self.figures_s
                last_states = _essence(states)
                if changed or figures is not None or loop.time() >= next_publish or self.board.get("error"):
                    self._publish({"stations": states, "figures": figures or self.board.get("figures") or {},
                                   "error": ""})
                    next_publish = loop.time() + PUBLISH_S
            except Exception as e:      # the database is down or slow: the board says so and keeps trying
                self._publish({**self.board, "error": f"the line database: {str(e).splitlines()[0]}"})
            await asyncio.sleep(self.states_s)

    def _publish(self, board: dict) -> None:
        board = {**board, "read_utc": line.iso(dt.datetime.now(dt.UTC))}
        self.board = board
        self.hub.publish("board", board)

    def start(self) -> None:
        self._task = asyncio.ensure_future(self.poll())

    async def shutdown(self, reason: str) -> None:
        """The server is stopping: the poll ends, then the event streams."""
        if self._task is not None:
            self._task.cancel()
        self.hub.close()
        await off_loop("closing the line database", 15.0, self.close)

    def close(self) -> None:
        with self._lock:
            if self._store is not None:
                self._store.close()
                self._store = None


def _essence(states: list[dict]) -> list:
    """What makes the figures worth reading again: a state, a phase, a verdict, down or not (not the age)."""
    return [(s["station_id"], s["state"], s.get("phase"), str(s.get("last")), bool(s["down"])) for s in states]
