"""A technician's service between units, without the station's cycle: is the fixture ready, is its e-stop
pressed, what the drives report (the panel's idle watch), reset the drive alarms the station config lets a
technician reset. Nothing here moves an axis but ``put_safe``, the station's own safe state (stop, level)
and homing, asked for by a person's deliberate act.

Every function is blocking (the drivers' own timeouts bound it): a front end calls it off its event loop.
An e-stop alarm is never reset by software: only releasing the button at the fixture clears it.
"""

from __future__ import annotations

import asyncio
import dataclasses

from compass_eol.fixture.config import FixtureConfig
from compass_eol.fixture.errors import FixtureError
from compass_eol.fixture.modbus.axis import ModbusAxis, ModbusLine
from compass_eol.fixture.modbus.inputs import InputReader, SafetyInputs
from compass_eol.fixture.probe import Check

from .attention import Attention, Need
from .config import SafetyConfig
from compass_eol.operations.doctor import lines, reference

#: The tilt stage's axes: level is 0 deg on both.
TILT_AXES = ("pitch", "roll")


@dataclasses.dataclass(frozen=True)
class AxisReading:
    """One drive as it answered: where it stands, whether it moves, its alarm (0: none)."""

    name: str
    #: The axis as its driver names it ("pitch axis (device 2 on /dev/pts/5)").
    device: str
    position_deg: float
    moving: bool
    alarm_code: int
    alarm_text: str
    #: How far from a commanded position still counts as there (the axis's in_position_deg).
    tolerance_deg: float


@dataclasses.dataclass(frozen=True)
class FixtureReading:
    """The fixture's safety state between cycles, read once: each drive that answered, and those that did
    not, and the guard, light curtain and start button ([safety.inputs]) read after them."""

    axes: tuple[AxisReading, ...]
    #: The axes whose drive (or line) did not answer.
    silent: tuple[str, ...] = ()
    #: The safety inputs (None: none wired, or their device did not answer: ``inputs_error`` says why).
    inputs: SafetyInputs | None = None
    inputs_error: str = ""

    def estop(self, safety: SafetyConfig) -> bool | None:
        """Whether a drive reports the e-stop (None: no drive answered, so nobody can tell)."""
        return any(a.alarm_code in safety.estop_alarms for a in self.axes) if self.axes else None

    def attention(self, safety: SafetyConfig) -> Attention | None:
        """What needs a person before the next unit: the e-stop, else a drive alarm the run may not clear
        itself (safety.clear_alarms: the self-check clears those and records it)."""
        for a in self.axes:
            if a.alarm_code in safety.estop_alarms:
                return Attention(Need.ESTOP, a.device, f"emergency stop active (alarm {a.alarm_code:#04x}, "
                                 f"{a.alarm_text}): release it at the fixture", a.alarm_code)
        for a in self.axes:
            if a.alarm_code and a.alarm_code not in safety.clear_alarms:
                return Attention(Need.DRIVE_ALARM, a.device, f"{a.device}: drive alarm {a.alarm_code:#04x} "
                                 f"({a.alarm_text})", a.alarm_code)
        return None

    def tilted(self) -> list[AxisReading]:
        """The tilt axes that are not level (off 0 by more than their tolerance, or still moving)."""
        return [a for a in self.axes if a.name in TILT_AXES
                and (abs(a.position_deg) > a.tolerance_deg or a.moving)]

    def to_json(self) -> dict:
        inputs = None if self.inputs is None else {"guard_closed": self.inputs.guard_closed,
                                                   "curtain_clear": self.inputs.curtain_clear,
                                                   "start_pressed": self.inputs.start_pressed}
        return {"axes": {a.name: {"position_deg": round(a.position_deg, 3), "moving": a.moving,
                                  "alarm": a.alarm_code} for a in self.axes}, "silent": list(self.silent),
                "inputs": inputs, "inputs_error": self.inputs_error}


def read_fixture(fixture: FixtureConfig, safety: SafetyConfig) -> FixtureReading:
    """Every drive's status, once (never cleared, nothing moved); each read bounded by its driver."""
    async def go():
        connected = _Axes(fixture)          # its lines carry the safety inputs too
        async with connected as axes:
            got = [await _status(a) for a in axes]
            inputs, error = await _inputs(fixture, connected.lines)
        answered = {name for name, _, st in got if st is not None}
        return FixtureReading(tuple(_reading(name, ax, st) for name, ax, st in got if st is not None),
                              tuple(n for n in fixture.axes if n not in answered), inputs, error)
    return asyncio.run(go())


