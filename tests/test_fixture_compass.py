"""The compass driver against the simulated unit over a pseudo-terminal and python-can's virtual bus."""

import struct
import time

import numpy as np
import pytest

from compass_eol.fixture.errors import DeviceIOError
from compass_eol.fixture.protocol import eol_commands
from compass_eol.sim.faults import FaultSpec

from .helpers import Axes, compass, fixture_s_later, read_samples, run, unit_booted, wait_until

pytestmark = pytest.mark.sim


def static_inverse(unit, rate=100.0) -> eol_commands.ParamBlock:
    """The exact static calibration of a simulated unit: h = K^-1 (v - o)."""
    kinv = np.linalg.inv(unit.mag_gain)
    return eol_commands.ParamBlock(rate, (kinv,), (), -kinv @ unit.hard_iron_uT,
                        np.linalg.inv(unit.acc_gain), -np.linalg.inv(unit.acc_gain) @ unit.acc_bias)


def dynamic_block(rate=100.0) -> eol_commands.ParamBlock:
    return eol_commands.ParamBlock(rate, (0.5 * np.eye(3), 0.2 * np.eye(3), 0.1 * np.eye(3)), (0.2 * np.eye(3),),
                        np.array([1.0, -2.0, 3.0]), np.eye(3), np.zeros(3))


@pytest.mark.parametrize("transport", ["serial", "can"])
def test_identity_stream_and_counter_continuity(sim_factory, transport):
    sim = sim_factory(can_channel=f"t-{transport}-{time.monotonic_ns()}")
    with compass(sim, transport) as c:
        ident = c.identify()
        assert ident.serial == sim.unit.serial and ident.model == "SIM-EC360"
        c.start_stream(200)
        blocks = read_samples(c, 800)
        c.stop_stream()
        counter = np.concatenate([b.counter for b in blocks])
        assert counter[0] == 0 and np.all(np.diff(counter) == 1) and len(counter) > 700
        assert c.stats()["counter_gaps"] == 0
        mag = np.concatenate([b.mag for b in blocks])
        assert 20 < np.linalg.norm(mag, axis=1).mean() < 90     # raw field, hard iron included


@pytest.mark.parametrize("transport", ["serial", "can"])
def test_write_read_back_commit_survives_reset(sim_factory, transport):
    sim = sim_factory(can_channel=f"w-{transport}-{time.monotonic_ns()}")
    with compass(sim, transport) as c:
        assert c.param_info().source == "factory"
        blk = dynamic_block()
        crc = c.write_params(blk)                        # several chunks, read back byte for byte
        assert c.param_info().source == "written, not committed"
        back = c.read_params()
        assert back.p == 2 and back.q == 1 and np.allclose(back.c, [1, -2, 3])
        c.commit(crc)
        c.reset()
        wait_until(unit_booted(sim), "the unit to boot")
        info = c.param_info()
        assert info.source == "committed" and info.crc32 == crc
        c.write_params(static_inverse(sim.unit))         # not committed: lost at the next reset
        c.reset()
        wait_until(unit_booted(sim), "the unit to boot")
        assert c.param_info().crc32 == crc
        c.factory_restore()
        assert c.param_info().source == "factory"


def test_unit_applies_the_written_calibration(sim_factory):
    sim = sim_factory()
    with compass(sim) as c:
        truth = sim.attitude([sim.clock.now()])[0][0]
        raw_err = abs(((c.read_angles()[0] - truth + 180) % 360) - 180)
        c.commit(c.write_params(static_inverse(sim.unit)))

        def mean_error(h_true, n=10):
            # one reading has 0.11 deg of noise (0.04 uT at H = 20.7 uT): average a few
            errs = []
            for _ in range(n):
                errs.append(((c.read_angles()[0] - h_true + 180) % 360) - 180)
                wait_until(fixture_s_later(sim, 0.02), "the next samples")     # independent noise
            return abs(float(np.mean(errs)))

        assert raw_err > 2.0                              # factory (identity) calibration is far off
        assert mean_error(truth) < 0.15

        async def tilt():
            async with Axes(sim) as ax:
                await ax["pitch"].move_absolute(30.0, 30.0)
                await ax["roll"].move_absolute(-20.0, 30.0)
                await ax["pitch"].wait_in_position(10, target_deg=30.0)
                await ax["roll"].wait_in_position(10, target_deg=-20.0)
        run(tilt())
        wait_until(fixture_s_later(sim, 0.5), "the stage to settle")
        h_true, p_true, r_true = (x[0] for x in sim.attitude([sim.clock.now()]))
        assert mean_error(h_true) < 0.15                  # the firmware's own levelling agrees
        h, p, r = c.read_angles()
        assert p == pytest.approx(p_true, abs=0.1) and r == pytest.approx(r_true, abs=0.1)


def test_reset_during_write_is_named_and_keeps_the_old_parameters(sim_factory):
    """The chunk the unit reset on gets no reply; sent again (a chunk is safe to repeat), it reaches a
    unit that rebooted with no transfer open, which says so."""
    sim = sim_factory()
    with compass(sim) as c:
        before = c.param_info()
        sim.inject(FaultSpec("reset_during_write", "compass"))
        with pytest.raises(DeviceIOError, match="parameter data"):
            c.write_params(dynamic_block())
        wait_until(unit_booted(sim), "the unit to boot")
        assert c.param_info() == before
        assert sim.firmware.resets == 1


def test_bad_crc_stream_mode_and_bad_rate_are_refused(sim_factory):
    sim = sim_factory()
    with compass(sim) as c:
        data = dynamic_block().encode()
        t = c.t
        eol_commands.check_status(
            eol_commands.PARAM_BEGIN,
            t.request(eol_commands.PARAM_BEGIN, struct.pack(">HI", len(data), 0xDEADBEEF)),
        )
        for off in range(0, len(data), eol_commands.CHUNK):
            t.request(eol_commands.PARAM_DATA, struct.pack(">H", off) + data[off:off + eol_commands.CHUNK])
        with pytest.raises(eol_commands.CompassCommandError, match="CRC mismatch"):
            eol_commands.check_status(eol_commands.PARAM_END, t.request(eol_commands.PARAM_END))
        with pytest.raises(DeviceIOError, match="unsupported rate"):
            c.start_stream(123)
        c.start_stream(100)
        with pytest.raises(DeviceIOError, match="stop the stream first"):
            c.write_params(dynamic_block())
        c.stop_stream()
        with pytest.raises(DeviceIOError, match="CRC mismatch"):
            c.commit(0x12345678)
        assert c.param_info().source == "factory"


def test_corrupted_and_dropped_frames_never_reach_the_station(sim_factory):
    sim = sim_factory()
    sim.inject(FaultSpec("corrupt", "compass", 0.03))
    sim.inject(FaultSpec("drop", "compass", 0.03))
    with compass(sim) as c:
        c.start_stream(100)
        got = read_samples(c, 500)
        c.stop_stream()
        counter = np.concatenate([b.counter for b in got])
        assert np.all(np.diff(counter) >= 1)
        st = c.stats()
        assert st["lost_samples"] > 0
        assert st["lost_samples"] == pytest.approx(sim.compass_link.corrupted + sim.compass_link.dropped, abs=1)
        assert st["bad_checksum"] + st["bad_length"] + st["malformed"] > 0


def test_disconnect_is_a_device_error(sim_factory):
    sim = sim_factory()
    with compass(sim) as c:
        c.identify()
        sim.inject(FaultSpec("disconnect", "compass"))          # applied before inject returns
        with pytest.raises(DeviceIOError, match=f"compass on {sim.endpoints['compass']['serial']['port']}"):
            c.identify()
