"""Test helpers: driver objects pointed at a running simulated fixture."""

from __future__ import annotations

import asyncio

from compass_eol.fixture.compass.driver import CompassDriver, open_transport
from compass_eol.fixture.modbus.axis import ModbusAxis, ModbusLine
from compass_eol.fixture.reference import VectorNavReference
from compass_eol.sim.endpoints import with_endpoints


def fixture_config(sim):
    return with_endpoints(sim.config, sim.endpoints)


class Axes:
    """Async context: the three axes of a simulated station, connected."""

    def __init__(self, sim):
        cfg = fixture_config(sim)
        self.lines = {n: ModbusLine(c) for n, c in cfg.lines.items()}
        self.axes = {n: ModbusAxis(a, self.lines[a.line]) for n, a in cfg.axes.items()}

    async def __aenter__(self):
        for ln in self.lines.values():
            await ln.connect()
        return self.axes

    async def __aexit__(self, *exc):
        for ln in self.lines.values():
            ln.close()


def run(coro):
    return asyncio.run(coro)


def compass(sim, transport: str = "serial") -> CompassDriver:
    import dataclasses
    cfg = fixture_config(sim).compass
    return CompassDriver(open_transport(dataclasses.replace(cfg, transport=transport)))


def reference(sim) -> VectorNavReference:
    return VectorNavReference(fixture_config(sim).reference)


# -- waits on the simulator's state, not on the wall clock ------------------------------------
# A test waits for what it needs (fixture time passed, samples arrived, an axis stopped); the wall
# clock only bounds the wait so that a broken simulator fails the test instead of hanging it.
WALL_BOUND_S = 60.0


def wait_until(cond, what: str) -> None:
    import time
    deadline = time.monotonic() + WALL_BOUND_S
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"gave up waiting for {what}")
        time.sleep(0.002)


async def until(cond, what: str) -> None:
    import time
    deadline = time.monotonic() + WALL_BOUND_S
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"gave up waiting for {what}")
        await asyncio.sleep(0.002)


def fixture_s_later(sim, seconds: float):
    """A condition: ``seconds`` of fixture time have passed since now."""
    t = sim.clock.now() + seconds
    return lambda: sim.clock.now() >= t


def unit_booted(sim):
    return lambda: sim.clock.now() >= sim.firmware._boot_until


def read_samples(c, n: int) -> list:
    """Blocks of stream samples until at least ``n`` have arrived."""
    blocks, got = [], 0

    def more():
        nonlocal got
        b = c.read_samples(0.2)
        blocks.append(b)
        got += len(b)
        return got >= n
    wait_until(more, f"{n} stream samples")
    return blocks


class SteppedClock:
    """A monotonic clock stepped by the test (the panel's settle time: no test waits on the wall clock)."""

    def __init__(self):
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def own_ipv4() -> list[str]:
    """This machine's IPv4 addresses as `ip` lists them (not the code under test's way of finding them)."""
    import json
    import shutil
    import subprocess

    from .pg import require_service
    if not shutil.which("ip"):
        require_service("no `ip` command to list this machine's addresses (apt install iproute2)")
    out = json.loads(subprocess.run(["ip", "-j", "-4", "addr"], capture_output=True, text=True, check=True).stdout)
    addrs = [a["local"] for i in out for a in i.get("addr_info", [])]
    assert addrs
    return addrs


def old_schema_store(kind: str, tmp_path, request, write, docs: list[dict], name: str):
    """A store of an older schema, made by ``write(cursor, placeholder, real, blob, docs)`` in SQLite
    (``kind`` "sqlite", file ``name``) or in the test PostgreSQL database, and a function opening it with
    today's code (which migrates it)."""
    import sqlite3

    from compass_eol.results.store import PostgresStore, SqliteStore
    if kind == "sqlite":
        path = tmp_path / name
        with sqlite3.connect(path) as db:
            write(db.cursor(), "?", "REAL", "BLOB", docs)
        db.close()
        return lambda: SqliteStore(path, create=False)
    import psycopg
    url, _ = request.getfixturevalue("pg_url")
    with psycopg.connect(url) as db:
        write(db.cursor(), "%s", "DOUBLE PRECISION", "BYTEA", docs)
    return lambda: PostgresStore(url)
