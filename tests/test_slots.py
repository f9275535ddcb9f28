"""A multi-slot fixture (stations/sim4.toml): four units, one motion, a verdict and a record each.

Slots 1 and 2 are serial, 3 and 4 CAN (python-can's virtual bus: SocketCAN cannot exist here); the
slots sit at 0, 90, 180 and 270 deg round the table. Faults are injected at fixture times inside the
calibration motion (homing is over by 40 s of fixture time in every run of these seeds).
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from compass_eol.calibration.model import ArxParams
from compass_eol.fixture.protocol import eol_commands
from compass_eol.sim.faults import parse_fault
from compass_eol.sim.config import SimUnit
from compass_eol.sim.process import SimProcess
from compass_eol.sim.endpoints import with_endpoints
from compass_eol.recipes.recipe import load_recipe
from compass_eol.stations.config import load_station
from compass_eol.stations.controller import Station
from compass_eol.stations.progress import Progress

pytestmark = pytest.mark.sim

ROOT = Path(__file__).resolve().parents[1]
SIM4 = ROOT / "compass_eol" / "stations" / "sim4.toml"
QUICK = ROOT / "compass_eol" / "recipes" / "quick.toml"
SCALE = 6.0
GOOD = tuple(SimUnit("good", 21 + i) for i in range(4))


def cycle(tmp_path, units=GOOD, faults=(), mounts=None, serials=None, spy=None, progress=None):
    """One cycle of sim4 on quick.toml against the simulator in its own process, as the CLI runs it; the
    slot results, the fixture's state at the end (SimProcess.snapshot) and the tilt. ``progress(sim)``:
    the station's Progress."""
    st = load_station(SIM4)
    fx = st.fixture
    if mounts is not None:  # what the station config says of each slot's mounting
        fx = dataclasses.replace(
            fx, slots=tuple(dataclasses.replace(s, mount_deg=m) for s, m in zip(fx.slots, mounts, strict=False))
        )
    st = dataclasses.replace(st, data_dir=tmp_path / "data", fixture=fx)
    sim = SimProcess(fx, dataclasses.replace(st.sim, time_scale=SCALE, units=tuple(units),
                                                   can_channel="239.74.163.4", can_interface="udp_multicast",
                                                   faults=tuple(parse_fault(f, slots=4) for f in faults)))
    ep = sim.start()
    try:
        prog = progress(sim) if progress else Progress(open("/dev/null", "w"))
        station = Station(st, load_recipe(QUICK), with_endpoints(fx, ep), SCALE, prog)
        if spy:
            spy(station)
        try:
            res = asyncio.run(station.run_slots(serials or {n: None for n in range(1, 5)}))
        finally:
            station.close()
        state = sim.snapshot()
    finally:
        sim.stop()
    assert not state["errors"]
    return res, state, [state["axes"][a]["position_deg"] for a in ("pitch", "roll")]


def verdicts(res):
    return [r.result.record.verdict if r.result else "WRONG" for r in res]


def rotation_deg(params_path: Path) -> float:
    """The rotation in the static map written to the unit (polar decomposition): what a mounting error
    written into the unit would show as."""
    w, _ = ArxParams.load(params_path).static_map()
    u, _, vt = np.linalg.svd(w)
    r = u @ vt
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))))


@pytest.mark.slow
def test_four_slots_three_pass_one_noisy_fails_each_with_its_own_record(tmp_path):
    units = GOOD[:2] + (SimUnit("noisy", 23),) + GOOD[3:]
    res, sim, _ = cycle(tmp_path, units)
    assert verdicts(res) == ["PASS", "PASS", "FAIL", "PASS"]
    dirs = {r.result.run_dir for r in res}
    assert len(dirs) == 4
    for r in res:
        rec = json.loads((r.result.run_dir / "record.json").read_text())
        assert rec["serial"] == sim["slots"][r.slot - 1]["serial"] and rec["slot"]["number"] == r.slot
        assert rec["params"]["committed"]
        assert f"<td>{r.slot} of 4, mounted at" in (r.result.run_dir / "report.html").read_text()
        assert sim["slots"][r.slot - 1]["source"] == eol_commands.SOURCE_COMMITTED     # its own block, its own unit
    assert "static_heading_rmse" in res[2].result.record.reason
    # the CAN slots went over the bus, the serial ones over their ports
    assert res[2].result.record.fixture["compass"]["transport"] == "can"
    assert res[1].result.record.fixture["compass"]["transport"] == "serial"


