"""The simulated fixture: every device of a station, on the real wire protocols, driven by one physics engine.

One asyncio loop (in its own thread) serves each Modbus line (TCP on
127.0.0.1, or RTU on a pseudo-terminal), the reference module and the compass
on pseudo-terminals, and the compass on a python-can virtual bus, and ticks
the physics every couple of milliseconds: axis kinematics -> true attitude of
the unit -> compass sensor physics and firmware, reference output (triggered
by the compass's SYNC OUT). Fixture time runs ``time_scale`` times faster than
the wall.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from compass_eol.common.fileio import atomic_write_text

from ..calibration.threads import one_blas_thread_here
from ..fixture.config import FixtureConfig
from ..fixture.errors import DeviceInitError, DeviceNotAvailableError
from ..fixture import plugins
from ..fixture.modbus.profile import load_profile
from ..fixture.protocol import eol_commands
from ..fixture.protocol import compass_frame
from ..fixture.serial_link import INTER_BYTE_GAP_S
from .clock import SimClock
from .drive import DriveLimits, DriveSim, RefusedFunction
from . import injection
from .config import SimConfig, SimUnit
from .faults import FaultSpec, check_applicable
from .firmware import CompassFirmware
from .twin import SerialTwin
from .io_module import FUNCTIONS as IO_FUNCTIONS
from .io_module import IoModuleSim
from .kinematics import mount_matrix, orientation
from .links import DeviceNames, SerialLink
from .pty import PtyPort
from .rtu_line import RtuWire
from .sensor import UnitSensor
from .unit import UnitModel, make_unit
from .mti import MTiSim
from .vn100 import VN100Sim

if TYPE_CHECKING:
    from pymodbus.server import ModbusSerialServer, ModbusTcpServer

    from ..fixture.protocol import compass_can

TICK_S = 0.002
#: Wall seconds between the streams' blocks: requests are served every TICK_S, samples computed in blocks
#: this long (a USB serial adapter's latency timer delivers in 16 ms bursts anyway); a block's numpy work costs the same
#: for one sample as for twenty, so fewer, larger blocks keep eight units at 15x inside one core.
STREAM_TICK_S = 0.02
#: Wall seconds between the blocks of a unit that does not stream (sim/firmware.py: IDLE_WARMUP).
IDLE_TICK_S = 0.25
#: Bytes of one streamed sample on the serial link: 0x68 frame of a SAMPLE payload.
SAMPLE_FRAME_LEN = eol_commands.SAMPLE_LEN + compass_frame.MIN_LEN + 1
ENDPOINTS_FORMAT = "compass-eol/sim-endpoints/1"
WATCHDOG_ALARM = 0x84
#: Ticks in a row a moving drive must be found silent before its watchdog trips (_watchdogs).
WATCHDOG_TICKS = 3
log = logging.getLogger(__name__)



@dataclass
class _Slot:
    """One slot's unit, its firmware and its compass link (a pseudo-terminal; a node on the CAN bus)."""

    number: int
    unit: UnitModel
    #: None until the slot's firmware is made for its unit: the shipped firmware, or a plugin's twin.
    firmware: CompassFirmware | SerialTwin | None
    link: SerialLink | None = None
    address: int = 0
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0)
    present: bool = True
    can_node: int | None = None
    can_ids: dict = field(default_factory=dict)
    can_rx: compass_can.Reassembler | None = None
    frx: compass_frame.FrameParser | None = None
    reply_via: str = "serial"
    #: Running wall time before which a unit that does not stream is not computed unless asked (_tick_slot).
    idle_due: float = 0.0
    #: A factory's twin raised or answered wrongly: said once, then left silent (_tick_twin).
    twin_failed: bool = False


@dataclass
class _Line:
    name: str
    transport: str
    server: ModbusTcpServer | ModbusSerialServer | None = None
    port: int | str = 0
    wire: RtuWire | None = None
    muted: set[int] = field(default_factory=set)
    #: Device ids that exist on this line.
    ids: set[int] = field(default_factory=set)
    last_dev: int | None = None


