"""Register profiles: the shipped maps, their codec, and the published example frames."""

import pytest

from compass_eol.fixture.config import AxisConfig, LineConfig
from compass_eol.fixture.modbus.axis import ModbusAxis, ModbusLine
from compass_eol.fixture.modbus.profile import Mechanics, ProfileError, load_profile, parse_profile


def _axis(profile, mech, **kw):
    return ModbusAxis(AxisConfig("azimuth", "l", profile, 1, mech, **kw), ModbusLine(LineConfig("l", "tcp")))


def test_oriental_move_block_is_the_published_frame():
    # protocols.md 1a: absolute move to 9000 steps at 2000 Hz, rate 1,500,000, current 100 %, trigger 1.
    ax = _axis("oriental_az", Mechanics(100.0), max_speed_dps=90)
    addr, regs = ax.move_block("absolute", 90.0, 20.0, 15000.0)
    assert addr == 0x58
    assert bytes(b for r in regs for b in r.to_bytes(2, "big")).hex() == (
        "00000000" "00000001" "00002328" "000007d0" "0016e360" "0016e360" "000003e8" "00000001")


def test_leadshine_move_block_is_the_published_frame():
    # protocols.md 1b: PR0 absolute, 10000 pulses, 200 rpm, accel/decel 100, dwell 0, trigger 0x10.
    mech = Mechanics(100000 / 360, 10000)
    ax = _axis("leadshine_pr", mech, max_speed_dps=200)
    accel = mech.from_unit("ms/krpm", 100)
    addr, regs = ax.move_block("absolute", 36.0, 120.0, accel)
    assert addr == 0x6200
    assert [f"{r:04X}" for r in regs] == ["0001", "0000", "2710", "00C8", "0064", "0064", "0000", "0010"]


def test_word_order_and_negative_values():
    f = load_profile("oriental_az").fields["position"]
    assert f.to_registers(-1000) == [0xFFFF, 0xFC18]        # the Oriental FAQ's FF FF FC 18
    assert f.from_registers([0xFFFF, 0xFC18]) == -1000
    doc = {"drive": {"name": "d", "family": "d"}, "move": {"block": ["m", "t", "s", "g"]},
           "fields": {"m": {"address": 0, "dtype": "u16", "role": "mode", "values": {"absolute": 1, "continuous": 2}},
                      "t": {"address": 1, "dtype": "i32", "word_order": "little", "role": "target_pos"},
                      "s": {"address": 3, "dtype": "f32", "role": "speed"},
                      "g": {"address": 5, "dtype": "u16", "role": "trigger", "values": {"start": 1}},
                      "st": {"address": 9, "dtype": "u16", "role": "status_word", "access": "ro",
                             "bits": {"in_pos": 0, "alarm": 1, "move": 2}},
                      "fb": {"address": 10, "dtype": "i32", "role": "feedback_pos", "access": "ro"},
                      "c": {"address": 12, "dtype": "u16", "role": "control_word", "bits": {"stop": 0}}},
           "operations": {n: {"field": "c", "bit": "stop"} for n in ("stop", "estop", "home", "alarm_reset")}}
    p = parse_profile(doc)
    assert p.fields["t"].to_registers(3000) == [3000, 0]     # Delta-style low word first
    assert p.fields["s"].from_registers(p.fields["s"].to_registers(123.25)) == 123.25


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["fields"]["position"].update(dtype="i64"), "fields.position.dtype"),
    (lambda d: d["fields"]["speed"].update(address=0x5C), "overlap"),
    (lambda d: d["fields"].pop("feedback_position"), "feedback_pos"),
    (lambda d: d["fields"]["output_status"]["bits"].pop("in_pos"), "in_pos"),
    (lambda d: d["move"]["block"].remove("speed"), "not contiguous"),
    (lambda d: d["operations"].pop("estop"), "estop"),
    # one checker for every TOML file: a misspelt key is refused, named with its table
    (lambda d: d["fields"]["speed"].update(scael=2), "az.toml: fields.speed.scael: unknown key"),
    (lambda d: d["drive"].update(familly="x"), "az.toml: drive.familly: unknown key"),
    (lambda d: d.update(operation={}), "az.toml: operation: unknown key"),
    (lambda d: d["operations"]["stop"].update(bitt="stop"), "operations.stop.bitt: unknown key"),
])
def test_bad_profile_names_the_field(edit, message):
    import tomllib

    from compass_eol.fixture.modbus.profile import shipped_profiles
    doc = tomllib.loads(shipped_profiles()["oriental_az"].read_text())
    edit(doc)
    with pytest.raises(ProfileError, match=message):
        parse_profile(doc, "az.toml")


def test_unknown_profile_lists_the_shipped_ones(tmp_path):
    with pytest.raises(ProfileError, match="oriental_az"):
        load_profile(tmp_path / "nope.toml")