async def _inputs(fixture: FixtureConfig, lines: dict[str, ModbusLine]) -> tuple[SafetyInputs | None, str]:
    """The safety inputs on the lines that connected, or why they could not be read."""
    if not fixture.inputs:
        return None, ""
    if any(i.line not in lines for i in fixture.inputs):
        return None, "the line of a safety input did not connect"
    try:
        return await InputReader(fixture.inputs, lines).read(), ""
    except FixtureError as e:
        return None, str(e).splitlines()[0]


def _reading(name: str, axis: ModbusAxis, st) -> AxisReading:
    return AxisReading(name, axis.name, st.position_deg, st.moving, st.alarm_code,
                       axis.profile.alarm_text(st.alarm_code) if st.alarm_code else "", axis.cfg.in_position_deg)


def put_safe(fixture: FixtureConfig, safety: SafetyConfig, time_scale: float = 1.0) -> list[str]:
    """The stage put right between cycles (a run cut short, a stage found tilted), by the station's own
    path: the self-check of the drives (an e-stop is never cleared; other alarms only as safety.clear_alarms
    allows), the safe state (every axis stopped, the stage levelled: FixtureSession.make_safe), then every
    axis homed. What could not be done, one line each; empty: done."""
    from .session import FixtureSession

    async def go():
        s = FixtureSession(fixture, time_scale, safety)
        try:
            for line in s.lines.values():
                await line.connect()
            await s.check_axes()
            problems = await s.make_safe()
            if not problems:
                await s.home()
            return problems
        except FixtureError as e:
            return [str(e).splitlines()[0]] + await s.stop_axes()
        finally:
            for line in s.lines.values():
                line.close()
    return asyncio.run(go())


def fixture_ready(fixture: FixtureConfig, safety: SafetyConfig) -> list[Check]:
    """Every line reachable, every drive answering without an alarm, the reference answering."""
    checks = asyncio.run(lines(fixture, safety.estop_alarms))
    ref_check, ref = reference(fixture)
    if ref is not None:
        ref.close()
    return checks + [ref_check]


def estop_pressed(fixture: FixtureConfig, safety: SafetyConfig) -> bool | None:
    """Whether any drive reports the e-stop alarm (None: no drive answered, so nobody can tell)."""
    return read_fixture(fixture, safety).estop(safety)


def reset_alarms(fixture: FixtureConfig, safety: SafetyConfig) -> list[str]:
    """Reset every drive alarm listed in safety.technician_clear_alarms; one line per drive in alarm."""
    async def go():
        async with _Axes(fixture) as axes:
            return [line for a in axes if (line := await _reset(a, safety))]
    return asyncio.run(go())


async def _status(item):
    name, axis = item
    try:
        return name, axis, await axis.read_status()
    except FixtureError:
        return name, axis, None


async def _reset(item, safety: SafetyConfig) -> str:
    name, axis = item
    try:
        st = await axis.read_status()
        if not st.alarm_code:
            return ""
        text = f"{name}: alarm {st.alarm_code:#04x} ({axis.profile.alarm_text(st.alarm_code)})"
        if st.alarm_code in safety.estop_alarms:
            return f"{text}: the e-stop: release it at the fixture (software never resets it)"
        if st.alarm_code not in safety.technician_clear_alarms:
            return f"{text}: not reset: safety.technician_clear_alarms does not list it"
        await axis.clear_alarm()
        return f"{text}: reset"
    except FixtureError as e:
        return f"{name}: {str(e).removeprefix(axis.name + ': ')}"


class _Axes:
    """Each configured axis on its connected line (a line that does not connect is left out), the lines
    closed again on the way out."""

    def __init__(self, fixture: FixtureConfig):
        self.fixture, self.lines = fixture, {}

    async def __aenter__(self) -> list[tuple[str, ModbusAxis]]:
        for name, lc in self.fixture.lines.items():
            line = ModbusLine(lc)
            try:
                await line.connect()
            except FixtureError:
                continue
            self.lines[name] = line
        return [(n, ModbusAxis(a, self.lines[a.line])) for n, a in self.fixture.axes.items() if a.line in self.lines]

    async def __aexit__(self, *exc) -> None:
        for line in self.lines.values():
            line.close()