def _free_udp_port() -> int:
    import socket
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _hosted(kind: str, cls, transport: str) -> str:
    """Why this simulator cannot host ``cls`` as a ``kind``'s twin on ``transport`` ("" when it can): a compass's
    the shipped firmware or a SerialTwin on a serial link, a reference's the shipped VN-100 (docs/plugins.md)."""
    if kind == "reference":
        return "" if cls in REFERENCE_TWINS else "(for a reference: " + " or ".join(
            f"{c.__module__}:{c.__qualname__}" for c in REFERENCE_TWINS) + ")"
    if cls is CompassFirmware:
        return ""
    if not (isinstance(cls, type) and issubclass(cls, SerialTwin)):
        return (f"(for a compass: {CompassFirmware.__module__}:{CompassFirmware.__qualname__}, or a subclass of "
                f"{SerialTwin.__module__}:SerialTwin)")
    return "" if transport == "serial" else "on CAN (a factory's twin is hosted on a serial link only)"


#: The reference twins this simulator hosts: the VN-100's and the MTi's.
REFERENCE_TWINS = (VN100Sim, MTiSim)


def check_twins(fixture: FixtureConfig) -> dict[int, type]:
    """Each device plugin the station names must bring a twin this simulator hosts for its kind (_hosted), so a
    plugin it cannot stand in for is refused by name rather than simulated as ours. Checked before a simulator
    process is started, and again in it. Returns each slot's compass twin, by slot number, and the reference's
    under 0."""
    ref = fixture.reference.family
    named = [("reference", ref, "serial", 0)] + [("compass", sl.compass.protocol, sl.compass.transport, sl.number)
                                                 for sl in fixture.all_slots]
    out = {}
    for kind, name, transport, number in named:
        plugin = plugins.find(kind, name)
        cls = plugins.twin(plugin, kind, name)
        why = _hosted(kind, cls, transport)
        if why:
            raise plugins.PluginError(f"{kind} plugin {name!r}: its simulated twin {plugin.twin} is not one this "
                                      f"simulator can host yet {why}")
        out[number] = cls
    return out


