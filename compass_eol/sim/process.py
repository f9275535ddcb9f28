"""The simulated fixture in a process of its own, as a real fixture is: its own CPU, its own interpreter.

A simulator in the station's process shares one interpreter lock with the station's stream readers,
its Modbus client and its event loop: on a loaded host every syscall that gives the lock up may wait a
switch interval to get it back, and the drives' replies come late for no reason a fixture would
have. The station's front ends (run, demo, panel, bench) therefore start the simulator here: a child
process (spawned, not forked: the parent may already run threads) that owns a SimulatedFixture and
takes the few commands a test, a bench or the panel's harness gives a fixture from outside (a fault,
a technician's service, the next unit, a snapshot of its state) over a pipe.

The child never acts on Ctrl-C, SIGTERM or SIGHUP (a terminal's or a supervisor's signal reaches the
whole process group): the station in front of it must still be able to stop its axes and level its
stage. It stops when told, or when its parent goes away (the pipe closes, also while it starts: it
then stops the fixture it started, so its temporary folder goes with it).
"""

from __future__ import annotations

import multiprocessing
import signal

from ..fixture.config import FixtureConfig
from ..fixture.errors import DeviceNotAvailableError
from .faults import FaultSpec
from .config import SimConfig
from .fixture import SimulatedFixture, check_twins

#: Commands the child takes, each a method of SimulatedFixture.
COMMANDS = ("inject", "service", "release_estop", "set_input", "place_unit", "snapshot")
START_TIMEOUT_S = 60.0
CALL_TIMEOUT_S = 15.0


def _child(conn, fixture: FixtureConfig, sim: SimConfig, slipped=None) -> None:
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, signal.SIG_IGN)
    fx = SimulatedFixture(fixture, sim)
    if slipped is not None:

        def note(seconds: float) -> None:
            slipped.value = seconds
        fx.slip_listeners.append(note)
    try:
        started = ("ok", fx.start())
    except Exception as e:          # the reason crosses the pipe as text: the parent names it
        started = ("error", str(e))
    try:
        conn.send(started)
        while started[0] == "ok":
            try:
                name, args = conn.recv()
            except (EOFError, OSError):
                return              # the parent is gone
            if name == "stop":
                return
            if name not in COMMANDS:
                conn.send(("error", f"{name!r} is not a command of the simulated fixture"))
                continue
            try:
                result = getattr(fx, name)(*args)
                conn.send(("ok", result))
            except Exception as e:
                conn.send(("error", f"{type(e).__name__}: {e}"))
    except OSError:
        return                      # the parent went away while the fixture started
    finally:
        fx.stop()
        try:
            conn.send(("ok", None))
        except OSError:
            pass


def can_for(fixture: FixtureConfig) -> dict:
    """The simulated CAN bus for a station config's CAN slots, as SimConfig fields: the channel they name,
    on udp_multicast. A python-can virtual bus exists inside one process only, so a simulator in a
    process of its own offers none to slots that name one."""
    can = next((s.compass.can for s in fixture.all_slots if s.compass.can), None)
    if can is None or can.interface == "virtual":
        return {"can_channel": None}
    return {"can_channel": can.channel, "can_interface": "udp_multicast"}


def for_station(fixture: FixtureConfig, sim: SimConfig, **over) -> SimProcess:
    """The simulator of a station config's [sim] table (with ``over`` replacing its fields), not started."""
    import dataclasses
    return SimProcess(fixture, dataclasses.replace(sim, **can_for(fixture), **over))


class SimProcess:
    """A SimulatedFixture in a child process: start, stop, and the fixture's outside commands."""

    def __init__(self, fixture: FixtureConfig, sim: SimConfig = SimConfig()):
        self.config, self.sim = fixture, sim
        self.endpoints: dict = {}
        self._proc = None
        self._conn = None
        self._slipped = None

    def start(self, timeout_s: float = START_TIMEOUT_S) -> dict:
        check_twins(self.config)        # here, one line: in the child it would end as its traceback
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._slipped = ctx.Value("d", 0.0, lock=False)     # one writer, one reader of one double
        self._proc = ctx.Process(target=_child, args=(child, self.config, self.sim, self._slipped),
                                 name="compass-eol-sim", daemon=True)
        self._proc.start()
        child.close()
        if not self._conn.poll(timeout_s):
            self.stop()
            raise DeviceNotAvailableError("simulated fixture", f"did not start within {timeout_s:g} s")
        status, value = self._conn.recv()
        if status != "ok":
            self.stop()
            raise DeviceNotAvailableError("simulated fixture", f"did not start: {value}")
        self.endpoints = value
        return value

    def _call(self, name: str, *args):
        if self._conn is None:
            raise DeviceNotAvailableError("simulated fixture", "is not running")
        self._conn.send((name, args))
        if not self._conn.poll(CALL_TIMEOUT_S):
            raise DeviceNotAvailableError("simulated fixture", f"{name}: no answer within {CALL_TIMEOUT_S:g} s")
        status, value = self._conn.recv()
        if status != "ok":
            raise DeviceNotAvailableError("simulated fixture", f"{name}: {value}")
        return value

    def inject(self, fault: FaultSpec) -> None:
        self._call("inject", fault)

    def service(self) -> None:
        self._call("service")

    def release_estop(self) -> None:
        self._call("release_estop")

    def set_input(self, name: str, active: bool) -> None:
        """A hand at the fixture: the guard, the light curtain or the start button (SimulatedFixture.set_input)."""
        self._call("set_input", name, active)

    def place_unit(self, unit_seed: int, serial: str | None = None, kind: str | None = None, slot: int = 1) -> None:
        self._call("place_unit", unit_seed, serial, kind, slot)

    def snapshot(self) -> dict:
        return self._call("snapshot")

    def slipped_s(self) -> float:
        """Wall seconds the simulator's clock has stood still so far (shared memory: no call, no wait)."""
        return float(self._slipped.value) if self._slipped is not None else 0.0

    @property
    def pid(self) -> int | None:
        """The child's process id (its CPU is the simulator's)."""
        return self._proc.pid if self._proc is not None else None

    @property
    def errors(self) -> list[str]:
        return self.snapshot()["errors"]

    def stop(self) -> None:
        """Stop the child and wait for it (its fixture's thread is joined there); idempotent."""
        conn, proc, self._conn, self._proc = self._conn, self._proc, None, None
        if conn is not None:
            try:
                conn.send(("stop", ()))
                conn.poll(15.0)
            except (OSError, BrokenPipeError):
                pass
            conn.close()
        if proc is not None:
            proc.join(15.0)
            if proc.is_alive():     # a hung simulator: it is only a simulator, and the station is safe
                proc.kill()
                proc.join(5.0)

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()
