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
    assert p.stderr.strip().endswith("compass-eol conformance: compass-eol: conforms (18 checks passed)"), p.stderr


@pytest.mark.parametrize("fault, failed, said, status", [
    ("bad_crc:compass", "parameter block", "the unit reports 0x", 1),
    ("drop:compass:1.0", "identity", "no reply to identity within 0.5 s (3 attempts)", 3),     # mute: not a verdict
])
def test_a_twin_given_a_fault_that_breaks_the_contract_does_not_conform(fault, failed, said, status):
    p = cli("conformance", "--compass", "compass-eol", "--sim", "--time-scale", "3", "--fault", fault)
    assert p.returncode == status, p.stdout + p.stderr
    lines = p.stdout.splitlines()
    bad = [ln for ln in lines if ln.startswith("FAIL ")]
    assert len(bad) == 1 and bad[0].startswith(f"FAIL {failed}: ") and said in bad[0], p.stdout
    assert lines[-1].startswith("SKIP the rest: not asked: "), p.stdout
    verdict = p.stderr.splitlines()[-1]
    assert ("1 of " in verdict and "checks failed" in verdict) if status == 1 else verdict.endswith(
        "the unit did not answer: nothing was checked"), p.stderr


def test_a_real_unit_cannot_be_given_a_fault_and_a_plugin_not_installed_is_named(tmp_path):
    p = cli("conformance", "--compass", "compass-eol", "--station", SIM, "--fault", "bad_crc:compass")
    assert p.returncode == 2 and "--fault: a real unit cannot be given a fault or another clock; use --sim" in p.stderr
    p = cli("conformance", "--compass", "acme-x9", "--sim")
    assert p.returncode == 2 and "acme-x9" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    absent = edited(tmp_path, SIM, "real.toml", **{'[compass.serial]\nport = "sim"':
                                                   f'[compass.serial]\nport = "{tmp_path}/ttyUSB9"'})
    p = cli("conformance", "--compass", "compass-eol", "--station", absent)
    assert p.returncode == 3 and "ttyUSB9" in p.stderr and "Traceback" not in p.stderr, p.stderr


def test_a_stop_request_ends_the_kit_between_checks_with_the_units_block_put_back():
    """SIGTERM (as SIGINT) mid-kit: no further check is asked, the trial block is not left in the unit, exit 4."""
    import signal
    import subprocess

    from .helpers import CMD
    p = subprocess.Popen(CMD + ["conformance", "--compass", "compass-eol", "--sim", "--time-scale", "3"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    lines = []
    for line in p.stdout:
        lines.append(line.rstrip())
        if line.startswith("PASS write, read back, commit"):
            p.send_signal(signal.SIGTERM)
    err = p.stderr.read()
    assert p.wait(60) == 4, "\n".join(lines) + err
    assert lines[-2] == "SKIP the rest: not asked: SIGTERM received", lines
    assert lines[-1].startswith("PASS its own block put back: restored from its factory"), lines
    assert "stopped (SIGTERM received)" in err and "Traceback" not in err, err


def test_flags_a_kit_cannot_honour_are_refused_in_one_line():
    for args, said in ((["--sim", "--time-scale", "0"], "--time-scale 0 is outside (0, 100]"),
                       (["--sim", "--time-scale", "nan"], "--time-scale nan is outside"),
                       (["--sim", "--slot", "2"], "--slot: with --sim"),
                       (["--station", SIM], "a simulated station (its compass port is 'sim'): use --sim"),
                       (["--station", SIM, "--time-scale", "2"], "--time-scale: a real unit cannot be given")):
        p = cli("conformance", "--compass", "compass-eol", *args)
        assert p.returncode == 2 and said in p.stderr and len(p.stderr.strip().splitlines()) == 1, (args, p.stderr)


@pytest.mark.parametrize("family", ["vn100", "mti"])
def test_each_shipped_reference_family_keeps_the_sync_contract_on_its_twin(family):
    """The reference kit: identity, rate, and the SyncIn count as a station pairs by it (every edge from 1, every
    second edge, from 1 again), on the level simulated stage."""
    p = cli("conformance", "--reference", family, "--sim", "--time-scale", "3", "--json")
    assert p.returncode == 0, p.stdout + p.stderr
    checks = {c["check"]: c for c in json.loads(p.stdout)}
    assert all(c["outcome"] == "PASS" for c in checks.values()) and len(checks) == 6, checks
    assert ", every 2" in checks["SyncIn count, every second edge"]["detail"]
    assert checks["SyncIn count from 1 again"]["detail"].split(" counted ")[1].startswith("1.."), checks