class SimulatedFixture:
    """Start with :meth:`start` (returns the endpoints), stop with :meth:`stop`; also a context manager."""

    def __init__(self, fixture: FixtureConfig, sim: SimConfig = SimConfig()):
        #: Each slot's compass twin (the shipped firmware's, or a plugin's SerialTwin), by slot number; 0: the
        #: reference's.
        self._twins = check_twins(fixture)
        self.config = fixture
        self.sim = sim
        self.clock = SimClock(sim.time_scale)
        self.rng = np.random.default_rng(sim.seed)
        self.drives: dict[str, DriveSim] = {}
        for name, ax in fixture.axes.items():
            start = 0.0 if ax.min_deg is not None else float(self.rng.uniform(-180, 180))
            self.drives[name] = DriveSim(name, load_profile(ax.profile), ax.mechanics, self.clock,
                                         DriveLimits(ax.max_speed_dps, ax.accel_dps2 * 2, 4 * ax.accel_dps2 + 1000,
                                                     ax.min_deg, ax.max_deg, ax.home_speed_dps), start)
        #: The I/O modules the station's [safety.inputs] are wired to, by (line, device id).
        self.io_modules = _io_modules(fixture)
        now = self.clock.now()
        fld = (sim.field_intensity_uT, sim.field_inclination_deg)
        self.reference = self._twins[0](self.attitude, *fld, np.random.default_rng([sim.seed, 2]), now,
                                  sim.reference_heading_noise_deg, sim.reference_tilt_noise_deg,
                                  sim.reference_latency_s)
        self.slots = [self._new_slot(i) for i in range(len(fixture.all_slots))]
        #: Each unit's committed parameter block once it leaves the fixture (its flash): a unit placed again
        #: (a golden unit back from its cabinet, a retest) comes back with what it holds.
        self._flash: dict[str, tuple[bytes, int]] = {}
        self._lines: dict[str, _Line] = {}
        self._pending = sorted((f for f in sim.faults if f.at_s is not None), key=lambda f: f.at_s)
        #: What the units send in this tick, sent together at its end (_tick).
        self._outbox: list[tuple] = []
        self._now_faults = [f for f in sim.faults if f.at_s is None]
        #: Slots whose unit is on CAN (a slot's config may carry a [compass.can] table it does not use).
        self._can_slots = frozenset(c.number for c in fixture.all_slots if c.compass.transport == "can")
        for f in sim.faults:
            check_applicable(f, self._can_slots)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._started = threading.Event()
        self._error: BaseException | None = None
        self.endpoints: dict = {}
        self._can_bus = None
        self._can_port: int | None = None
        self._stream_due = 0.0
        self._slips_said, self._slips_said_at = 0.0, 0.0
        self._losses_said: dict[PtyPort, int] = {}         # by port: a re-plugged adapter is a new one
        self._losses_said_at = 0.0
        #: Called (from the simulator's thread) with the wall seconds its clock has stood still, at each slip.
        self.slip_listeners: list = []
        self._can_req_ids: dict[int, int] = {}
        #: Exceptions the physics tick raised (a simulator bug); tests assert this stays empty.
        self.errors: list[Exception] = []

    # -- the units in their slots ------------------------------------------------------
    def _new_slot(self, i: int, unit=None) -> _Slot:
        sim, cfg = self.sim, self.config.all_slots[i]
        spec = sim.units[i] if sim.units else SimUnit(sim.unit_kind, sim.unit_seed, sim.serial)
        unit = unit or make_unit(spec.kind, spec.seed, spec.serial)
        mount = tuple(spec.mount_deg) if spec.mount_deg is not None else tuple(cfg.mount_deg)
        slot = _Slot(i + 1, unit, None, address=cfg.compass.address, mount=mount, present=spec.present)
        slot.firmware = self._firmware(slot, np.random.default_rng([sim.seed, 1] + ([i] if i else [])))
        slot.frx = compass_frame.FrameParser(eol_commands.HOST_TO_UNIT, gap_s=INTER_BYTE_GAP_S)
        if cfg.compass.can is not None:
            slot.can_node = cfg.compass.can.node
        return slot

    def _firmware(self, slot: _Slot, rng) -> CompassFirmware:
        matrix = mount_matrix(slot.mount) if any(slot.mount) else None

        def unit_orientation(t):        # the table's and stage's C_nb, then the slot's mounting on them
            c = orientation(*self.attitude(t))
            return c if matrix is None else c @ matrix

        now = self.clock.now()
        sensor = UnitSensor(slot.unit, unit_orientation, self.sim.field_intensity_uT, self.sim.field_inclination_deg,
                            rng, now, self.sim.compass_rate_hz)
        if slot.number == self.config.sync_slot:        # its SYNC OUT is wired to the reference's SYNC IN
            sensor.sync_listeners.append(self.reference.on_sync)
        return self._twins[slot.number](sensor, now)

    @property
    def unit(self):
        return self.slots[0].unit

    @property
    def firmware(self) -> CompassFirmware:
        return self.slots[0].firmware

    @property
    def compass_link(self):
        return self.slots[0].link

    # -- truth ---------------------------------------------------------------------------
    def attitude(self, t: np.ndarray):
        """True heading, pitch, roll (deg) of the unit at fixture times t."""
        t = np.asarray(t, float)
        az = self.drives.get("azimuth")
        heading = (az.load_positions(t) if az else np.zeros_like(t)) + self.sim.north_offset_deg
        pitch = self.drives["pitch"].load_positions(t) if "pitch" in self.drives else np.zeros_like(t)
        roll = self.drives["roll"].load_positions(t) if "roll" in self.drives else np.zeros_like(t)
        return np.mod(heading, 360.0), pitch, roll

    # -- lifecycle -----------------------------------------------------------------------
    def start(self, timeout_s: float = 10.0) -> dict:
        one_blas_thread_here()              # its firmware's small blocks, a tick at a time (calibration/threads.py)
        self._thread = threading.Thread(target=self._run, name="sim-fixture", daemon=True)
        self._thread.start()
        if not self._started.wait(timeout_s) or self._error:
            self.stop()
            raise DeviceNotAvailableError("simulated fixture", f"did not start: {self._error or 'timeout'}")
        return self.endpoints

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(10.0)
            if self._thread.is_alive():         # a hung simulator is a bug: tests assert errors stays empty
                self.errors.append(RuntimeError("simulator thread did not stop within 10 s"))
            self._thread = None

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()

    def call(self, fn, *args):
        """Run ``fn(*args)`` on the simulator's loop and return its result (thread-safe)."""
        async def run():
            return fn(*args)
        return asyncio.run_coroutine_threadsafe(run(), self._loop).result(10.0)

    def snapshot(self) -> dict:
        """What a test, a bench or the panel's harness may ask of the fixture's state (plain data: it also
        crosses the pipe of a SimProcess)."""
        def take():
            now = self.clock.now()
            return {"clock": self.clock.status(), "errors": [repr(e) for e in self.errors],
                    "axes": {n: {"position_deg": float(d.kin.state(now)[0]), "alarm_code": d.alarm_code,
                                 "requests": d.requests, "writes": len(d.writes), "estop": d.estop_active,
                                 "moving": d.kin.moving(now)}
                             for n, d in self.drives.items()},
                    "slots": [{"number": s.number, "serial": s.unit.serial, "kind": s.unit.kind,
                               "present": s.present, "source": s.firmware.source,
                               "nv_source": s.firmware.nv_source} for s in self.slots],
                    "inputs": {n: m.get(n) for m in self.io_modules.values() for n in m.wired}}
        return self.call(take) if self._loop is not None and self._thread is not None else take()

    def io_module(self, name: str) -> IoModuleSim:
        """The module the input ``name`` (guard, light_curtain, start) is wired to; ValueError if none is."""
        for m in self.io_modules.values():
            if name in m.wired:
                return m
        raise ValueError(f"the station config wires no {name} input ([safety.inputs.{name}])")

    def set_input(self, name: str, active: bool) -> None:
        """A person at the fixture (thread-safe): the guard closed or opened, the curtain clear or broken,
        the start button pressed or let go (``active``: what the input's name says holds)."""
        self.call(lambda: self.io_module(name).set(name, active))

    def release_estop(self) -> None:
        """The person at the fixture releases the e-stop and resets it at the fixture (thread-safe)."""
        def release():
            for d in self.drives.values():
                d.release_estop()
        self.call(release)

    def service(self) -> None:
        """A technician puts the fixture right between units (thread-safe): every fault injected so far
        is cleared, alarms and the e-stop are reset, a pulled adapter is plugged back in at once."""
        self.call(self._service)

    def place_unit(self, unit_seed: int, serial: str | None = None, kind: str | None = None,
                   slot: int = 1) -> None:
        """The operator takes the unit out of ``slot`` and puts the next one in (thread-safe): a new unit
        with its factory block, powered up with its stream off."""
        def place():
            sl = self.slots[slot - 1]
            old = sl.firmware
            self._flash[sl.unit.serial] = old.flash()
            sl.unit = make_unit(kind or self.sim.unit_kind, unit_seed, serial)
            sl.firmware = self._firmware(sl, np.random.default_rng([self.sim.seed, 1, unit_seed]))
            sl.twin_failed = False
            sl.firmware.table_field_uT = old.table_field_uT      # the fixture's, not the unit's
            if sl.unit.serial in self._flash:
                sl.firmware.restore_flash(self._flash[sl.unit.serial], self.clock.now())
            sl.present = True
        self.call(place)

    def _service(self) -> None:
        for ln in self._lines.values():
            ln.muted.clear()
        for m in self.io_modules.values():
            m.reset()                                   # the guard closed, the curtain clear
        for d in self.drives.values():
            d.link_dead, d.exception_code, d.latency_ms, d.stuck_at = False, None, None, None
            d.disarm_alarm()
            d.release_estop()
            d.alarm_code = 0
        for link in (self.ref_link, *(sl.link for sl in self.slots)):
            link.corrupt_rate = link.drop_rate = link.hold_ms = 0.0
            if link.pty.closed:
                link.back_at = 0.0
            link.tick(time.monotonic())
        self.reference.dropout = (-1.0, -1.0)
        for sl in self.slots:
            fw = sl.firmware
            fw.table_field_uT = np.zeros(3)           # demagnetised
            fw.reset_on_write = fw.bad_crc = fw.readback_mismatch = fw.power_loss_on_commit = False
            fw.commit_s = 0.05
            if isinstance(fw, CompassFirmware):
                fw.lose_replies.clear()

    def inject(self, fault: FaultSpec) -> None:
        """Apply a fault now (thread-safe); FaultNotApplicable if it cannot strike this fixture."""
        check_applicable(fault, self._can_slots)
        self.call(self._apply_fault, fault)

    def write_endpoints(self, path: Path) -> os.stat_result | None:
        """The endpoints to ``path``, replaced whole (readers never see half a file); a device or FIFO
        there is written, never replaced. Returns the file written (common/fileio.py: remove_written)."""
        return atomic_write_text(path, json.dumps(self.endpoints, indent=1) + "\n")

    # -- loop ----------------------------------------------------------------------------
    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._main())
        except BaseException as e:          # report start-up failures to start()
            self._error = e
            self._started.set()
        finally:
            # requests still being answered (a late-replying drive) end with the loop, not after it
            pending = [t for t in asyncio.all_tasks(loop) if not t.done()]
            for t in pending:
                t.cancel()
            if pending:
                loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            loop.close()

    async def _main(self) -> None:
        logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
        self._names = DeviceNames()
        await self._start_lines()
        self.ref_link = SerialLink("reference", np.random.default_rng([self.sim.seed, 3]), self.sim.time_scale,
                                   self._names)
        for sl in self.slots:
            name = "compass" if len(self.slots) == 1 else f"compass{sl.number}"
            sl.link = SerialLink(name, np.random.default_rng([self.sim.seed, 4] + ([sl.number] if sl.number > 1
                                                                                    else [])),
                                 self.sim.time_scale, self._names)
        ep = {"format": ENDPOINTS_FORMAT, "pid": os.getpid(), "time_scale": self.sim.time_scale,
              "clock": self.clock.status(),
              "unit": {"serial": self.unit.serial, "kind": self.unit.kind},
              "lines": {n: ({"transport": "tcp", "host": "127.0.0.1", "port": ln.port} if ln.transport == "tcp"
                            else {"transport": "rtu", "port": ln.port}) for n, ln in self._lines.items()},
              "reference": {"port": self.ref_link.path}}
        if self.sim.can_channel:
            self._can_bus, self._can_port = self._open_can()
        ep["slots"] = [self._slot_endpoints(sl) for sl in self.slots]
        ep["compass"] = ep["slots"][0]["compass"]
        self.endpoints = ep
        for f in self._now_faults:
            self._apply_fault(f)
        self._started.set()
        try:
            while not self._stop.is_set():
                try:
                    self._tick()
                except Exception as e:      # a simulator bug: keep serving, but make it visible
                    log.exception("simulated fixture tick failed")
                    self.errors.append(e)
                await asyncio.sleep(TICK_S)
        finally:
            for ln in self._lines.values():
                await ln.server.shutdown()
                if ln.wire:
                    ln.wire.detach(asyncio.get_running_loop())
                    ln.wire.close()
            self.ref_link.pty.close()
            for sl in self.slots:
                sl.link.pty.close()
            if self._can_bus is not None:
                self._can_bus.shutdown()
            self._names.close()

    async def _start_lines(self) -> None:
        from pymodbus import FramerType
        from pymodbus.server import ModbusSerialServer, ModbusTcpServer

        for name, lc in self.config.lines.items():
            ln = _Line(name, lc.transport)
            devices = [self.drives[a].simdevice(ax.device_id) for a, ax in self.config.axes.items() if ax.line == name]
            modules = [m for (line, _), m in self.io_modules.items() if line == name]
            devices += [m.simdevice() for m in modules]
            if not devices:
                continue

            ln.ids = {ax.device_id for ax in self.config.axes.values() if ax.line == name}
            ln.ids |= {m.device_id for m in modules}
            functions = {ax.device_id: set(self.drives[a].profile.functions)
                         for a, ax in self.config.axes.items() if ax.line == name}
            functions |= {m.device_id: IO_FUNCTIONS for m in modules}

            def trace_pdu(sending, pdu, ln=ln, functions=functions):
                if sending:
                    ln.last_dev = pdu.dev_id
                    return pdu
                log.debug("line %s: device %d asks function %d", ln.name, pdu.dev_id, pdu.function_code)
                if pdu.function_code not in functions.get(pdu.dev_id, {pdu.function_code}):
                    return RefusedFunction(pdu)     # the drive does not serve it (FC17, FC43, FC04 ...)
                return pdu

            # on RS-485 an id nobody has gets silence (pymodbus would answer exception 04: the master must
            # time out, naming the id), and a broadcast (id 0) is executed by every drive and answered by none
            rtu = lc.transport == "rtu"

            def trace_packet(sending, data, ln=ln, rtu=rtu):
                silent = ln.last_dev in ln.muted or (rtu and ln.last_dev not in ln.ids)
                return b"" if sending and silent else data

            if lc.transport == "tcp":
                port = int(lc.port) if str(lc.port).isdigit() else 0
                srv = ModbusTcpServer(devices, address=("127.0.0.1", port), trace_pdu=trace_pdu,
                                      trace_packet=trace_packet)
                await srv.serve_forever(background=True)
                ln.port = srv.transport.sockets[0].getsockname()[1]
            else:
                wire = RtuWire(name, lc.baudrate, self.clock.running, lambda: self.clock.slips)
                srv = ModbusSerialServer(devices, framer=FramerType.RTU, port=wire.server.path, baudrate=lc.baudrate,
                                         parity=lc.parity, stopbits=lc.stopbits, trace_pdu=trace_pdu,
                                         trace_packet=trace_packet, broadcast_enable=True)
                await srv.serve_forever(background=True)
                wire.attach(asyncio.get_running_loop())
                ln.wire, ln.port = wire, self._names.point(name, wire.client.path)
            ln.server = srv
            self._lines[name] = ln

    def line_of(self, axis: str) -> _Line:
        return self._lines[self.config.axes[axis].line]

    def mute_io_modules(self) -> None:
        """Every I/O module's link dead (fault no_response:io): it hears nothing and answers nothing."""
        for (line, dev) in self.io_modules:
            self._lines[line].muted.add(dev)

    # -- faults --------------------------------------------------------------------------
    def _apply_fault(self, f: FaultSpec) -> None:
        log.info("fault %s", f)
        injection.apply(self, f)

    # -- physics tick --------------------------------------------------------------------
    def _report_slips(self, wall: float) -> None:
        """Say, at most once a second, that the fixture clock slipped (the simulator was not scheduled) by
        a tenth of a second more than it last said; the endpoints' "clock" follows every slip."""
        c = self.clock
        if c.slips != self.endpoints.get("clock", {}).get("slips", 0):
            self.endpoints["clock"] = c.status()
            for listener in self.slip_listeners:
                listener(c.slipped_s)
        if c.slipped_s - self._slips_said >= 0.1 and wall - self._slips_said_at >= 1.0:
            log.warning("simulated fixture: its clock stood still %.3f s in %d slip(s) so far (longest %.3f s, "
                        "%.3f s held for a reader behind): this host did not run the simulator, or read its ports, "
                        "in time", c.slipped_s, c.slips, c.longest_slip_s, c.held_s)
            self._slips_said, self._slips_said_at = c.slipped_s, wall
        if wall - self._losses_said_at >= 1.0:
            self._report_losses()
            self._losses_said_at = wall

    def _report_losses(self) -> None:
        """Say which port lost output its reader was taking (a station whose process was not run for seconds):
        the run that follows is short of samples for the host's sake, not the device's."""
        for pty in [self.ref_link.pty] + [sl.link.pty for sl in self.slots]:
            said = self._losses_said.get(pty, 0)
            if pty.lost_by_reader > said:
                log.warning("simulated fixture: its %s port dropped %d bytes its reader did not take in time "
                            "(%d in all)", pty.name, pty.lost_by_reader - said, pty.lost_by_reader)
                self._losses_said[pty] = pty.lost_by_reader

    def _tick(self) -> None:
        if self.clock.time_scale > 1.0 and self._readers_behind():
            self.clock.hold()
        now = self.clock.now()
        while self._pending and self._pending[0].at_s <= now:
            self._apply_fault(self._pending.pop(0))
        running = self.clock.running()
        wall = time.monotonic()
        self._watchdogs(now, running)
        for m in self.io_modules.values():
            m.tick(now)                 # a start button held for a while lets go
        for ln in self._lines.values():
            if ln.wire:
                ln.wire.pump(running)
        self._report_slips(wall)
        self.ref_link.tick(wall)
        for sl in self.slots:
            sl.link.tick(wall)
        if not self.ref_link.pty.closed:
            self.reference.feed(self.ref_link.pty.read(), now)
        can_requests = self._can_requests()
        stream = running >= self._stream_due
        if stream:
            self._stream_due = running + STREAM_TICK_S
        # every unit's output of this tick is computed first and sent after, all at once: sent slot by slot,
        # a later slot's samples went out later by the earlier slots' physics, by more as a loaded host slowed
        # this loop, and its clock seemed to run slow against slot 1's (a real fixture's units stream side by side)
        self._outbox = []
        for sl in self.slots:
            self._tick_slot(sl, now, can_requests.get(sl.can_node, ()), stream)
        outbox, self._outbox = self._outbox, []
        for send, args in outbox:
            send(*args)
        out = self.reference.tick(now, sentences=stream, heard=not self.ref_link.pty.unheard(time.monotonic()))
        if out:
            self.ref_link.send_many(out)
        self.ref_link.pty.flush()           # what the terminal could not take last tick
        for sl in self.slots:
            sl.link.pty.flush()

    def _readers_behind(self) -> bool:
        """A station reading the reference's or a unit's port, slower than this clock sends (sim/clock.py)."""
        wall = time.monotonic()
        return self.ref_link.pty.behind(wall) or any(sl.link.pty.behind(wall) for sl in self.slots)

    def _watchdogs(self, now: float, running: float) -> None:
        """Every drive's own communication watchdog. A drive trips only when it was found silent on
        WATCHDOG_TICKS ticks in a row: between ticks this process's loop reads what reached its sockets,
        so a request that waited there while the previous tick ran (a real drive's UART had it at once)
        is heard before the drive gives up on its master."""
        for d in self.drives.values():
            silent = d.kin.moving(now) and running - d.last_heard > self.sim.watchdog_s and not d.alarm_code
            d.silent_ticks = d.silent_ticks + 1 if silent else 0
            if d.silent_ticks >= WATCHDOG_TICKS:
                d.silent_ticks = 0
                d.raise_alarm(WATCHDOG_ALARM, d.limits.estop_decel_dps2)

    def _tick_slot(self, sl: _Slot, now: float, can_requests, stream: bool = True) -> None:
        """One slot's unit: replies it owes, requests on its link and on the bus, its stream. An empty
        slot reads its link (the host's bytes go nowhere) and answers nothing."""
        data = sl.link.pty.read()
        if not sl.present:
            return
        if isinstance(sl.firmware, SerialTwin):
            self._tick_twin(sl, now, data, stream)
            return
        for reply in sl.firmware.due(now):      # a commit whose flash write is done, on the transport asked on
            self._reply(sl, reply)
        running = self.clock.running()
        frames = sl.frx.feed(data, running)     # every tick: a stale partial frame is dropped
        if data:
            sl.reply_via = "serial"
        # a unit that does not stream is computed when asked, else every IDLE_TICK_S: only its counter and latest
        # sample can be seen, and a reply brings them to now first
        resting = not sl.firmware.streaming and running < sl.idle_due
        if (stream and not resting) or frames or can_requests:
            if not sl.firmware.streaming:
                sl.idle_due = running + IDLE_TICK_S
            self._stream_slot(sl, now)          # first: a reply (the angles, the last sample) is of now
        for fr in frames:
            log.debug("slot %d: command %s (%d bytes) to address %#04x", sl.number,
                      eol_commands.COMMANDS.get(fr.cmd, hex(fr.cmd)), len(fr.data), fr.addr)
            if fr.addr in (sl.address, 0xFF):
                self._reply(sl, sl.firmware.handle(fr.cmd, fr.data, now))
        for data in can_requests:
            got = sl.can_rx.feed(data)
            if got is not None:
                sl.reply_via = "can"
                self._reply(sl, sl.firmware.handle(got[0], got[1], now))

    def _tick_twin(self, sl: _Slot, now: float, data: bytes, stream: bool) -> None:
        """A plugin's twin: the host's bytes handed over, its own sent back; its stream in the streams' blocks.
        A twin that raises, or answers with anything but a list of bytes, is said once by name and falls silent
        (the unit then answers nothing, as a unit whose firmware hung): a fault of the plugin, not of the fixture."""
        out = self._twin_call(sl, "receive", data, now) if data else []
        if data or stream:
            out += self._twin_call(sl, "tick", now)
        if out:
            self._outbox.append((sl.link.send_many, (out,)))

    def _twin_call(self, sl: _Slot, method: str, *args) -> list[bytes]:
        if sl.twin_failed:
            return []
        try:
            return _frames(getattr(sl.firmware, method)(*args), method)
        except Exception as e:          # a factory's code, run inside the simulator's loop
            sl.twin_failed = True
            why = str(e) if isinstance(e, TwinBroken) else f"{method}() raised {type(e).__name__}: {e}"
            log.error("slot %d: its compass twin %s:%s failed: %s; it answers nothing from now on", sl.number,
                      type(sl.firmware).__module__, type(sl.firmware).__qualname__, plugins.one_line(why))
            return []

    def _stream_slot(self, sl: _Slot, now: float) -> None:
        """The unit's samples up to ``now``, streamed if it streams."""
        block = sl.firmware.tick(now)
        if block is None or not len(block):
            return
        self._outbox.append((sl.link.send_frames, (
            compass_frame.encode_many(0x00, eol_commands.SAMPLE, eol_commands.encode_samples(*block.arrays())),
            SAMPLE_FRAME_LEN)))
        if self._can_bus is not None and sl.can_node is not None:
            self._outbox.append((self._send_can_samples, (sl, block)))

    def _reply(self, sl: _Slot, reply) -> None:
        if reply is None:
            return
        if sl.reply_via == "can":
            self._outbox.append((self._send_can_reply, (sl, reply)))
        else:
            self._outbox.append((sl.link.send, (compass_frame.encode(sl.address, *reply),)))

    def _can_requests(self) -> dict[int, list[bytes]]:
        """Request frames on the bus, by the node they are for."""
        out: dict[int, list[bytes]] = {}
        if self._can_bus is None:
            return out
        while (msg := self._can_bus.recv(0)) is not None:
            node = self._can_req_ids.get(msg.arbitration_id)
            if node is not None:
                out.setdefault(node, []).append(bytes(msg.data))
        return out

    def _open_can(self):
        """The simulator's side of the CAN bus; a udp_multicast bus gets a port of its own, so that two
        simulators on one host do not hear each other."""
        import can

        from ..fixture.compass.canbus import widen_receive_buffer
        from ..fixture.config import CanConfig
        port = None
        if self.sim.can_interface == "udp_multicast":
            port = _free_udp_port()
        cfg = CanConfig(self.sim.can_interface, self.sim.can_channel, port=port)
        bus = can.Bus(cfg.channel, interface=cfg.interface, receive_own_messages=False, **cfg.bus_kwargs())
        widen_receive_buffer(bus)
        return bus, port

    def _slot_endpoints(self, sl: _Slot) -> dict:
        ep = {"compass": {"serial": {"port": sl.link.path}},
              "unit": {"serial": sl.unit.serial, "kind": sl.unit.kind, "present": sl.present}}
        if self._can_bus is not None and sl.can_node is not None:
            from ..fixture.protocol import compass_can
            sl.can_ids, sl.can_rx = compass_can.frame_ids(sl.can_node), compass_can.Reassembler("EOL_REQ")
            self._can_req_ids[sl.can_ids["EOL_REQ"]] = sl.can_node
            ep["compass"]["can"] = {"interface": self.sim.can_interface, "channel": self.sim.can_channel,
                                    "node": sl.can_node, **({"port": self._can_port} if self._can_port else {})}
        return ep

    def _send_can_reply(self, sl: _Slot, reply) -> None:
        import can

        from ..fixture.protocol import compass_can
        for seg in compass_can.segments("EOL_RSP", *reply):
            self._can_bus.send(can.Message(arbitration_id=sl.can_ids["EOL_RSP"], data=seg, is_extended_id=False))

    def _send_can_samples(self, sl: _Slot, block) -> None:
        import can

        from ..fixture.protocol import compass_can
        coded = compass_can.encode_samples(*block.arrays())
        names = tuple(coded)
        for i in range(len(block)):             # the three messages of a sample go out together, as the unit sends
            for name in names:
                self._can_bus.send(can.Message(arbitration_id=sl.can_ids[name], data=coded[name][i].tobytes(),
                                               is_extended_id=False))