@pytest.mark.slow
def test_a_slot_that_disconnects_mid_run_ends_error_alone(tmp_path):
    res, _, _ = cycle(tmp_path, faults=["disconnect:compass2@40"])
    assert verdicts(res) == ["PASS", "ERROR", "PASS", "PASS"]
    bad = res[1].result.record
    assert bad.phase == "calibration" and "slot 2" in bad.reason


class FaultOnEntering(Progress):
    """Injects a simulator fault as the cycle enters a phase after another (before its first device call)."""

    def __init__(self, sim, after, phase, fault):
        super().__init__(open("/dev/null", "w"), live=False)
        self.sim, self.after, self.entering, self.fault = sim, after, phase, fault
        self.seen = set()

    def say(self, phase, detail=""):
        super().say(phase, detail)
        self.seen.add(phase)
        if phase == self.entering and self.after in self.seen and self.fault:
            self.sim.inject(parse_fault(self.fault, slots=4))
            self.fault = None


@pytest.mark.slow
def test_a_slot_whose_stream_does_not_start_ends_error_alone(tmp_path):
    """Slot 2's link is gone as verification begins: its stream cannot start; the others' streams start
    beside it and their units go on to PASS."""
    res, _, tilt = cycle(tmp_path, progress=lambda sim: FaultOnEntering(sim, "write-back", "verification",
                                                                         "disconnect:compass2"))
    assert verdicts(res) == ["PASS", "ERROR", "PASS", "PASS"]
    bad = res[1].result.record
    assert bad.phase == "verification" and "slot 2" in bad.reason, bad.reason
    assert max(abs(t) for t in tilt) < 0.1


@pytest.mark.slow
def test_an_estop_ends_every_slot_aborted_with_one_safe_state(tmp_path):
    calls = []

    def spy(station):
        real = station._make_safe

        async def counted(cyc):
            calls.append(cyc)
            return await real(cyc)
        station._make_safe = counted
    res, _, _ = cycle(tmp_path, faults=["estop@40"], spy=spy)
    assert verdicts(res) == ["ABORTED"] * 4
    assert len(calls) == 1
    assert all("emergency stop" in r.result.record.reason for r in res)
    assert all([p["name"] for p in r.result.record.phases].count("safe state") == 1 for r in res)


# -- one cycle of good units asserted three ways ------------------------------------------------
# Slot 2 sits 5 deg round and the config says so; slot 3 sits 5 deg round and the config says 0; every
# paired slot's verification stamps are stretched by 5,000 ppm; the reports' plots are watched. Each is
# its own subject, none changes what the others assert, and a four-slot cycle is 20 CPU-seconds.

@pytest.fixture(scope="module")
def good_cycle(tmp_path_factory):
    """(slot results, the plots handed to each report, the paired verification recordings stretched)."""
    from compass_eol.streams import slotlog
    recordings, stretched, handed = {}, set(), []
    init, stamps = slotlog.SlotLog.__init__, slotlog.host_map

    def counted(self, own, sync, *args, **kwargs):     # each slot's recordings in order: calibration first
        recordings[id(own.compass)] = recordings.get(id(own.compass), 0) + 1
        if own is not sync and recordings[id(own.compass)] > 1:
            stretched.add(id(own))
        init(self, own, sync, *args, **kwargs)

    def stretched_stamps(log):
        last, host = stamps(log)
        return (last, host + 5e-3 * (host - host.mean())) if id(log) in stretched else (last, host)

    def spy(station):
        real = station.workers.run

        async def watched(what, timeout_s, fn, *args):
            if what == "writing the report":
                handed.append(args[-1])
            return await real(what, timeout_s, fn, *args)
        station.workers.run = watched
    units = (GOOD[0], dataclasses.replace(GOOD[1], mount_deg=(5.0, 0.0, 0.0)),
             dataclasses.replace(GOOD[2], mount_deg=(5.0, 0.0, 0.0)), GOOD[3])
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(slotlog.SlotLog, "__init__", counted)
        mp.setattr(slotlog, "host_map", stretched_stamps)
        res, _, _ = cycle(tmp_path_factory.mktemp("good"), units, mounts=[(0, 0, 0), (5.0, 0, 0), (0, 0, 0), (0, 0, 0)],
                          spy=spy)
    return res, handed, stretched


