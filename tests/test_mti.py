"""The second reference family: an Xsens MTi on Xbus (fixture/mti.py), its codec, and a station calibrated against
its twin as against the VN-100 (docs/protocols.md, "Xsens MTi (Xbus)")."""

from __future__ import annotations

import json
import struct

import pytest

from compass_eol.fixture.protocol import xbus

from .helpers import ROOT, cli, edited

SIM = ROOT / "compass_eol" / "stations" / "sim.toml"


def test_a_message_is_framed_and_checked_as_xbus_frames_it():
    assert xbus.encode(xbus.GO_TO_CONFIG) == bytes.fromhex("FAFF3000D1")      # the well-known GoToConfig
    assert xbus.encode(xbus.REQ_DID) == bytes.fromhex("FAFF000001")
    long = bytes(range(256)) * 2
    framed = xbus.encode(xbus.MTDATA2, long)
    assert framed[3] == 0xFF and struct.unpack(">H", framed[4:6])[0] == len(long)     # the extended length
    parser = xbus.MessageParser()
    damaged = bytearray(xbus.encode(xbus.REQ_FW_REV, b"\x01\x02\x03"))
    damaged[5] ^= 0x40
    got = parser.feed(b"\x00\x13" + bytes(damaged) + framed[:10])
    assert got == [] and parser.stats.bad_checksum == 1
    got = parser.feed(framed[10:] + xbus.encode(xbus.REQ_DID + 1, b"\x03\x70\x0a\x5c"))
    assert [(m.mid, len(m.data)) for m in got] == [(xbus.MTDATA2, len(long)), (xbus.REQ_DID + 1, 4)]


#: Xsens's own worked example of the low-level protocol (an MTi-G-710's session, as published in its online
#: documentation): bytes nobody on this project wrote.
XSENS_SET_OUTPUT = bytes.fromhex("FA FF C0 28 10 20 FF FF 10 60 FF FF 20 10 00 64 40 20 01 90 80 20 01 90 C0 20 00 64"
                                 " E0 20 FF FF 50 42 00 64 50 22 00 64 D0 12 00 64 73")
XSENS_MTDATA2 = bytes.fromhex("FA FF 36 31 10 20 02 DF C5 10 60 04 00 45 9D A0 40 20 0C BE DC 9A FA 3F 54 9F 37 41"
                              " 1C BB 70 80 20 0C BB AA 5C 80 3B 8C 55 01 BB 81 33 00 E0 20 04 00 00 00 81 45")


def test_xsens_own_example_session_is_framed_and_read_back_byte_for_byte():
    assert xbus.encode(xbus.GO_TO_MEASUREMENT) == bytes.fromhex("FAFF1000F1")
    items = [(0x1020, 0xFFFF), (0x1060, 0xFFFF), (0x2010, 100), (0x4020, 400), (0x8020, 400), (0xC020, 100),
             (0xE020, 0xFFFF), (0x5042, 100), (0x5022, 100), (0xD012, 100)]
    assert xbus.encode(xbus.SET_OUTPUT_CONFIGURATION, xbus.output_configuration(items)) == XSENS_SET_OUTPUT
    (msg,) = xbus.MessageParser().feed(XSENS_MTDATA2)
    p = xbus.packets(msg.data)
    assert msg.mid == xbus.MTDATA2 and sorted(p) == [0x1020, 0x1060, 0x4020, 0x8020, 0xE020]
    assert struct.unpack(">H", p[0x1020]) == (57285,) and len(p[0x4020]) == 12


def test_mtdata2_packets_come_apart_by_their_data_identifiers():
    data = xbus.mtdata2([(xbus.PACKET_COUNTER, struct.pack(">H", 7)),
                         (xbus.EULER_NED, struct.pack(">3f", 1.0, -2.0, 181.5))])
    p = xbus.packets(data)
    assert struct.unpack(">H", p[xbus.PACKET_COUNTER]) == (7,) and struct.unpack(">3f", p[xbus.EULER_NED])[2] == 181.5
    with pytest.raises(ValueError, match="runs past the message"):
        xbus.packets(data[:-1])


@pytest.mark.sim
def test_a_station_switched_to_the_mti_by_one_key_calibrates_as_with_the_vn100(tmp_path):
    station = edited(tmp_path, SIM, "mti.toml", **{"[reference]\n": '[reference]\nfamily = "mti"\n'})
    doctor = cli("doctor", "--station", station, cwd=tmp_path)
    assert doctor.returncode == 0, doctor.stdout + doctor.stderr
    assert "reference (Xsens MTi) on " in doctor.stdout and "MTi-630-SIM serial 03700A5C" in doctor.stdout
    sync = next(ln for ln in doctor.stdout.splitlines() if "SYNC IN" in ln)
    count = int(sync.split("SyncIn count at ")[1].split()[0])
    assert count > 0 and f"for {count} compass samples" in sync, sync          # one packet per SYNC OUT edge
    r = cli("run", "--station", station, "--recipe", "quick", "--time-scale", 40, "--data-dir", tmp_path / "d")
    assert r.returncode == 0, r.stdout + r.stderr
    (record,) = (tmp_path / "d").glob("*/*/record.json")
    doc = json.loads(record.read_text())
    ref = doc["fixture"]["reference"]
    assert ref["plugin"]["name"] == "mti" and ref["model"] == "MTi-630-SIM" and ref["serial"] == "03700A5C"
    assert doc["alignment"]["sync_counts"] > 0, doc["alignment"]


def test_a_module_that_resets_mid_stream_is_an_error_not_samples_off_their_edges():
    """An MTi that comes up again (WakeUp) has left SendLatest: its packets no longer follow SYNC IN, so the
    driver says so instead of numbering them as if they did."""
    from compass_eol.fixture.config import ReferenceConfig, SerialConfig
    from compass_eol.fixture.errors import DeviceIOError
    from compass_eol.fixture.mti import XsensReference
    ref = XsensReference(ReferenceConfig(SerialConfig("/dev/null-not-opened"), family="mti"))
    ref._synced = True
    ref._on_bytes(xbus.encode(xbus.WAKEUP))
    with pytest.raises(DeviceIOError, match=r"reset itself mid-stream \(it sent WakeUp\)"):
        ref.read_samples(0.0)


def test_two_devices_named_on_one_serial_port_are_refused_naming_both_keys(tmp_path):
    from compass_eol.stations.config import ConfigError, load_station
    station = edited(tmp_path, SIM, "dup.toml", **{'[reference]\nport = "sim"': '[reference]\nport = "/dev/ttyUSB3"',
                                                  '[compass.serial]\nport = "sim"':
                                                  '[compass.serial]\nport = "/dev/ttyUSB3"'})
    with pytest.raises(ConfigError, match=r"compass.serial.port: /dev/ttyUSB3 is also reference.port"):
        load_station(station)


@pytest.mark.sim
@pytest.mark.parametrize("family", ["vn100", "mti"])
def test_the_reference_kit_fails_a_twin_whose_sync_count_jumps(family):
    p = cli("conformance", "--reference", family, "--sim", "--time-scale", "3", "--fault", "sync_jump:reference:50@1.5")
    assert p.returncode == 1, p.stdout + p.stderr
    bad = [ln for ln in p.stdout.splitlines() if ln.startswith("FAIL ")]
    assert len(bad) == 1 and bad[0].startswith("FAIL SyncIn count, every edge: counts "), p.stdout
