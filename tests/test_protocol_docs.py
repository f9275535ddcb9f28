"""The worked examples in docs/protocols.md decode with the project's codecs."""

import re
from pathlib import Path

import pytest

from compass_eol.fixture.protocol import compass_can
from compass_eol.fixture.protocol import eol_commands
from compass_eol.fixture.protocol import compass_frame
from compass_eol.fixture.protocol import vectornav

DOC = (Path(__file__).resolve().parents[1] / "docs" / "protocols.md").read_text()


def _section(n):
    return DOC[DOC.index(f"\n## {n}."):DOC.index(f"\n## {n + 1}.")]


def _hex_spans(prefix, text=DOC):
    return [bytes.fromhex(m) for m in re.findall(rf"`({prefix}(?: [0-9A-F]{{2}})+)`", text)]


def _crc_modbus(b):
    c = 0xFFFF
    for x in b:
        c ^= x
        for _ in range(8):
            c = (c >> 1) ^ 0xA001 if c & 1 else c >> 1
    return c


def test_every_compass_frame_checks_and_every_command_has_one():
    frames = _hex_spans("68", _section(2))
    assert len(frames) >= 18
    parser = compass_frame.FrameParser(eol_commands.HOST_TO_UNIT | eol_commands.UNIT_TO_HOST | {0x84})
    got = [f for fr in frames for f in parser.feed(fr)]
    assert len(got) == len(frames) and parser.stats.dropped_bytes == 0
    assert set(eol_commands.COMMANDS) <= {f.cmd for f in got}
    sample = next(f for f in got if f.cmd == eol_commands.SAMPLE)
    assert eol_commands.Sample.decode(sample.data).counter == 1234


@pytest.mark.parametrize("device", ["01", "02"])
def test_every_modbus_rtu_frame_has_a_good_crc(device):
    frames = _hex_spans(device, _section(1))
    assert frames
    for fr in frames:
        assert _crc_modbus(fr[:-2]) == int.from_bytes(fr[-2:], "little"), fr.hex(" ")


def test_vectornav_examples_check():
    sentences = re.findall(r"`(\$VN[^`]*\*[0-9A-F]{2,4})`", DOC)
    assert len(sentences) >= 10
    p = vectornav.SentenceParser()
    got = p.feed("".join(s + "\r\n" for s in sentences).encode())
    assert len(got) == len(sentences) and p.stats.bad_checksum == 0


def test_can_examples_decode():
    segs = [bytes.fromhex(s) for s in re.findall(r"`((?:[0-9A-F]{2} ){7}[0-9A-F]{2})`", _section(3))]
    r = compass_can.Reassembler("EOL_REQ")
    assert r.feed(segs[0]) == (eol_commands.STREAM_START, bytes([0, 100]))
    assert r.feed(segs[1]) is None and r.feed(segs[2])[0] == eol_commands.PARAM_BEGIN
    a = compass_can.SampleAssembler()
    for name, payload in zip(("EOL_MAG", "EOL_ACC", "EOL_HPR"), segs[3:6], strict=False):
        s = a.feed(name, payload)
    assert s.counter == 1234 and s.heading == pytest.approx(123.45)


def _kinds_of(table_text):
    """(kind, target) of each row of a fault table (markdown), in order."""
    rows = [ln.split("|")[1:3] for ln in table_text.splitlines() if ln.startswith("| ") and "---" not in ln]
    return [(k.strip(), t.strip()) for k, t in rows if k.strip() != "kind"]


def test_the_fault_table_is_row_for_row_the_simulators():
    """docs/protocols.md's fault table and sim/faults.py's docstring list the same kinds, targets, order,
    and every kind the simulator parses."""
    from compass_eol.sim import faults
    doc = DOC[DOC.index("| kind | target | value | effect |"):DOC.index("Example: `--fault")]
    code = faults.__doc__[faults.__doc__.index("| kind |"):faults.__doc__.index("``@time``")]
    assert _kinds_of(doc) == _kinds_of(code)
    assert sorted(k for k, _ in _kinds_of(doc)) == sorted(faults.KINDS)