class TwinBroken(Exception):
    """A factory's twin answered with something that is not a list of bytes."""


def _frames(got, where: str) -> list[bytes]:
    """A twin's frames, checked: a list (or tuple) of bytes."""
    if not isinstance(got, (list, tuple)) or not all(isinstance(f, (bytes, bytearray)) for f in got):
        kind = type(got).__name__ if not isinstance(got, (list, tuple)) else f"a {type(got).__name__} holding " + \
            next(type(f).__name__ for f in got if not isinstance(f, (bytes, bytearray)))
        raise TwinBroken(f"{where}() returned {kind}, not a list of bytes")
    return list(got)


def _io_modules(fixture: FixtureConfig) -> dict[tuple[str, int], IoModuleSim]:
    """One simulated I/O module per device the station's inputs name. An input on a drive's id (its own
    digital input) is not simulated: the simulator says so before it starts."""
    drives = {(a.line, a.device_id): n for n, a in fixture.axes.items()}
    by_device: dict[tuple[str, int], list] = {}
    for cfg in fixture.inputs:
        if (cfg.line, cfg.device_id) in drives:
            raise DeviceInitError("simulated fixture", f"safety.inputs.{cfg.name} is on device {cfg.device_id} of "
                                  f"line {cfg.line}, the {drives[cfg.line, cfg.device_id]} drive: the simulator "
                                  "models inputs on an I/O module only (give it a device id of its own)")
        by_device.setdefault((cfg.line, cfg.device_id), []).append(cfg)
    return {key: IoModuleSim(key[1], wired) for key, wired in by_device.items()}
