"""Test helpers: driver objects pointed at a running simulated fixture."""

from __future__ import annotations

import asyncio

from fixture.compass.driver import CompassDriver, open_transport
from fixture.modbus.axis import ModbusAxis, ModbusLine
from fixture.reference import VectorNavReference
from fixture.sim.endpoints import with_endpoints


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