@pytest.mark.slow
@pytest.mark.xdist_group("slots_good_cycle")
def test_the_report_calibration_plots_are_drawn_in_the_workers_while_the_fixture_verifies(good_cycle):
    """On a multi-slot station each unit's calibration plot comes back from its data job (drawn in a worker
    during the motion) and goes to its report, which does not draw it again in the record phase."""
    res, handed, _ = good_cycle
    assert verdicts(res) == ["PASS"] * 4 and len(handed) == 4
    assert all(f.get("calibration", "").startswith("<svg") for f in handed)
    assert all("<h2>Calibration heading error</h2>" in (r.result.run_dir / "report.html").read_text() for r in res)


@pytest.mark.slow
@pytest.mark.xdist_group("slots_good_cycle")
def test_a_mounting_offset_is_applied_and_not_written_into_the_unit(good_cycle):
    """Slot 2 sits 5 deg round and the config says so: PASS, nothing of it in the parameters. Slot 3 sits
    5 deg round and the config says 0: the unit is calibrated to the wrong truth, which shows as a 5 deg
    rotation in its written parameters (what the mount correction keeps out)."""
    res, _, _ = good_cycle
    assert verdicts(res) == ["PASS"] * 4
    rot = [rotation_deg(r.result.run_dir / "params.json") for r in res]
    assert rot[1] < 1.0 and rot[0] < 1.0
    assert rot[2] == pytest.approx(5.0, abs=1.0)


@pytest.mark.slow
@pytest.mark.xdist_group("slots_good_cycle")
def test_a_paired_slot_is_verified_on_its_calibrations_clock_ratio_whatever_its_verification_stamps_say(
        good_cycle):
    """Two crystals keep their rate through a run: a paired slot's verification is timed by the clock ratio
    its calibration measured, and only its offset is taken from its own stamps. Here the host's stamps of
    every paired slot's verification stream are stretched by 5,000 ppm about their middle (what a loaded
    host's stamps do to a short recording at a fast clock, and worse): at 30 deg/s that would be degrees of
    heading error, and the units still PASS, with the stamps' own ratio in the record beside the
    calibration's."""
    res, _, stretched = good_cycle
    assert len(stretched) == 3
    assert verdicts(res) == ["PASS"] * 4, [r.result.record.reason for r in res]
    for r in res[1:]:
        al = r.result.record.alignment
        assert al["verification_clock_ratio_ppm"] > 3000    # the 5,000 put in, and the host's own noise
        assert abs(al["clock_ratio_ppm"]) < 1000


@pytest.mark.slow
def test_an_empty_slot_is_left_out_and_a_wrong_unit_stores_nothing(tmp_path):
    units = GOOD[:3] + (SimUnit(present=False),)
    res, sim, _ = cycle(tmp_path, units, serials={1: None, 2: "NOT-THIS-ONE", 3: None})
    assert [r.slot for r in res] == [1, 2, 3]
    assert verdicts(res) == ["PASS", "WRONG", "PASS"]
    assert not (tmp_path / "data" / "NOT-THIS-ONE").exists()
    assert not (tmp_path / "data" / sim["slots"][1]["serial"]).exists()


