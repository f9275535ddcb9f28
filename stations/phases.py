"""Phases as data, and the runner that runs them (OpenHTF style).

A phase is a named coroutine with its own timeout and the names of what it
produces; the recipe lists which phases run. The runner runs them in order,
records each one's status and duration, and stops at the first one that
does not finish, turning what ended it into a verdict:

- FAIL: the unit is defective (a dead sensor axis, with its response as
  the failed measurement; a fit that cannot be made stable);
- ABORTED: the operator (Ctrl-C, SIGTERM, SIGHUP) or the e-stop;
- ERROR: anything about the station: a fixture device, the reference, the
  store, a phase over its timeout, or a bug (named as such).

The runner never runs the safe state or writes anything: the controller does
that after it returns, safe state first.
"""

from __future__ import annotations

import asyncio
import dataclasses
import time
import traceback
from collections.abc import Awaitable, Callable
from typing import Any

from calibration.errors import CalibrationError, SensorFaultError, UnstableModelError
from fixture.errors import EmergencyStopActive, FixtureError
from fixture.modbus.axis import AxisAlarmError
from results.store import StoreError

from . import verdict as V


class StationFault(Exception):
    """Something about the station (not the unit) stops the run: ERROR."""


@dataclasses.dataclass(frozen=True)
class Phase:
    name: str
    run: Callable[[Any], Awaitable[None]]
    #: Wall seconds the phase may take, from the cycle's state (recipe, time scale).
    timeout_s: Callable[[Any], float]
    #: Names of what the phase leaves on the cycle for later phases (documentation and checks).
    produces: tuple[str, ...] = ()


@dataclasses.dataclass
class Outcome:
    """How the phases ended: verdict None means every phase finished (the limits decide)."""

    verdict: str | None = None
    phase: str = ""
    reason: str = ""
    measurement: V.Measurement | None = None
    traceback: str = ""
    #: What ended the phases (None if they all finished).
    exc: BaseException | None = None


def _leaf(e: BaseException) -> BaseException:
    """The exception that started it, out of a TaskGroup's group (its siblings were only cancelled)."""
    while isinstance(e, BaseExceptionGroup):
        real = [x for x in e.exceptions if not isinstance(x, asyncio.CancelledError)]
        e = (real or list(e.exceptions))[0]
    return e


def classify(e: BaseException, phase: str, estop_alarms: tuple[int, ...]) -> Outcome:
    """The verdict an exception that ended ``phase`` stands for."""
    e = _leaf(e)
    first = (str(e).splitlines() or [type(e).__name__])[0]
    if isinstance(e, (KeyboardInterrupt, asyncio.CancelledError)):
        return Outcome(V.ABORTED, phase, "interrupted by the operator")
    if isinstance(e, AxisAlarmError) and e.code in estop_alarms:
        return Outcome(V.ABORTED, phase, f"emergency stop: {first}")
    if isinstance(e, EmergencyStopActive):
        return Outcome(V.ABORTED, phase, first)
    if isinstance(e, SensorFaultError) and e.measurement:
        m = V.Measurement(e.measurement, e.value, "", e.low, None, V.FAIL, f"x >= {e.low:g}")
        return Outcome(V.FAIL, phase, first, m)
    if isinstance(e, UnstableModelError):
        return Outcome(V.FAIL, phase, first)
    # OSError covers TimeoutError, so a device's own timeout and an OffLoopTimeout too
    if isinstance(e, (FixtureError, CalibrationError, StoreError, OSError, StationFault)):
        return Outcome(V.ERROR, phase, first)
    # a bug: still an ERROR of the station, with the traceback kept for the record
    return Outcome(V.ERROR, phase, f"internal error: {type(e).__name__}: {first}",
                   traceback="".join(traceback.format_exception(e)))


class PhaseRunner:
    """Runs phases in order; ``on_enter(name)`` is called before each (progress, store)."""

    def __init__(self, phases: list[Phase], estop_alarms: tuple[int, ...] = (0xE0,)):
        self.phases = phases
        self.estop_alarms = estop_alarms
        #: {name, status, seconds, reason?} per phase run, in order.
        self.records: list[dict] = []
        self.current = ""

    async def run(self, cycle, on_enter: Callable[[str], Awaitable[None]]) -> Outcome:
        for ph in self.phases:
            self.current = ph.name
            t0 = time.monotonic()
            try:
                await on_enter(ph.name)
                limit = ph.timeout_s(cycle)
                try:
                    async with asyncio.timeout(limit):
                        await ph.run(cycle)
                except TimeoutError as e:
                    if e.args:          # a device's own timeout, not the phase's
                        raise
                    raise StationFault(f"phase {ph.name} did not finish within its {limit:.0f} s timeout") from None
            except BaseException as e:      # every way out becomes a verdict; the controller makes it safe
                if isinstance(e, asyncio.CancelledError):
                    task = asyncio.current_task()
                    if task is not None:
                        task.uncancel()     # handled here: later awaits (the safe state) must not be cancelled
                out = classify(e, ph.name, self.estop_alarms)
                out.exc = e
                self._note(ph.name, t0, out)
                return out
            self.records.append({"name": ph.name, "status": "done", "seconds": round(time.monotonic() - t0, 4)})
        self.current = ""
        return Outcome()

    def _note(self, name: str, t0: float, out: Outcome) -> None:
        status = {V.FAIL: "fail", V.ABORTED: "aborted"}.get(out.verdict, "error")
        self.records.append({"name": name, "status": status, "seconds": round(time.monotonic() - t0, 4),
                             "reason": out.reason})
