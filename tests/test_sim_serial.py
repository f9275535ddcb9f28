"""The simulated serial lines behave like a UART without flow control: what nobody reads is lost."""

import serial

import pytest

from compass_eol.fixture.protocol import vectornav

from .helpers import Axes, fixture_s_later, run, wait_until

pytestmark = pytest.mark.sim


def _first_ymr(port) -> tuple[float, float, float]:
    parser = vectornav.SentenceParser()
    got = []
    wait_until(lambda: got.extend(s for s in parser.feed(port.read(256)) if s.type == "YMR") or got,
               "a VNYMR sentence")
    return got[0].floats()[:3]


def test_a_reader_away_for_a_minute_gets_fresh_samples_after_flushing(sim_factory):
    sim = sim_factory(time_scale=20.0)
    with serial.Serial(sim.endpoints["reference"]["port"], 115200, timeout=0.1) as port:
        port.write(vectornav.encode("VNWRG,07,100"))        # the station's stream: VNYMR at 100 Hz, then nobody reads
        port.write(vectornav.encode("VNWRG,06,14"))

        async def tilt():
            async with Axes(sim) as ax:
                await ax["pitch"].move_absolute(30.0, 30.0)
                await ax["pitch"].wait_in_position(30, target_deg=30.0)
        run(tilt())
        wait_until(fixture_s_later(sim, 60.0), "a minute of unread output")
        assert sim.ref_link.pty.overflow_bytes > 0  # the line dropped what did not fit
        port.reset_input_buffer()
        yaw, pitch, roll = _first_ymr(port)
        assert abs(pitch - 30.0) < 0.5, pitch       # recent, not the level stage of a minute ago


def test_the_reference_reports_the_turn_rate_it_feels(sim_factory):
    import math

    from .helpers import reference
    sim = sim_factory(watchdog_s=60.0)             # nobody polls the turning table here: keep its watchdog calm

    async def turn():
        async with Axes(sim) as ax:
            await ax["azimuth"].rotate(30.0)
    run(turn())
    wait_until(fixture_s_later(sim, 1.0), "the turntable at speed")
    with reference(sim) as ref:
        fields = ref.read_register(27)              # yaw pitch roll, mag xyz, accel xyz, gyro xyz
        assert len(fields) == 12
        gyro = [float(x) for x in fields[9:]]
        assert abs(gyro[2] - math.radians(30.0)) < 0.01 and abs(gyro[0]) < 0.01 and abs(gyro[1]) < 0.01
        acc = [float(x) for x in fields[6:9]]
        assert abs(acc[2] + 9.8) < 0.1             # level: gravity along -z (specific force up)