def _cli(tmp_path, *args):
    import subprocess
    import sys
    return subprocess.run([sys.executable, "-m", "compass_eol", "run", "--station", str(SIM4), "--recipe", str(QUICK),
                           "--data-dir", str(tmp_path / "data"), *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=600)


@pytest.mark.slow
def test_run_prints_a_verdict_line_per_slot_and_exits_with_the_worst(tmp_path):
    p = _cli(tmp_path, "--slot", "1", "--slot", "3", "--time-scale", str(SCALE))
    assert p.returncode == 0, p.stdout + p.stderr
    lines = p.stdout.splitlines()
    assert "SIM000021: PASS" in lines and "SIM000023: PASS" in lines
    assert "cycle: slot 1 SIM000021: PASS; slot 3 SIM000023: PASS" in lines


@pytest.mark.slow
def test_every_slot_can_slots_included_runs_against_a_separate_simulator(tmp_path):
    """The four-slot station against `compass-eol sim` in its own process: the serial slots on their ptys,
    the CAN slots over udp_multicast (a virtual bus could not leave the simulator's process)."""
    import subprocess
    import sys
    import time
    ep = tmp_path / "ep.json"
    sim = subprocess.Popen([sys.executable, "-m", "compass_eol", "sim", "--station", str(SIM4), "--time-scale",
                            str(SCALE), "--endpoints", str(ep)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                           cwd=ROOT)
    try:
        deadline = time.monotonic() + 60
        while not ep.exists():
            assert sim.poll() is None and time.monotonic() < deadline, sim.stderr.read()
            time.sleep(0.1)
        assert json.loads(ep.read_text())["slots"][2]["compass"]["can"]["interface"] == "udp_multicast"
        p = _cli(tmp_path, "--endpoints", str(ep))
    finally:
        sim.terminate()
        sim.wait(30)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "cycle: slot 1 SIM000021: PASS; slot 2 SIM000022: PASS; slot 3 SIM000023: PASS; slot 4 SIM000024: PASS" \
        in p.stdout.splitlines(), p.stdout


@pytest.mark.parametrize("args, needle", [
    (["--slot", "9"], "--slot '9': expected N or N=SERIAL with N from 1 to 4"),
    (["--slot", "2", "--slot", "2"], "slot 2 is named twice"),
    (["--slot", "2=../x"], "--slot 2"),
    (["--serial", "SIM000021"], "--serial: "),
])
def test_bad_slot_arguments_are_one_line_and_exit_2(tmp_path, args, needle):
    p = _cli(tmp_path, *args)
    assert p.returncode == 2 and needle in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not (tmp_path / "data").exists()


def test_a_cycle_without_a_unit_in_the_sync_slot_is_refused(tmp_path):
    p = _cli(tmp_path, "--slot", "2", "--time-scale", str(SCALE))
    assert p.returncode == 2 and "slot 1 holds no unit" in p.stderr, p.stdout + p.stderr
    assert not (tmp_path / "data").exists()                 # refused before the fixture was touched


@pytest.mark.slow
def test_loop_asks_each_slot_and_prints_the_tally(tmp_path):
    """Enter for slots 1 and 3 (read from the unit), '-' for 2 and 4 (empty), then q."""
    import subprocess
    import sys
    p = subprocess.run([sys.executable, "-m", "compass_eol", "run", "--station", str(SIM4), "--recipe", str(QUICK),
                        "--data-dir", str(tmp_path / "data"), "--loop", "--time-scale", str(SCALE)],
                       input="\n-\n\n-\nq\n", capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "cycle: slot 1 SIM000021: PASS; slot 3 SIM000023: PASS" in p.stdout
    assert "2 unit(s): PASS 2, FAIL 0" in p.stdout
    assert not (tmp_path / "data" / "SIM000022").exists()


def test_a_slot_is_paired_across_slips_of_the_host_clock_that_bend_both_streams():
    """Two units on crystals 40 ppm apart, streamed by one simulator whose clock stood still three times
    (160 ms each, at the same host instant for both streams), each read a few ms late at random and the
    slot's reader starved through one stretch: the pairing of the two counters is the true one."""
    from compass_eol.streams.slotlog import pair_clocks
    rng = np.random.default_rng(7)
    fixture_t = np.arange(0.0, 40.0, 0.02)                   # a 20 ms block each, 40 s of fixture time
    host = fixture_t / 6.0 + 2.0                              # time scale 6
    for at in (8.0, 19.0, 31.0):
        host = host + 0.160 * (fixture_t >= at)
    sync_counter = np.round(fixture_t * 100.0)
    own_counter = np.round(fixture_t * 100.0 * (1 + 40e-6)) + 5_000
    sync_host = host + rng.exponential(0.003, len(host))
    own_host = host + rng.exponential(0.003, len(host))
    own_host[(fixture_t > 24.0) & (fixture_t < 25.0)] += 0.1
    alpha, beta = pair_clocks((sync_counter, sync_host), (own_counter, own_host))
    err = alpha * sync_counter + beta - (sync_counter * (1 + 40e-6) + 5_000)
    assert np.abs(err).max() < 0.5, np.abs(err).max()        # half a 10 ms sample over the whole run


def _tilt_run(delay_of_t):
    """100 s at 100 Hz: six tilt moves of 30 deg spread over the run; the compass's specific force at
    t + delay_of_t(t) against the reference at t (a paired slot whose pairing left a rate error)."""
    from compass_eol.sim.kinematics import true_body_vectors
    from compass_eol.streams.recorder import Label
    t = np.arange(0, 100, 0.01)
    starts = np.arange(8.0, 98.0, 16.0)
    tilt = np.zeros_like(t)
    for i, a in enumerate(starts):
        ramp = np.clip((t - a) / 1.5, 0, 1) * 30.0 * (1 if i % 2 == 0 else -1)
        tilt = tilt + ramp
    pitch = lambda x: np.interp(x, t, tilt)             # noqa: E731
    roll = lambda x: 0.5 * np.interp(x, t, tilt)        # noqa: E731
    tc = t + delay_of_t(t)
    _, acc = true_body_vectors(np.zeros_like(t), pitch(tc), roll(tc), 50.0, 66.0)
    zeros = np.zeros_like(t)
    block = eol_commands.SampleBlock(
        np.arange(len(t)), np.tile([20.0, 0, 40.0], (len(t), 1)), acc, zeros, zeros, zeros
    )
    ref = {"t_ref": t, "t_host": t, "sync_count": np.full(len(t), -1), "heading": zeros, "pitch": pitch(t),
           "roll": roll(t), "pairing_s": np.float64(0.6)}
    return block, ref, [Label(0, "calibration", 0, "dynamic")]


def test_a_paired_slots_rate_error_is_found_from_its_tilt_moves_and_removed():
    """The reference runs 2000 ppm slow against a paired slot (40 ms over the 100 s run, 80 ms from end to
    end around a 20 ms offset): the drift is found from the six tilt moves and the aligned reference
    follows the compass within a fraction of a sample; a slot on the sync wire is left alone."""
    from compass_eol.streams.aligned import align
    block, ref, labels = _tilt_run(lambda t: 0.02 + 2000e-6 * (t - 50.0))
    al = align(block, ref, labels, 100.0, max_delay_s=0.1)
    assert al.drift == pytest.approx(2000e-6, rel=0.1)
    assert np.abs(al.ref_pitch - np.interp(al.t + 0.02 + 2000e-6 * (al.t - 50.0), al.t, ref["pitch"])).max() < 0.2
    ref.pop("pairing_s")
    assert align(block, ref, labels, 100.0, max_delay_s=0.1).drift == 0.0


def test_a_paired_slots_verification_delay_is_searched_around_its_calibrations():
    """A paired slot's verification searches its delay within the pairing's uncertainty (here 0.2 s) of its
    calibration's (0.4 s), not over a window around zero: the true 0.45 s is found, where a search of that
    width around zero ends at its edge (and a wide one, at a fast clock, matched a tilt move seconds off)."""
    from compass_eol.streams.aligned import DelayError, align
    block, ref, labels = _tilt_run(lambda t: 0.45 + 0.0 * t)
    ref["pairing_s"] = np.float64(0.2)
    al = align(block, ref, labels, 100.0, max_delay_s=0.0, around_s=0.4)
    assert al.delay.delay_s == pytest.approx(0.45, abs=0.01)
    with pytest.raises(DelayError, match="edge"):
        align(block, ref, labels, 100.0, max_delay_s=0.0)


def test_tilt_moves_a_paired_slots_stream_does_not_cover_are_left_out():
    """The reference tilts on after the compass stream ended (or before it began): those moves hold no
    compass sample, so they give no delay, and the slot is still aligned (an idle host's fourth cycle
    had both CAN slots end ERROR in the fit: "arange: cannot compute length")."""
    import dataclasses

    from compass_eol.streams.aligned import align
    block, ref, labels = _tilt_run(lambda t: 0.02 + 2000e-6 * (t - 50.0))
    keep = np.arange(len(block.counter)) < 6000              # the compass's first 60 s of the reference's 100
    block = eol_commands.SampleBlock(*(np.asarray(getattr(block, f.name))[keep] for f in dataclasses.fields(block)))
    al = align(block, ref, labels, 100.0, max_delay_s=0.1)
    assert np.isfinite(al.delay.delay_s) and al.t[-1] < 60.0 and np.isfinite(al.drift)


def test_a_slots_clock_line_ignores_reads_that_all_ran_late_and_stretches_a_starved_reader_missed():
    """Host time of a slot's blocks: a true line, each read late by a random few ms, and three stretches
    whose every read waited 120 ms (its reader starved on a loaded host): the line is the true one."""
    from compass_eol.streams.slotlog import clock_line
    rng = np.random.default_rng(5)
    counter = np.arange(0, 64_000, 10)
    true_a, true_b = 0.01 * (1 + 40e-6), 3.0                 # 100 Hz on a crystal 40 ppm fast
    host = true_a * counter + true_b + rng.exponential(0.004, len(counter))
    for start in (9_000, 30_000, 52_000):                    # one window of the 64 each
        host[(counter >= start) & (counter < start + 1_000)] += 0.120
    a, b = clock_line(counter, host)
    err = (a * counter + b) - (true_a * counter + true_b)
    assert np.abs(err).max() < 0.5e-3, np.abs(err).max()     # a small fraction of a 10 ms sample


def test_the_simulated_units_outputs_of_a_tick_go_out_together_after_every_unit_is_computed(tmp_path):
    """Sent slot by slot, a later slot's samples went out later by the earlier slots' physics (more as a
    loaded host slowed the simulator's loop), and its clock seemed to run slow against slot 1's."""
    from compass_eol.sim.fixture import SimulatedFixture

    from .helpers import wait_until
    st = load_station(SIM4)
    fx = SimulatedFixture(st.fixture, dataclasses.replace(st.sim, time_scale=SCALE, units=GOOD,
                                                          can_channel="239.74.163.5", can_interface="udp_multicast"))
    events: list[tuple[str, int]] = []

    def spy(sim):
        tick = sim._tick

        def counted():
            events.append(("tick", 0))
            tick()
        sim._tick = counted
        for sl in sim.slots:
            sl.firmware.streaming = True
            compute, send, send_can = sl.firmware.tick, sl.link.send_frames, sim._send_can_samples

            def computed(now, sl=sl, compute=compute):
                events.append(("compute", sl.number))
                return compute(now)

            def sent(*args, sl=sl, send=send):
                events.append(("send", sl.number))
                return send(*args)
            sl.firmware.tick, sl.link.send_frames = computed, sent
        sim._send_can_samples = lambda sl, block, send_can=send_can: (events.append(("send", sl.number)),
                                                                      send_can(sl, block))
    fx.start()
    try:
        fx.call(spy, fx)
        wait_until(lambda: sum(e == ("tick", 0) for e in events) > 20, "twenty ticks")
    finally:
        fx.stop()
    ticks = "".join("|" if kind == "tick" else kind[0] for kind, _ in events).split("|")[2:-1]
    streamed = [t for t in ticks if "s" in t]
    assert streamed and all(t.rstrip("s").count("s") == 0 for t in streamed), ticks[:5]


def test_the_load_bench_judges_each_can_slot_by_its_own_idle_rmse():
    from compass_eol.bench import load
    records = [{"slot": {"number": n}, "measurements": [{"name": "dynamic_heading_rmse", "value": v},
                                                          {"name": "static_heading_rmse", "value": 9.0}]}
               for n, v in ((3, 0.18), (4, 0.15), (3, 0.17), (4, None))]
    assert load.slot_dynamic_rmse(records + [{"slot": None, "measurements": []}]) == {3: [0.18, 0.17], 4: [0.15]}
    assert load.can_slots(load.SIM4) == [3, 4]
    held, ok = load.can_rmse_table({3: [0.18, 0.17], 4: [0.15]}, {3: [0.18], 4: [0.165]}, [3, 4])
    assert ok and held[-1].endswith("| 1.10x | yes |")
    missed, ok = load.can_rmse_table({3: [0.18], 4: [0.15]}, {3: [0.18], 4: [0.166]}, [3, 4])
    assert not ok and missed[-1].endswith("| no |")
    unmeasured, ok = load.can_rmse_table({3: [0.18]}, {3: [0.18], 4: [0.1]}, [3, 4])
    assert not ok and "not measured" in unmeasured[-1]
