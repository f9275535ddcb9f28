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
    """What nobody reads is lost, and a reader that never took anything is away: the fixture does not hold its
    clock for it (the terminal's own buffer filling is no sign of a reader)."""
    sim = sim_factory(time_scale=40.0)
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
        assert sim.ref_link.pty.lost_by_reader == 0  # nobody's: no reader had taken anything
        assert sim.clock.status()["held_s"] == 0
        assert sim.reference.unbuilt > 0             # what nobody would receive is not built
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


def _slow_reader(port, got: bytearray, stop, per_read: int, pause_s: float):
    """A reader that takes every byte it is sent, a little at a time: a station on a loaded host."""
    import time
    while not stop.is_set():
        got += port.read(per_read)
        time.sleep(pause_s)


#: (time scale, bytes per read, pause between reads s, fixture s): at 40x the reference sends 500 KB/s of wall
#: time and the reader takes about 200 KB/s; at 1x the line sends 12.5 kB/s and the reader takes about 5 kB/s.
SLOW_READERS = [(40.0, 4096, 0.02, 120.0), (1.0, 256, 0.05, 6.0)]


@pytest.mark.parametrize("time_scale,per_read,pause_s,span_s", SLOW_READERS)
@pytest.mark.slow
def test_a_reader_that_keeps_reading_but_falls_behind_is_held_for_only_at_a_fast_clock(
        sim_factory, time_scale, per_read, pause_s, span_s):
    """At 40x the reference's sentences come forty times faster than on a line: a reader that keeps taking
    them but falls behind is waited for (the fixture holds its clock: a slip, reported) instead of losing
    output a real line would have delivered. At 1x nothing holds: a reader too slow for the line is on its own."""
    import threading
    import time
    sim = sim_factory(time_scale=time_scale)
    got, stop = bytearray(), threading.Event()
    # opened as the station's drivers open it (pyserial's exclusive lock): a reader the host starves for a
    # moment is still there
    with serial.Serial(sim.endpoints["reference"]["port"], 115200, timeout=0.01, exclusive=True) as port:
        port.write(vectornav.encode("VNWRG,07,100"))        # VNYMR at 100 Hz
        port.write(vectornav.encode("VNWRG,06,14"))
        reader = threading.Thread(target=_slow_reader, args=(port, got, stop, per_read, pause_s))
        reader.start()
        later, behind = fixture_s_later(sim, span_s), []

        def done() -> bool:             # whether the port was ever behind, seen while the reader reads
            behind.append(sim.ref_link.pty.behind(time.monotonic()))
            return later()
        try:
            wait_until(done, f"{span_s:g} s of fixture time")
        finally:
            stop.set()
            reader.join()
    held = sim.clock.status()["held_s"]
    if time_scale > 1:
        assert held > 0 and sim.ref_link.pty.overflow_bytes == 0, (held, sim.ref_link.pty.overflow_bytes)
        assert len(got) > 100_000
    else:
        assert held == 0 and any(behind)


def test_a_station_whose_process_stood_still_for_seconds_loses_nothing_and_a_closed_port_holds_nothing(
        sim_factory):
    """A station's driver holds its port open with a lock (pyserial's exclusive open). When its process is not
    run for seconds (a loaded host, a long garbage collection), it is not away: at 40x the fixture holds its
    clock for it, so nothing a line at 1x would have kept is lost. Once the port is closed nothing holds."""
    import time
    sim = sim_factory(time_scale=40.0)
    pty = sim.ref_link.pty
    with serial.Serial(sim.endpoints["reference"]["port"], 115200, timeout=0.01, exclusive=True) as port:
        port.write(vectornav.encode("VNWRG,07,100"))        # VNYMR at 100 Hz: 500 KB a wall second at 40x
        port.write(vectornav.encode("VNWRG,06,14"))
        wait_until(lambda: port.read(65536) and pty.taken_at, "the reader taking the stream")
        time.sleep(2.5)                                     # the station's process stands still
        assert pty.behind(time.monotonic())                 # silent for 2.5 s, but still holding the port
        wait_until(lambda: (port.read(1 << 20), not pty.behind(time.monotonic()))[1], "the reader caught up")
    assert pty.overflow_bytes == 0 and sim.clock.status()["held_s"] > 1.0
    wait_until(lambda: len(pty._backlog) > pty.limit // 4, "output piling up for nobody")
    time.sleep(0.6)                                         # longer than a reader may be silent and not away
    assert not pty.behind(time.monotonic())


def test_a_hung_station_is_not_held_for_and_the_simulator_says_what_its_port_dropped(
        sim_factory, monkeypatch, caplog):
    """A reader that holds its port but takes nothing for longer than a stalled process would is hung: the
    clock runs on, and what its port drops is said (a short run is then the host's, not the device's)."""
    import logging
    import time

    from compass_eol.sim import pty as sim_pty
    monkeypatch.setattr(sim_pty, "STALLED_READER_S", 1.0)
    sim = sim_factory(time_scale=40.0)
    pty = sim.ref_link.pty
    with caplog.at_level(logging.WARNING), \
            serial.Serial(sim.endpoints["reference"]["port"], 115200, timeout=0.01, exclusive=True) as port:
        port.write(vectornav.encode("VNWRG,07,100"))
        port.write(vectornav.encode("VNWRG,06,14"))
        wait_until(lambda: port.read(65536) and pty.taken_at, "the reader taking the stream")
        wait_until(lambda: pty.lost_by_reader > 0, "the port dropping what its hung reader does not take")
        wait_until(lambda: "its reference port dropped" in caplog.text, "the simulator saying so")
        assert time.monotonic() - pty.taken_at > 1.0
        assert sim.reference.unbuilt == 0            # a port held open is written to, whoever reads it
