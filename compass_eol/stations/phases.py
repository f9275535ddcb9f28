"""Phases as data, and what ends one means (OpenHTF style).

A phase is a named coroutine with its own timeout; the recipe lists which
phases run. The fixture's cycle (stations/slots.py) runs them in order,
records each one's status and duration, and ends a unit at the first phase
it does not finish, turning what ended it into a verdict (``classify``):

- FAIL: the unit is defective (a dead sensor axis, with its response as
  the failed measurement; a fit that cannot be made stable);
- ABORTED: the operator (Ctrl-C, SIGTERM, SIGHUP), the e-stop, the guard opened or the light curtain
  broken;
- ERROR: anything about the station: a fixture device, the reference, the
  store, a phase over its timeout, or a bug (named as such).

The cycle never runs the safe state or writes anything: the controller does
that after it returns, safe state first.
"""

from __future__ import annotations

import asyncio
import dataclasses
import traceback
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING

from compass_eol.calibration.errors import CalibrationError, SensorFaultError, UnstableModelError
from compass_eol.common.errors import DeviceError
from compass_eol.fixture.errors import EmergencyStopActive, FixtureError, GuardOpen
from compass_eol.fixture.modbus.axis import AxisAlarmError
from compass_eol.recipes.recipe import PhaseName
from compass_eol.results.record import Outcome as MeasurementOutcome
from compass_eol.results.record import Verdict
from compass_eol.results.store import StoreError

from . import verdict as verdicts

if TYPE_CHECKING:
    from .attention import Attention
    from .cycle import Cycle
    from .slots import SlotCycle


class StationFault(DeviceError):
    """Something about the station (not the unit) stops the run: ERROR."""


@dataclasses.dataclass(frozen=True)
class Phase:
    name: PhaseName
    #: The phase's steps for every unit of the fixture's cycle (stations/slots.py).
    run: Callable[[SlotCycle], Awaitable[None]]
    #: Wall seconds the phase may take, from the first unit's cycle (recipe, time scale).
    timeout_s: Callable[[Cycle], float]
    #: The measurements (recipes/recipe.py MEASUREMENTS) every unit that finishes the phase has taken: one
    #: missing is the station's bug, an ERROR naming it, never a limit judged on a value never taken.
    measures: tuple[str, ...] = ()


@dataclasses.dataclass
class Outcome:
    """How the phases ended: verdict None means every phase finished (the limits decide)."""

    verdict: Verdict | None = None
    phase: str = ""
    reason: str = ""
    measurement: verdicts.Measurement | None = None
    traceback: str = ""
    #: What ended the phases (None if they all finished).
    exc: BaseException | None = None
    #: A fault of the fixture that needs a person before the next unit (stations/attention.py).
    attention: Attention | None = None


def leaf(e: BaseException) -> BaseException:
    """The exception that started it, out of a TaskGroup's group (its siblings were only cancelled)."""
    while isinstance(e, BaseExceptionGroup):
        real = [x for x in e.exceptions if not isinstance(x, asyncio.CancelledError)]
        e = (real or list(e.exceptions))[0]
    return e


def classify(e: BaseException, phase: str, estop_alarms: tuple[int, ...]) -> Outcome:
    """The verdict an exception that ended ``phase`` stands for."""
    e = leaf(e)
    first = (str(e).splitlines() or [type(e).__name__])[0]
    if isinstance(e, (KeyboardInterrupt, asyncio.CancelledError)):
        return Outcome(verdicts.ABORTED, phase, "interrupted by the operator")
    if isinstance(e, AxisAlarmError) and e.code in estop_alarms:
        return Outcome(verdicts.ABORTED, phase, f"emergency stop: {first}")
    if isinstance(e, (EmergencyStopActive, GuardOpen)):      # the guard: someone at the fixture opened it
        return Outcome(verdicts.ABORTED, phase, first)
    if isinstance(e, SensorFaultError) and e.measurement:
        m = verdicts.Measurement(e.measurement, e.value, "", e.low, None, MeasurementOutcome.FAIL,
                                 f"x >= {e.low:g}")
        return Outcome(verdicts.FAIL, phase, first, m)
    if isinstance(e, UnstableModelError):
        return Outcome(verdicts.FAIL, phase, first)
    # OSError covers TimeoutError, so a device's own timeout and an OffLoopTimeout too
    if isinstance(e, (FixtureError, CalibrationError, StoreError, OSError, StationFault)):
        return Outcome(verdicts.ERROR, phase, first)
    # a bug: still an ERROR of the station, with the traceback kept for the record
    return Outcome(verdicts.ERROR, phase, f"internal error: {type(e).__name__}: {first}",
                   traceback="".join(traceback.format_exception(e)))
