"""The fixture as one object for the station: open every driver, self-check, home, safe state.

This is the "strategy" in labgrid's sense: the drivers know their devices,
the session knows the order things are done in on this fixture and how to
leave it safe (axes stopped, stage level, stream off) whatever happened.
"""

from __future__ import annotations

import asyncio
import dataclasses

from fixture.compass.driver import CompassDriver, open_transport
from fixture.config import FixtureConfig
from fixture.errors import DeviceInitError, FixtureError
from fixture.modbus.axis import ModbusAxis, ModbusLine, stop_all
from fixture.protocol.compass_eol import Identity
from fixture.reference import VectorNavReference


class SerialMismatch(DeviceInitError):
    """The unit on the fixture is not the one the operator entered."""


@dataclasses.dataclass
class CheckResult:
    identity: Identity
    reference: dict[str, str]
    axes: dict[str, str]


class FixtureSession:
    def __init__(self, cfg: FixtureConfig, time_scale: float = 1.0):
        self.cfg = cfg
        self.time_scale = time_scale
        self.lines = {n: ModbusLine(c) for n, c in cfg.lines.items()}
        self.axes = {n: ModbusAxis(a, self.lines[a.line]) for n, a in cfg.axes.items()}
        self.compass = CompassDriver(open_transport(cfg.compass))
        self.reference = VectorNavReference(cfg.reference)
        self._opened: list = []

    def timeout(self, fixture_s: float) -> float:
        return 2.0 * fixture_s / self.time_scale + 2.0

    async def open(self) -> None:
        for ln in self.lines.values():
            await ln.connect()
        self.reference.open()
        self._opened.append(self.reference)
        self.compass.open()
        self._opened.append(self.compass)

    def close(self) -> None:
        for d in reversed(self._opened):
            d.close()
        self._opened.clear()
        for ln in self.lines.values():
            ln.close()

    async def self_check(self, serial: str | None) -> CheckResult:
        """Axes answer and are not in alarm; reference answers; compass identity (and serial) read."""
        axes = {}
        for name, ax in self.axes.items():
            ident = await ax.identify()
            if ident.status.alarm_code or ident.status.bits.get("alarm"):
                await ax.clear_alarm()          # raises AxisAlarmError if it stays
            axes[name] = ident.profile
        ref = self.reference.identify()
        ident = self.compass.identify()
        if serial and ident.serial != serial:
            raise SerialMismatch(self.compass.name, f"the unit reports serial {ident.serial!r}, "
                                 f"the operator entered {serial!r}")
        return CheckResult(ident, ref, axes)

    async def home(self) -> None:
        """Home the turntable and the tilt stage together."""
        await asyncio.gather(*(ax.home(self.timeout(400.0 / ax.cfg.home_speed_dps)) for ax in self.axes.values()))

    async def tilt(self, pitch_deg: float, roll_deg: float) -> None:
        p, r = self.axes["pitch"], self.axes["roll"]
        await asyncio.gather(p.move_absolute(pitch_deg, p.cfg.max_speed_dps), r.move_absolute(roll_deg, r.cfg.max_speed_dps))
        await asyncio.gather(p.wait_in_position(self.timeout(90.0 / p.cfg.max_speed_dps + 5), target_deg=pitch_deg),
                             r.wait_in_position(self.timeout(90.0 / r.cfg.max_speed_dps + 5), target_deg=roll_deg))

    async def safe_state(self) -> list[str]:
        """Stop every axis, level the stage, stop the stream. Never raises; returns what could not be done."""
        problems = [str(e) for e in await stop_all(list(self.axes.values()))]
        try:
            self.compass.stop_stream()
        except FixtureError as e:
            problems.append(str(e))
        for name in ("pitch", "roll"):
            ax = self.axes[name]
            try:
                st = await ax.read_status()
                if not st.alarm_code and abs(st.position_deg) > ax.cfg.in_position_deg:
                    await ax.move_absolute(0.0, ax.cfg.max_speed_dps)
                    await ax.wait_in_position(self.timeout(90.0 / ax.cfg.max_speed_dps + 5), target_deg=0.0)
            except FixtureError as e:
                problems.append(f"could not level: {e}")
        return problems
