"""A partial frame followed by silence is dropped by time: a stray byte never swallows the next frame."""

import time

import numpy as np
import pytest
import serial

from compass_eol.fixture.protocol import eol_commands
from compass_eol.fixture.protocol import compass_frame
from compass_eol.fixture.protocol import vectornav

IDENT = compass_frame.encode(0x00, eol_commands.IDENTITY)


def test_a_stray_header_byte_is_dropped_after_the_gap():
    p = compass_frame.FrameParser(eol_commands.HOST_TO_UNIT, gap_s=0.05)
    assert p.feed(b"\x68", now=0.0) == []
    assert p.feed(b"", now=0.1) == []               # the reader's poll finds the line silent
    got = p.feed(IDENT, now=0.2)                    # the stray byte took IDENT's 0x68 as LEN before
    assert [f.cmd for f in got] == [eol_commands.IDENTITY] and p.stats.timed_out == 1


def test_a_frame_split_by_a_pause_is_dropped_and_the_next_one_parsed():
    p = compass_frame.FrameParser(eol_commands.HOST_TO_UNIT, gap_s=0.05)
    frame = compass_frame.encode(0x00, eol_commands.STREAM_START, b"\x00\x64")
    assert p.feed(frame[:3], now=0.0) == [] and p.feed(b"", now=0.3) == []
    assert p.feed(frame[3:], now=0.5) == []         # the tail alone is garbage
    assert [f.cmd for f in p.feed(IDENT, now=0.51)] == [eol_commands.IDENTITY]


def test_a_poll_without_bytes_drops_a_stale_partial_frame():
    p = compass_frame.FrameParser(eol_commands.HOST_TO_UNIT, gap_s=0.05)
    p.feed(IDENT[:4], now=0.0)
    p.feed(b"", now=0.01)
    assert p.stats.timed_out == 0                   # within the gap: still waiting
    p.feed(b"", now=0.1)
    assert p.stats.timed_out >= 1 and [f.cmd for f in p.feed(IDENT, now=0.11)] == [eol_commands.IDENTITY]


def test_a_sentence_cut_by_silence_is_not_joined_to_what_comes_next():
    p = vectornav.SentenceParser(gap_s=0.05)
    assert p.feed(b"$VNRRG,01,VN-1", now=0.0) == [] and p.feed(b"", now=0.1) == []    # a silent poll
    assert p.feed(b"00T*XX\r\n", now=0.3) == []     # joined, it would pass as a reply (XX: no checksum)
    assert p.stats.timed_out == 1
    assert [s.type for s in p.feed(vectornav.encode("VNRRG,01,VN-100T"), now=0.31)] == ["RRG"]


def test_a_reader_that_ran_late_keeps_the_frame_and_the_sentence_it_finds_waiting():
    """A gap between two reads is the reader's (a busy host did not run its thread), not the line's: the rest
    of the frame or sentence waited in the port, and joining it is right. Silence is what a poll finds."""
    p = compass_frame.FrameParser(eol_commands.HOST_TO_UNIT, gap_s=0.05)
    assert p.feed(IDENT[:3], now=0.0) == []
    assert [f.cmd for f in p.feed(IDENT[3:], now=0.3)] == [eol_commands.IDENTITY] and p.stats.timed_out == 0
    s = vectornav.SentenceParser(gap_s=0.05)
    whole = vectornav.encode("VNRRG,01,VN-100T")
    assert s.feed(whole[:9], now=0.0) == []
    assert [x.type for x in s.feed(whole[9:], now=0.3)] == ["RRG"] and s.stats.timed_out == 0


def _open(sim):
    return serial.Serial(sim.endpoints["compass"]["serial"]["port"], 115200, timeout=1.0)


def _reply(port, n=64):
    parser = compass_frame.FrameParser(eol_commands.UNIT_TO_HOST)
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        got = parser.feed(port.read(n))
        if got:
            return got
    return []


@pytest.mark.sim
def test_the_simulated_unit_drops_a_stray_byte_as_a_real_one_does(sim_factory):
    sim = sim_factory()
    with _open(sim) as port:
        port.write(b"\x68")
        time.sleep(0.15)                            # a pause on the line, longer than the gap
        port.write(IDENT)
        assert [f.cmd for f in _reply(port)] == [eol_commands.IDENTITY | 0x80]


@pytest.mark.sim
def test_the_simulated_unit_ignores_a_frame_split_by_a_long_pause(sim_factory):
    sim = sim_factory()
    frame = IDENT
    with _open(sim) as port:
        port.write(frame[:2])
        time.sleep(0.5)
        port.write(frame[2:])
        port.timeout = 0.3
        assert port.read(64) == b""                 # neither half is a frame: no reply
        port.timeout = 1.0
        port.write(frame)
        assert [f.cmd for f in _reply(port)] == [eol_commands.IDENTITY | 0x80]


# -- a reply lost on the line is asked for again (idempotent requests only) ------------------

