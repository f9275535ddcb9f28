"""The ACME S1 plugin's own tests: its sentences, and its twin answering them (no simulated fixture needed)."""

from __future__ import annotations

import numpy as np

from acme_compass import protocol
from acme_compass.twin import AcmeTwin
from compass_eol.sim.kinematics import orientation
from compass_eol.sim.sensor import UnitSensor
from compass_eol.sim.unit import make_unit


def _twin() -> AcmeTwin:
    level = lambda t: orientation(np.zeros_like(t), np.zeros_like(t), np.zeros_like(t))   # noqa: E731
    return AcmeTwin(UnitSensor(make_unit("good", 1), level, 50.0, 60.0, np.random.default_rng(1), 0.0), 0.0)


def _ask(twin: AcmeTwin, *fields, now: float = 1.0) -> list[protocol.Sentence]:
    out = twin.receive(protocol.encode(protocol.QUERY, *fields), now)
    return [protocol.parse(b) for b in out]


def test_a_sentence_carries_its_checksum_and_a_wrong_one_is_dropped():
    raw = protocol.encode(protocol.QUERY, "ID")
    assert raw == b"$PACMQ,ID*" + protocol.checksum("PACMQ,ID").encode() + b"\r\n"
    parser = protocol.SentenceParser()
    assert [s.fields for s in parser.feed(raw[:5])] == [] and [s.fields for s in parser.feed(raw[5:])] == [
        ("PACMQ", "ID")]
    assert parser.feed(raw.replace(b"ID", b"IE")) == [] and parser.bad == 1


def test_the_twin_holds_a_written_block_as_text_and_stores_it_when_its_flash_write_is_done():
    twin = _twin()
    assert _ask(twin, "ID")[0].fields[2:4] == ("OK", twin.unit.serial)
    values = [protocol.number(x) for x in np.arange(24) / 7.0]
    (wrote,) = _ask(twin, "WRITE", *values)
    assert wrote.fields[2:] == ("OK", "2")
    assert _ask(twin, "READ")[0].fields[3:] == ("2", *values)
    assert _ask(twin, "SAVE", 2, now=1.0) == [] and _ask(twin, "INFO")[0].fields[3:] == ("2", "W", "24", "1")
    (done,) = [protocol.parse(b) for b in twin.tick(1.0 + twin.commit_s)]
    assert done.fields == ("PACMR", "SAVE", "OK") and twin.nv_source == "committed"
    assert _ask(twin, "SAVE", 1, now=2.0)[0].fields[2:] == ("ERR", "VERSION")


def test_the_twin_streams_sentences_numbered_by_the_units_counter():
    twin = _twin()
    assert _ask(twin, "START", 100, now=0.0)[0].fields[2] == "OK"
    lines = [protocol.parse(b) for b in twin.tick(0.5)]
    assert len(lines) == 50 and [int(s.fields[1]) for s in lines] == list(range(50))
    assert all(s.kind == protocol.SAMPLE and len(s.fields) == 11 for s in lines)
