"""A simulated motion drive: the registers of a profile, backed by axis kinematics.

The Modbus server calls :meth:`DriveSim.action` for every request (pymodbus
3.13+ ``SimDevice`` action). Reads get the live status, alarm and positions
patched in; a write that sets the profile's trigger to its start value starts
the move the block describes; writes to an operation field run that
operation. Faults: an exception code answered to every request, and an alarm
that stops the next move part-way.
"""

from __future__ import annotations

import asyncio
import zlib
from dataclasses import dataclass

import numpy as np

from pymodbus.constants import ExcCodes
from pymodbus.pdu import ExceptionResponse
from pymodbus.simulator import DataType, SimData, SimDevice

from ..fixture.modbus.profile import Mechanics, Profile, RegisterField
from .axis import AxisKinematics
from .clock import SimClock

ESTOP_ALARM = 0xE0


class RefusedFunction:
    """Stands in for a request whose function code the drive does not serve: it answers exception 01."""

    def __init__(self, pdu):
        self.function_code, self.dev_id, self.transaction_id = pdu.function_code, pdu.dev_id, pdu.transaction_id

    async def datastore_update(self, context, device_id):
        return ExceptionResponse(self.function_code, ExcCodes.ILLEGAL_FUNCTION)


#: Register kind each read function serves; writes (06, 16) go to holding registers.
FC_KIND = {3: "hr", 4: "ir", 6: "hr", 16: "hr"}


@dataclass(frozen=True)
class DriveLimits:
    max_speed_dps: float = 90.0
    max_accel_dps2: float = 360.0
    #: Deceleration of an e-stop, deg/s^2.
    estop_decel_dps2: float = 2000.0
    #: Travel limits (deg) or None for a continuous axis (turntable).
    min_deg: float | None = None
    max_deg: float | None = None
    home_speed_dps: float = 20.0


