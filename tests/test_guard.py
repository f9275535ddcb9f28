"""The guard door, the light curtain and the start button ([safety.inputs]), on the real simulator over Modbus:
no motion with the guard open, a guard opened mid-motion stops the axes and ends the unit ABORTED naming it,
a dead input module is an ERROR naming it, doctor says each input, a bad [safety.inputs] key is one line."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import threading
import time

import pytest

from compass_eol.cli import entry as cli
from compass_eol.sim.faults import FaultSpec
from compass_eol.stations.config import load_station

from .helpers import QUICK, STATION, FaultAt, edited, one_line_exit_2, only_stops, run_station

pytestmark = pytest.mark.sim

#: The shipped sim.toml's guard, as the tests edit it.
GUARD = '[safety.inputs.guard]\nline = "turntable"\ndevice_id = 5\ndiscrete_input = 0\nactive = "high"'


def _run(ep, tmp_path, *more) -> int:
    return cli.main([str(a) for a in ("run", "--station", STATION, "--recipe", QUICK, "--endpoints", ep,
                                      "--data-dir", tmp_path / "d", *more)])


def _record(tmp_path) -> dict:
    return json.loads(next((tmp_path / "d" / "SIM000001").glob("*/record.json")).read_text())


def _axis(sim, name) -> dict:
    return sim.snapshot()["axes"][name]


def _wait(what, cond, bound_s=120.0):
    deadline = time.monotonic() + bound_s
    while not cond():
        assert time.monotonic() < deadline, f"never: {what}"
        time.sleep(0.005)


class GuardOpenedInATurn(threading.Thread):
    """A person opens the guard while the turntable turns at the second (pitched) calibration pose: once
    the stage is at -30 deg and the table has begun its next turn. Keeps where the table started it."""

    def __init__(self, sim):
        super().__init__(daemon=True)
        self.sim, self.turn_from, self.opened_at, self.error = sim, None, None, None

    def run(self):
        try:
            _wait("the stage pitched forward", lambda: abs(_axis(self.sim, "pitch")["position_deg"] + 30) < 0.1
                  and not _axis(self.sim, "pitch")["moving"])
            _wait("the table still", lambda: not _axis(self.sim, "azimuth")["moving"])
            self.turn_from = _axis(self.sim, "azimuth")["position_deg"]
            _wait("the table turning", lambda: abs(_axis(self.sim, "azimuth")["position_deg"] - self.turn_from) > 2)
            self.sim.inject(FaultSpec("guard_open"))
            self.opened_at = _axis(self.sim, "azimuth")["position_deg"]
        except BaseException as e:      # said by the test, not lost in the thread
            self.error = e


@pytest.mark.slow
def test_a_guard_opened_mid_turn_stops_the_axes_and_aborts_naming_the_guard(tmp_path, sim_ep, capsys):
    sim, ep = sim_ep(time_scale=5.0)
    person = GuardOpenedInATurn(sim)
    person.start()
    code = _run(ep, tmp_path)
    person.join(10)
    out = capsys.readouterr().out
    assert person.error is None and person.opened_at is not None, person.error
    assert code == cli.EXIT_ABORTED, out
    assert "SIM000001: ABORTED (calibration: guard input (discrete input 0 of device 5" in out, out
    assert "the guard door is open" in out
    # read back from the simulator: nothing moves, the turn was cut short (a quarter turn of 90 deg was under
    # way), the stage was not levelled while the guard is open, and the last command each drive got is a stop
    snap = sim.snapshot()
    assert not any(a["moving"] for a in snap["axes"].values()), snap["axes"]
    assert abs(snap["axes"]["azimuth"]["position_deg"] - person.turn_from) < 60, (person.turn_from, snap["axes"])
    assert abs(snap["axes"]["pitch"]["position_deg"] + 30) < 0.5 and abs(snap["axes"]["roll"]["position_deg"]) < 0.5
    for d in sim.drives.values():
        stop = d.profile.fields[d.profile.operations["stop"].field].address
        assert d.writes[-1][1] == stop, (d.name, d.writes[-3:])
    rec = _record(tmp_path)
    assert rec["verdict"] == "ABORTED" and rec["phase"] == "calibration" and "guard" in rec["reason"]
    pitch = next(p for p in rec["safe_state_problems"] if p.startswith("pitch axis"))
    assert "not levelled: at -30" in pitch and "the guard door is open" in pitch and "not moved" in pitch


@pytest.mark.slow
def test_a_start_with_the_guard_open_is_refused_before_any_motion(tmp_path, sim_ep, capsys):
    sim, ep = sim_ep(faults=(FaultSpec("guard_open"),))
    before = {n: a["position_deg"] for n, a in sim.snapshot()["axes"].items()}
    code = _run(ep, tmp_path)
    out = capsys.readouterr().out
    assert code == cli.EXIT_ABORTED and "SIM000001: ABORTED (self-check: guard input" in out, out
    assert only_stops(sim)                                            # no move, no homing
    assert {n: a["position_deg"] for n, a in sim.snapshot()["axes"].items()} == pytest.approx(before, abs=1e-6)
    # a person closes the door: over the wire, as the simulated module's coil 0 is its input 0
    from pymodbus.client import ModbusTcpClient
    port = json.loads(ep.read_text())["lines"]["turntable"]["port"]
    with ModbusTcpClient("127.0.0.1", port=port, timeout=2) as c:
        assert not c.write_coil(0, True, device_id=5).isError()
    assert sim.snapshot()["inputs"]["guard"] is True
    assert _run(ep, tmp_path) == cli.EXIT_OK


def test_a_guard_opened_while_the_unit_fits_aborts_before_anything_is_written(tmp_path):
    """Nothing moves in the fit, but closing the guard again must not let the verification start by itself:
    the guard is polled with the e-stop, and the unit keeps the block it had."""
    from compass_eol.fixture.protocol import eol_commands
    res, sim, moving, tilt = run_station(tmp_path, progress=lambda s: FaultAt(s, "fit", FaultSpec("guard_open")))
    r = res.record
    assert (r.verdict, r.phase) == ("ABORTED", "fit") and "the guard door is open" in r.reason, (r.verdict, r.reason)
    assert sim.firmware.source == eol_commands.SOURCE_FACTORY and not moving


def test_homing_is_refused_while_the_guard_is_open(sim_ep):
    """Whoever asks for it (a cycle, a technician's put-safe): FixtureSession.home reads the guard first."""
    from compass_eol.fixture.errors import GuardOpen
    from compass_eol.sim.endpoints import load_endpoints, with_endpoints
    from compass_eol.stations.session import FixtureSession
    sim, ep = sim_ep(faults=(FaultSpec("guard_open"),))
    s = FixtureSession(with_endpoints(load_station(STATION).fixture, load_endpoints(ep)), 20.0)

    async def home():
        for line in s.lines.values():
            await line.connect()
        try:
            await s.home()
        finally:
            for line in s.lines.values():
                line.close()
    with pytest.raises(GuardOpen, match="guard input .*the guard door is open"):
        asyncio.run(home())
    assert only_stops(sim) and not any(a["moving"] for a in sim.snapshot()["axes"].values())


def test_a_dead_input_module_is_an_error_naming_it(tmp_path, sim_ep, capsys):
    sim, ep = sim_ep(faults=(FaultSpec("no_response", "io"),))
    code = _run(ep, tmp_path)
    out = capsys.readouterr().out
    assert code == cli.EXIT_DEVICE, out
    assert "SIM000001: ERROR (self-check: guard input (discrete input 0 of device 5 on 127.0.0.1:" in out, out
    assert "no reply" in out and only_stops(sim)


def test_an_input_module_that_dies_mid_motion_stops_the_motion(tmp_path):
    """Motion does not go on unwatched: the stage is stopped where it is and, the guard unknown, not levelled."""
    res, sim, moving, tilt = run_station(tmp_path, progress=lambda s: FaultAt(s, "calibration",
                                                                             FaultSpec("no_response", "io"),
                                                                             detail="pose 2/3"))
    r = res.record
    assert (r.verdict, r.phase) == ("ERROR", "calibration") and "of device 5" in r.reason, (r.verdict, r.reason)
    assert not moving and res.attention is not None and str(res.attention.need) == "device not answering"
    assert any("the guard could not be read" in p for p in r.safe_state_problems), r.safe_state_problems


def test_doctor_says_each_input_its_device_and_state(tmp_path, sim_ep, capsys):
    sim, ep = sim_ep(faults=(FaultSpec("guard_open"),))
    sim.inject(FaultSpec("start_press", None, 3600.0))
    code = cli.main(["doctor", "--station", str(STATION), "--endpoints", str(ep), "--json"])
    checks = {c["device"].split(" input ")[0]: c for c in json.loads(capsys.readouterr().out)
              if " input (" in c["device"]}
    assert code == cli.EXIT_OK                                       # the devices answer; the guard is said
    assert set(checks) == {"guard", "light curtain", "start"}
    assert checks["guard"]["device"].startswith("guard input (discrete input 0 of device 5 on 127.0.0.1:")
    assert checks["guard"]["detail"].startswith("answers: OPEN")
    assert checks["light curtain"]["detail"].startswith("answers: clear")
    assert checks["start"]["detail"].startswith("answers: pressed")
    sim.inject(FaultSpec("no_response", "io"))
    assert cli.main(["doctor", "--station", str(STATION), "--endpoints", str(ep)]) == cli.EXIT_DEVICE
    bad = [ln for ln in capsys.readouterr().out.splitlines() if "NOT READY" in ln]
    # each input named with its device; the first read waits out the timeout (TCP: the client then drops the
    # connection, so the others say that)
    assert len(bad) == 3 and all(" input (" in ln and "of device 5" in ln for ln in bad) and "no reply" in bad[0], bad


def test_the_idle_reading_carries_the_safety_inputs(sim_ep):
    from compass_eol.fixture.modbus.inputs import SafetyInputs
    from compass_eol.sim.endpoints import load_endpoints, with_endpoints
    from compass_eol.stations.offloop import off_loop
    from compass_eol.stations.service import read_fixture
    sim, ep = sim_ep()
    st = load_station(STATION)
    fixture = with_endpoints(st.fixture, load_endpoints(ep))

    async def read(fx=fixture):
        return await off_loop("reading the fixture", 10.0, read_fixture, fx, st.safety)
    assert asyncio.run(read()).inputs == SafetyInputs(guard_closed=True, curtain_clear=True, start_pressed=False)
    sim.inject(FaultSpec("start_press", None, 3600.0))
    sim.inject(FaultSpec("guard_open", None, 0.0))
    got = asyncio.run(read())
    assert got.inputs == SafetyInputs(guard_closed=False, curtain_clear=True, start_pressed=True)
    assert got.to_json()["inputs"]["guard_closed"] is False
    bare = dataclasses.replace(fixture, inputs=())
    assert asyncio.run(read(bare)).inputs is None                     # none wired: nothing asked
    sim.inject(FaultSpec("no_response", "io", 0.0))
    mute = asyncio.run(read())
    assert mute.inputs is None and "device 5" in mute.inputs_error and len(mute.axes) == 3


@pytest.mark.parametrize("new, key, why", [
    (GUARD.replace("[safety.inputs.guard]", "[safety.inputs.door]"), "safety.inputs.door", "unknown input"),
    (GUARD.replace('active = "high"', ""), "safety.inputs.guard.active", '"high" or "low"'),
    (GUARD.replace('"high"', '"closed"'), "safety.inputs.guard.active", "not one of high, low"),
    (GUARD.replace("discrete_input = 0", "discrete_input = 0\ncoil = 3"), "safety.inputs.guard.coil",
     "exactly one of"),
    (GUARD.replace("discrete_input = 0", "register = 10"), "safety.inputs.guard.bit", "missing"),
    (GUARD.replace("discrete_input = 0", "coil = 3\nbit = 2"), "safety.inputs.guard.bit", "only a register"),
    (GUARD.replace('"turntable"', '"turntabel"'), "safety.inputs.guard.line", "not one of"),
    (GUARD.replace("device_id = 5", "device_id = 0"), "safety.inputs.guard.device_id", "outside"),
    (GUARD.replace("discrete_input = 0", "discrete_input = 1"), "safety.inputs.light_curtain", "same point as"),
    (GUARD.replace("active", "polarity"), "safety.inputs.guard.polarity", "unknown key"),
    (GUARD.replace("discrete_input = 0", "discrete_inptu = 0", 1), "safety.inputs.guard.discrete_inptu",
     "unknown key"),                                        # the typo named, not the key it was meant to be
])
def test_a_bad_safety_inputs_key_is_one_line(tmp_path, capsys, new, key, why):
    st = edited(tmp_path, STATION, "st.toml", **{GUARD: new})
    one_line_exit_2(capsys, tmp_path, st, QUICK, f"st.toml: {key}", why)


def test_a_guard_opened_as_the_motion_itself_fails_leaves_no_fault_untaken():
    """The motion's task fails (a drive timed out) in the same turn as the guard check raises: the check's
    GuardOpen is raised and the motion's fault is taken from its task, so asyncio prints no "Task exception
    was never retrieved" traceback on the operator's terminal (seen on a loaded host, under a stop)."""
    import gc

    from compass_eol.fixture.errors import DeviceTimeoutError, GuardOpen
    from compass_eol.stations.session import watched

    untaken = []

    async def main():
        asyncio.get_running_loop().set_exception_handler(lambda loop, context: untaken.append(context))
        fails = asyncio.Event()

        async def motion():
            await fails.wait()
            raise DeviceTimeoutError("azimuth axis", "no reply within 0.5 s")

        async def check():
            if check.calls:
                fails.set()
                await asyncio.sleep(0)          # the motion's task ends in this turn
                raise GuardOpen("guard", "the guard is open")
            check.calls += 1
        check.calls = 0

        with pytest.raises(GuardOpen):
            await watched(motion(), check, 0.001, tolerate_silence=False)
        gc.collect()
        await asyncio.sleep(0)

    asyncio.run(main())
    assert not untaken, untaken
