"""A technician's service between units, without the station's cycle: is the fixture ready, is its e-stop
pressed, reset the drive alarms the station config lets a technician reset. Nothing here moves an axis.

Every function is blocking (the drivers' own timeouts bound it): a front end calls it off its event loop.
An e-stop alarm is never reset by software: only releasing the button at the fixture clears it.
"""

from __future__ import annotations

import asyncio

from compass_eol.fixture.config import FixtureConfig
from compass_eol.fixture.errors import FixtureError
from compass_eol.fixture.modbus.axis import ModbusAxis, ModbusLine
from compass_eol.fixture.probe import Check, reachable

from .config import SafetyConfig
from .doctor import drives, reference


def fixture_ready(fixture: FixtureConfig, safety: SafetyConfig) -> list[Check]:
    """Every line reachable, every drive answering without an alarm, the reference answering."""
    checks = reachable(fixture)
    checks += asyncio.run(drives(fixture, safety.estop_alarms))
    ref_check, ref = reference(fixture)
    if ref is not None:
        ref.close()
    return checks + [ref_check]


def estop_pressed(fixture: FixtureConfig, safety: SafetyConfig) -> bool | None:
    """Whether any drive reports the e-stop alarm (None: no drive answered, so nobody can tell)."""
    async def go():
        async with _Axes(fixture) as axes:
            codes = [st.alarm_code for _, _, st in [await _status(a) for a in axes] if st is not None]
        return any(c in safety.estop_alarms for c in codes) if codes else None
    return asyncio.run(go())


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