class DriveSim:
    def __init__(self, name: str, profile: Profile, mechanics: Mechanics, clock: SimClock,
                 limits: DriveLimits = DriveLimits(), start_deg: float = 0.0):
        self.name = name
        self.profile = profile
        self.mech = mechanics
        self.clock = clock
        self.limits = limits
        self.kin = AxisKinematics(start_deg, clock.now())
        #: Reported position = mechanical position - zero offset; homing sets it to 0.
        self.zero_offset = start_deg
        self.homed = False
        self.enabled = True
        self.alarm_code = 0
        #: The e-stop circuit is open: the alarm cannot be reset until a person releases it.
        self.estop_active = False
        self._alarm_at: float | None = None
        self._pending_alarm: int | None = None
        self.exception_code: int | None = None
        #: The link to this drive is dead (fault no_response): it hears nothing, so it does nothing.
        self.link_dead = False
        #: The load's position once its coupling slipped (fault "stuck"), or None.
        self.stuck_at: float | None = None
        #: Reply latency range (ms), or None: a drive that answers late (fault "latency").
        self.latency_ms: tuple[float, float] | None = None
        self._rng = np.random.default_rng(zlib.crc32(name.encode()))     # reproducible per axis
        #: Running wall time (SimClock.running) of the last request it heard: its watchdog runs on the wire's clock.
        self.last_heard = clock.running()
        #: Ticks in a row on which the watchdog found this drive silent (see SimFixture._watchdogs).
        self.silent_ticks = 0
        self.requests = 0
        #: Every write request received: (fixture time, start address, values): the request log.
        self.writes: list[tuple[float, int, list[int]]] = []
        status = profile.role("status_word")
        self._status = status
        self._fb = profile.role("feedback_pos")
        self._cmd = profile.role("cmd_pos") if profile.has_role("cmd_pos") else None
        self._alarm = profile.role("alarm_code") if profile.has_role("alarm_code") else None
        self._trigger = profile.role("trigger")
        self._target = self._fb_value = 0.0
        self._ops = {}
        for op in profile.operations.values():
            self._ops.setdefault(profile.fields[op.field].address, []).append(op)

    # -- truth for the physics ---------------------------------------------------------
    def load_positions(self, t: np.ndarray) -> np.ndarray:
        """Where the load (table, stage) is at fixture times t: the motor's motion, unless the
        coupling slips (fault "stuck"): then the motor and its encoder turn and the load stays."""
        if self.stuck_at is not None:
            return np.full(np.shape(t), self.stuck_at)
        return self.kin.positions(t)

    # -- fault injection ---------------------------------------------------------------
    def arm_alarm(self, code: int) -> None:
        """The next move stops half-way with this alarm code."""
        self._pending_alarm = code

    def disarm_alarm(self) -> None:
        self._pending_alarm = self._alarm_at = None

    def raise_alarm(self, code: int, decel: float | None = None) -> None:
        t = self.clock.now()
        if decel is None:
            self.kin.hold(t)
        else:
            self.kin.stop(t, decel)
        self.alarm_code = code

    def estop(self) -> None:
        self.estop_active = True
        self.raise_alarm(ESTOP_ALARM, self.limits.estop_decel_dps2)

    def release_estop(self) -> None:
        """A person releases the e-stop button and presses the fixture's reset: the alarm clears."""
        self.estop_active = False
        if self.alarm_code == ESTOP_ALARM:
            self.alarm_code = 0

    # -- registers ---------------------------------------------------------------------
    def simdevice(self, device_id: int) -> SimDevice:
        """The SimDevice that serves this drive's registers (profile addresses only; others answer 02)."""
        spans: dict[int, tuple[int, bool]] = {}
        for f in self.profile.fields.values():
            for a in range(f.address, f.address + f.words):
                ro = spans.get(a, (0, True))[1] and f.access == "ro"
                spans[a] = (a, ro)
        self._kind = {a: f.kind for f in self.profile.fields.values() for a in range(f.address, f.address + f.words)}
        data = []
        for a in sorted(spans):
            data.append(SimData(a, count=1, values=self._initial(a), datatype=DataType.REGISTERS,
                                readonly=spans[a][1]))
        return SimDevice(id=device_id, simdata=data, action=self.action)

    def _initial(self, address: int) -> int:
        for f in self.profile.fields.values():
            if f.default is not None and f.address <= address < f.address + f.words:
                return f.to_registers(f.default)[address - f.address]
        return 0

    async def action(self, fc, start, address, count, regs, values):
        self.requests += 1
        if self.link_dead:
            return None                     # never reached the drive (its reply is dropped too)
        self.last_heard = self.clock.running()
        if self.latency_ms is not None:     # a busy drive CPU or a gateway: the reply comes late (wall time)
            await asyncio.sleep(float(self._rng.uniform(*self.latency_ms)) / 1000.0)
        if self.exception_code is not None:
            return ExcCodes(self.exception_code)
        if any(self._kind.get(a) != FC_KIND.get(fc) for a in range(address, address + count)):
            return ExcCodes.ILLEGAL_ADDRESS     # FC04 on a holding register, FC03 on an input register
        now = self.clock.now()
        self._update(now)
        if values is None:
            self._refresh(now, start, regs)
            return None
        self.writes.append((now, address, list(values)))
        written = dict(zip(range(address, address + len(values)), values, strict=False))
        trig = self._trigger
        if trig.address in written:
            merged = {a: regs[a - start] for a in range(start, start + len(regs))} | written
            raw = trig.from_registers([merged[a] for a in range(trig.address, trig.address + trig.words)])
            if raw == trig.values["start"]:
                return self._start_move(now, merged)
        for addr, ops in self._ops.items():
            if addr in written:
                f = self.profile.fields[ops[0].field]
                raw = int(
                    f.from_registers([written.get(a, regs[a - start]) for a in range(f.address, f.address + f.words)])
                )
                for op in ops:
                    is_bit = bool(f.bits) and op.value and (op.value & (op.value - 1)) == 0
                    if (raw & op.value) if is_bit else raw == op.value:
                        self._operation(op.name, now)
                        break
        return None

    def _field(self, merged: dict[int, int], f: RegisterField) -> float:
        return f.from_registers([merged[a] for a in range(f.address, f.address + f.words)])

    def _start_move(self, now: float, merged: dict[int, int]):
        if self.alarm_code or not self.enabled:
            return None                     # a drive in alarm ignores START; its status says why
        p = self.profile
        mode = int(self._field(merged, p.role("mode")))
        speed_f = p.role("speed")
        speed = self.mech.from_unit(speed_f.unit, self._field(merged, speed_f))
        accel = self._rate(merged, "accel")
        decel = self._rate(merged, "decel") or accel
        lim = self.limits
        if not speed or not accel > 0 or not decel > 0:
            return ExcCodes.ILLEGAL_VALUE
        # Like a drive's own limit parameters: clamp to what the axis can do.
        speed = max(min(speed, lim.max_speed_dps), -lim.max_speed_dps)
        accel, decel = min(accel, lim.max_accel_dps2), min(decel, lim.max_accel_dps2)
        if mode == p.modes["absolute"]:
            tgt_f = p.role("target_pos")
            target = self.mech.from_unit(tgt_f.unit, self._field(merged, tgt_f)) + self.zero_offset
            if (lim.min_deg is not None and target < lim.min_deg) or (lim.max_deg is not None and target > lim.max_deg):
                return ExcCodes.ILLEGAL_VALUE
            end = self.kin.move_to(now, target, abs(speed), accel, decel)
        elif mode == p.modes["continuous"]:
            if lim.min_deg is not None or lim.max_deg is not None:
                return ExcCodes.ILLEGAL_VALUE     # only a continuous axis may turn without end
            self.kin.turn(now, speed, accel)
            end = now + 2.0
        else:
            return ExcCodes.ILLEGAL_VALUE
        if self._pending_alarm is not None:
            self._alarm_at = now + 0.5 * (end - now)
            self.kin.hold(self._alarm_at)
        return None

    def _rate(self, merged, role) -> float:
        if not self.profile.has_role(role):
            return self.limits.max_accel_dps2
        f = self.profile.role(role)
        return self.mech.from_unit(f.unit, self._field(merged, f))

    def _operation(self, name: str, now: float) -> None:
        lim = self.limits
        if name in ("stop", "estop"):
            self.kin.stop(now, lim.estop_decel_dps2 if name == "estop" else lim.max_accel_dps2)
        elif name == "home" and not self.alarm_code:
            self.kin.move_to(now, 0.0, lim.home_speed_dps, lim.max_accel_dps2)
            self.zero_offset = 0.0
            self.homed = True               # HOME-END shows once the move ends (see _refresh)
        elif name == "alarm_reset" and not self.kin.moving(now) and not self.estop_active:
            self.alarm_code = 0             # an open e-stop circuit keeps its alarm, as on a real drive
        elif name == "disable":
            self.kin.stop(now, lim.estop_decel_dps2)
            self.enabled = False
        elif name == "enable":
            self.enabled = True

    def _update(self, now: float) -> None:
        if self._alarm_at is not None and now >= self._alarm_at:
            self.alarm_code = self._pending_alarm or 0
            self._alarm_at = self._pending_alarm = None
        self.kin.prune(now - 60.0)

    def _refresh(self, now: float, start: int, regs: list[int]) -> None:
        moving = self.kin.moving(now)
        pos = self.kin.state(now)[0] - self.zero_offset
        bits = {"ready": self.enabled and not self.alarm_code and not moving, "busy": moving, "move": moving,
                "in_pos": not moving and not self.alarm_code, "alarm": bool(self.alarm_code),
                "home_end": self.homed and not moving}
        word = sum(1 << b for n, b in self._status.bits.items() if bits.get(n))
        self._put(regs, start, self._status, word)
        counts = self.mech.to_unit(self._fb.unit, pos)
        self._put(regs, start, self._fb, counts)
        if self._cmd is not None:
            self._put(regs, start, self._cmd, counts)
        if self._alarm is not None:
            self._put(regs, start, self._alarm, self.alarm_code)

    @staticmethod
    def _put(regs: list[int], start: int, f: RegisterField, value: float) -> None:
        off = f.address - start
        if 0 <= off and off + f.words <= len(regs):
            regs[off:off + f.words] = f.to_registers(value)
