"""``compass-eol conformance``: the compass plugin contract run against a twin, which passes it, and against twins
given the faults that break it, which do not; a real unit's config and a plugin with no twin refused in one line."""

from __future__ import annotations

import json

import pytest

from .helpers import ROOT, cli, edited

pytestmark = pytest.mark.sim

SIM = ROOT / "compass_eol" / "stations" / "sim.toml"


def test_the_shipped_plugin_conforms_on_its_twin_and_is_left_holding_its_own_block():
    p = cli("conformance", "--compass", "compass-eol", "--sim", "--time-scale", "3", "--json")
    assert p.returncode == 0, p.stdout + p.stderr
    checks = {c["check"]: c for c in json.loads(p.stdout)}
    assert all(c["outcome"] == "PASS" for c in checks.values()), checks
    for name in ("identity", "stream at 50 Hz", "stream at 100 Hz", "stream at 200 Hz", "stream stop",
                 "parameter block", "write, read back, commit", "lost reply to identify", "lost reply to param_data",
                 "lost reply to param_begin", "lost reply to param_end", "lost reply to commit",
                 "power cycle mid-commit", "its own block put back"):
        assert name in checks, name
    factory = checks["parameter block"]["detail"].split("CRC32 ")[1].split(",")[0]
    assert checks["its own block put back"]["detail"] == f"restored from its factory copy: factory, CRC32 {factory}"
    assert checks["power cycle mid-commit"]["detail"].startswith("the old block whole (committed, CRC32 ")
    assert p.stderr.strip().endswith("compass-eol conformance: compass-eol: conforms (17 checks passed)"), p.stderr


@pytest.mark.parametrize("fault, failed, said", [
    ("bad_crc:compass", "parameter block", "the unit reports 0x"),
    ("drop:compass:1.0", "identity", "no reply to identity within 0.5 s (3 attempts)"),
])
def test_a_twin_given_a_fault_that_breaks_the_contract_does_not_conform(fault, failed, said):
    p = cli("conformance", "--compass", "compass-eol", "--sim", "--time-scale", "3", "--fault", fault)
    assert p.returncode == 1, p.stdout + p.stderr
    lines = p.stdout.splitlines()
    bad = [ln for ln in lines if ln.startswith("FAIL ")]
    assert len(bad) == 1 and bad[0].startswith(f"FAIL {failed}: ") and said in bad[0], p.stdout
    assert lines[-1].startswith("SKIP the rest: not asked: "), p.stdout
    assert "1 of " in p.stderr.splitlines()[-1] and "checks failed" in p.stderr, p.stderr


def test_a_real_unit_cannot_be_given_a_fault_and_a_plugin_not_installed_is_named(tmp_path):
    p = cli("conformance", "--compass", "compass-eol", "--station", SIM, "--fault", "bad_crc:compass")
    assert p.returncode == 2 and "--fault: a real unit cannot be given a fault; use --sim" in p.stderr, p.stderr
    p = cli("conformance", "--compass", "acme-x9", "--sim")
    assert p.returncode == 2 and "acme-x9" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    absent = edited(tmp_path, SIM, "real.toml", **{'[compass.serial]\nport = "sim"':
                                                   f'[compass.serial]\nport = "{tmp_path}/ttyUSB9"'})
    p = cli("conformance", "--compass", "compass-eol", "--station", absent)
    assert p.returncode == 3 and "ttyUSB9" in p.stderr and "Traceback" not in p.stderr, p.stderr