def _peer(port, request: bytes, reply: bytes, ignore: int):
    """A scripted device on the far end of a real pty: it ignores ``request`` ``ignore`` times, then answers."""
    import threading
    import time
    seen = []

    def serve():
        buf = b""
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and len(seen) <= ignore:
            buf += port.read()
            while request in buf:
                buf = buf[buf.index(request) + len(request):]
                seen.append(time.monotonic())
                if len(seen) > ignore:
                    port.write(reply)
            time.sleep(0.005)
    t = threading.Thread(target=serve, daemon=True)
    t.start()
    return seen, t


@pytest.mark.parametrize("ignore, answered", [(2, True), (3, False)])
@pytest.mark.slow
def test_a_register_read_whose_reply_is_lost_is_sent_again(ignore, answered):
    from compass_eol.fixture.config import ReferenceConfig, SerialConfig
    from compass_eol.fixture.errors import DeviceTimeoutError
    from compass_eol.fixture.protocol import vectornav
    from compass_eol.fixture.reference import VectorNavReference
    from compass_eol.sim.pty import PtyPort
    port = PtyPort("vn")
    ref = VectorNavReference(ReferenceConfig(SerialConfig(port.path, timeout_s=0.2)))
    seen, t = _peer(port, vectornav.encode("VNRRG,01"), vectornav.encode("VNRRG,01,VN-100T"), ignore)
    with ref:
        if answered:
            assert ref.read_register(1) == ("VN-100T",) and ref.retries == ignore
        else:
            with pytest.raises(DeviceTimeoutError, match=r"no reply to \$VNRRG,01 within 0.2 s \(3 attempts\)"):
                ref.read_register(1)
    t.join(5)
    port.close()
    assert len(seen) == min(ignore + 1, 3)


@pytest.mark.parametrize("cmd, sent", [(eol_commands.PARAM_INFO, 2), (eol_commands.COMMIT, 1)])
@pytest.mark.slow
def test_only_requests_that_are_safe_to_repeat_are_repeated(cmd, sent):
    from compass_eol.fixture.config import SerialConfig
    from compass_eol.fixture.errors import DeviceTimeoutError
    from compass_eol.fixture.compass.serial import SerialCompassTransport as SerialCompass
    from compass_eol.sim.pty import PtyPort
    port = PtyPort("unit")
    t = SerialCompass(SerialConfig(port.path, timeout_s=0.2))
    request = compass_frame.encode(0x00, cmd, b"")
    seen, th = _peer(port, request, compass_frame.encode(0x00, cmd | 0x80, b"\x00"), ignore=1)
    t.open()
    try:
        if sent == 2:
            assert t.request(cmd) == b"\x00" and t.retries == 1
        else:
            with pytest.raises(DeviceTimeoutError, match="no reply to commit"):
                t.request(cmd)
    finally:
        t.close()
        th.join(5)
        port.close()
    assert len(seen) == sent


def _misframed_sample():
    """Sample frames A, B, C, D where B lost a data byte so that C's header reads as B's checksum: an
    8-bit checksum passes that (one damaged frame in 256 does)."""
    frames = [
        compass_frame.encode(
            0x00,
            eol_commands.SAMPLE,
            eol_commands.Sample(k, (20.0, 5.0, 40.0), (0.0, 0.0, -9.8), 10.0, 0.0, 0.0).encode(),
        )
        for k in range(4)
    ]
    b = frames[1]
    for i in range(4, len(b) - 1):                # drop data byte i, change the heading until it passes
        for h in np.arange(0.0, 360.0, 0.01):
            b = compass_frame.encode(
                0x00,
                eol_commands.SAMPLE,
                eol_commands.Sample(1, (20.0, 5.0, 40.0), (0.0, 0.0, -9.8), float(h), 0.0, 0.0).encode(),
            )
            cut = b[:i] + b[i + 1:]                # a byte lost: the parser takes C's header as B's checksum
            if compass_frame.checksum(cut[1:]) == compass_frame.HEADER:
                return frames[0] + cut + frames[2] + frames[3]
    raise AssertionError("no such frame")


def test_a_sample_framed_wrong_that_passes_its_checksum_is_not_taken():
    stream = _misframed_sample()
    plain = compass_frame.FrameParser(eol_commands.UNIT_TO_HOST, gap_s=0.05).feed(stream, 0.0)
    counters = [eol_commands.Sample.decode(f.data).counter for f in plain]
    assert len(counters) == 3 and counters[0] == 0 and counters[2] == 3 and counters[1] not in (1, 2), counters
    # ... the garbage one got in (its bytes shifted by one), and C was lost
    p = compass_frame.FrameParser(
        eol_commands.UNIT_TO_HOST, gap_s=0.05, confirm=frozenset({eol_commands.SAMPLE})
    )
    got = p.feed(stream, 0.0) + p.feed(b"", 1.0)  # the last one is taken once the line is quiet
    assert [eol_commands.Sample.decode(f.data).counter for f in got] == [
        0,
        2,
        3,
    ] and p.stats.unconfirmed == 1  # C kept


def test_the_station_holds_streamed_samples_to_that_check():
    from compass_eol.fixture.compass.serial import SerialCompassTransport
    from compass_eol.fixture.config import SerialConfig
    assert eol_commands.SAMPLE in SerialCompassTransport(SerialConfig("/dev/null")).parser.confirm
