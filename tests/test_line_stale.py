"""The line dashboard when its database cannot be read: every card says how old it is and that it is stale,
a station whose heartbeat aged past two intervals is unknown (not running), and the read time is the last
one that succeeded, on the database's clock. A TCP proxy in front of PostgreSQL freezes (forwards nothing)
and closes; the board's clock is injected, so the ages are the test's, never a sleep's."""

from __future__ import annotations

import asyncio
import datetime as dt
import time

import pytest

from compass_eol.panel.dashboard import LineBoard
from compass_eol.results import line
from compass_eol.results.store import PostgresStore

from .pg import TcpProxy

pytestmark = pytest.mark.pg

INTERVAL_S = 2.0


class Clock:
    """The board's monotonic clock, moved by the test."""

    def __init__(self):
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


async def _until(cond, what: str, timeout_s: float = 30.0):
    """Poll ``cond`` on the loop until it holds (bounded; the bound is no claim about how fast)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if got := cond():
            return got
        await asyncio.sleep(0.02)
    raise AssertionError(f"never: {what}")


def _line(url: str) -> None:
    s = PostgresStore(url)
    s.put_state("ST-RUN", "L1", "running", INTERVAL_S, {"phase": "home", "units": {"1": "SN1"}})
    s.put_state("ST-IDLE", "L1", "idle", INTERVAL_S, {})
    s.put_state("ST-STOP", "L1", "stopped", INTERVAL_S, {"detail": "SIGTERM received"})
    s.put_state("ST-GONE", "L1", "running", INTERVAL_S, {"phase": "fit"})       # silent for 10 s already
    s._rows("UPDATE station_state SET heartbeat_utc = %s WHERE station_id = 'ST-GONE' RETURNING 1",
            ((line.database_now(s) - dt.timedelta(seconds=10)).isoformat(),))
    s.close()


def _db_now(url: str) -> dt.datetime:
    s = PostgresStore(url)
    try:
        return line.database_now(s)
    finally:
        s.close()


def test_a_frozen_then_closed_line_database_makes_every_card_stale_and_old_heartbeats_unknown(pg_url):
    url, _ = pg_url
    _line(url)
    proxy = TcpProxy()
    proxy.up()
    clock = Clock()
    board = LineBoard(proxy.url(url), states_s=0.5, clock=clock)

    async def scenario():
        before = _db_now(url)
        assert await board.read_once(True)
        after = _db_now(url)
        b = board.board_now()
        read = dt.datetime.fromisoformat(b["read_utc"])
        # dated by the database: between two readings of its clock (to the millisecond the board writes)
        assert before - dt.timedelta(milliseconds=1) <= read <= after
        assert not b["stale"] and not b["error"] and b["read_age_s"] == 0.0
        cards = {s["station_id"]: s for s in b["stations"]}
        assert not any(s["stale"] or s["unknown"] for s in cards.values())
        assert cards["ST-STOP"]["down"] == "SIGTERM received" and cards["ST-RUN"]["state"] == "running"
        at_read = {k: s["age_s"] for k, s in cards.items()}

        proxy.silent.set()                           # the database stops answering: the next read hangs
        hanging = asyncio.ensure_future(board.read_once(False))
        await asyncio.sleep(0.2)
        assert not hanging.done()
        clock.t += board.stale_after_s + 0.1         # past the reads the board may miss, short of 2 beats
        b = board.board_now()
        assert b["stale"] and "has not answered" in b["error"]
        assert dt.datetime.fromisoformat(b["read_utc"]) == read          # the last read that succeeded
        since = (dt.datetime.fromisoformat(b["now_utc"]) - read).total_seconds()
        assert abs(since - (board.stale_after_s + 0.1)) < 0.002          # the database's time, aged by the board
        assert all(s["stale"] for s in b["stations"]) and b["stations"]
        for s in b["stations"]:                      # aged on the board's clock, never "0 s ago"
            assert s["age_s"] == round(at_read[s["station_id"]] + board.stale_after_s + 0.1, 1)
            assert s["shown_age_s"] == round(board.stale_after_s + 0.1, 1)
        running = next(s for s in b["stations"] if s["station_id"] == "ST-RUN")
        assert not running["unknown"]                # less than two beats old: still what it last said
        gone = next(s for s in b["stations"] if s["station_id"] == "ST-GONE")
        assert gone["down"] == line.silent(gone["age_s"], INTERVAL_S) and gone["age_s"] > 10   # silent longer now

        clock.t += 2 * INTERVAL_S                    # now every heartbeat is more than two intervals old
        b = board.board_now()
        cards = {s["station_id"]: s for s in b["stations"]}
        assert all(s["stale"] for s in cards.values())
        assert "may have stopped" in cards["ST-RUN"]["unknown"] and "may have stopped" in cards["ST-IDLE"]["unknown"]
        assert cards["ST-STOP"]["down"] == "SIGTERM received"        # it said so itself before the outage

        proxy.down()                                 # and closes: the hanging read fails, the board says why
        await _until(lambda: hanging.done(), "the hanging read to end")
        b = board.board_now()
        assert b["stale"] and b["error"].startswith("the line database:") and "has not answered" not in b["error"]
        assert dt.datetime.fromisoformat(b["read_utc"]) == read
        assert await board.read_once(False) and board.error        # refused: still stale
        assert board.board_now()["stale"]

        proxy.silent.clear()
        proxy.up()                                   # back: one read and the board is fresh again
        for _ in range(100):
            if not await board.read_once(False) or not board.error:
                break
            await asyncio.sleep(0.1)
        b = board.board_now()
        assert not b["stale"] and not any(s["stale"] or s["unknown"] for s in b["stations"])
        assert dt.datetime.fromisoformat(b["read_utc"]) > read
    try:
        asyncio.run(scenario())
    finally:
        proxy.down()
        board.close()


def test_the_tick_publishes_a_stale_board_while_the_read_hangs(pg_url):
    """The poll is stuck in a read on a silent database; the tick still sends the viewers a stale board."""
    url, _ = pg_url
    _line(url)
    proxy = TcpProxy()
    proxy.up()
    clock = Clock()
    board = LineBoard(proxy.url(url), states_s=0.05, clock=clock)

    async def scenario():
        sub = board.hub.subscribe()
        board.start()
        try:
            await _until(lambda: board.reading is not None and not board.error, "the first read")
            proxy.silent.set()
            clock.t += board.stale_after_s + 2 * INTERVAL_S + 0.1
            while True:                               # the boards sent, until a stale one
                event, text = await sub.get(30) or ("", "")
                assert event, "no board sent in 30 s"
                if event == "board" and '"stale":true' in text and '"read_utc":null' not in text:
                    break
            assert '"unknown":"last heartbeat' in text and '"running"' in text      # ST-RUN: unknown now
            assert "has not answered" in text and not board.error     # sent while the read still hangs
            proxy.down()                              # the hanging read ends (its error the poll's, not lost)
            await _until(lambda: board.error, "the read's error")
        finally:
            await board.shutdown("test")
    try:
        asyncio.run(scenario())
    finally:
        proxy.down()
