"""A full data disk loses nothing: the data directory on a small tmpfs, filled to the last byte as the run
enters each phase. Every run ends ERROR naming the disk (exit 3), its record on disk says what the unit
holds (the block the simulated unit really holds), what the command says is true, and the next start
stores the run. A disk too full to keep the record's space refuses the cycle before any motion.

The tmpfs needs root (mount); CI runs as root. Elsewhere these tests skip, unless CI=true.
"""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess

import pytest

from compass_eol.fixture.protocol import eol_commands

from .helpers import CMD, QUICK, ROOT, STATION

pytestmark = pytest.mark.sim

PHASES = ("self-check", "home", "calibration", "fit", "write-back", "verification", "record")
#: Big enough for the reserve kept for the record (results.disk_reserve_mb = 4: 4 MB, as much again free)
#: and the store, small enough to fill at once.
TMPFS_KB = 12 * 1024
RESERVE_MB = 4


@pytest.fixture
def small_disk(tmp_path):
    """A tmpfs of TMPFS_KB mounted on tmp_path/disk (unmounted afterwards)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if os.geteuid() != 0:
        if os.environ.get("CI") == "true":
            pytest.fail("the full-disk tests mount a tmpfs: CI runs them as root")
        pytest.skip("mounting a tmpfs needs root")
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={TMPFS_KB}k", "tmpfs", str(mnt)], check=True)
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def _station(tmp_path, data_dir) -> str:
    text = STATION.read_text()
    assert "[results]\n" in text
    text = text.replace("[results]\n", f"[results]\ndisk_reserve_mb = {RESERVE_MB}\n", 1)
    text = text.replace('data_dir = "data"', f'data_dir = "{data_dir}"')
    p = tmp_path / "station.toml"
    p.write_text(text)
    return str(p)


def _fill(disk) -> None:
    """Every free byte of the disk taken by a file of its own (the reserve is what is left for the run)."""
    fd = os.open(disk / "filler", os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    try:
        for size in (1 << 16, 512, 1):
            try:
                while True:
                    os.write(fd, b"\0" * size)
            except OSError:
                pass
    finally:
        os.close(fd)


def _run_filling_at(station, ep, disk, phase):
    p = subprocess.Popen(CMD + ["run", "--station", station, "--recipe", str(QUICK), "--endpoints", str(ep)],
                         cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    err = []
    for line in p.stderr:
        err.append(line)
        if line.startswith("[") and f"] {phase}" in line and not (disk / "filler").exists():
            _fill(disk)
    out = p.stdout.read()
    p.wait(timeout=60)
    return p.returncode, out, "".join(err)


def _held_by_unit(sim) -> str:
    fw = sim.firmware
    return f"{eol_commands.crc32(fw.active):#010x}"


@pytest.mark.parametrize("phase", PHASES)
@pytest.mark.slow
def test_a_disk_that_fills_in_any_phase_loses_nothing_and_says_so(tmp_path, small_disk, sim_ep, phase):
    sim, ep = sim_ep(time_scale=30.0)
    data = small_disk / "data"
    station = _station(tmp_path, data)
    code, out, err = _run_filling_at(station, ep, small_disk, phase)
    assert (small_disk / "filler").exists(), f"the run never entered {phase}: {err[-2000:]}"
    assert "Traceback" not in out + err, err
    assert code == 3, (phase, code, out, err[-2000:])
    assert "ERROR" in out and f"the data disk of {data}" in out and "is full" in out, out
    (rec_path,) = data.glob("SIM*/*/record.json")
    rec = json.loads(rec_path.read_text())
    assert rec["verdict"] == "ERROR" and "is full" in rec["reason"], rec["reason"]
    failed = [p["name"] for p in rec["phases"] if p["status"] == "error" and p["name"] != "safe state"]
    assert rec["phase"] == (failed[0] if failed else "record"), (rec["phase"], rec["phases"])   # where it was
    held = rec["params"]["held"]
    assert held["crc32"] == _held_by_unit(sim), (held, phase)            # what the unit really holds
    if "stored: " in out:
        with sqlite3.connect(data / "results.sqlite") as db:
            assert db.execute("SELECT verdict FROM runs WHERE run_id = ?", (rec["run_id"],)).fetchone() == ("ERROR",)
    else:
        assert "NOT STORED: the record is on disk; the store will take it at the next start" in out, out
        assert list((data / ".unstored").glob("*.json")), "the record was said to be noted for the next start"
    # the next start, with the disk freed: the run is in the store with its verdict
    (small_disk / "filler").unlink()
    code, out, err = _run_filling_at(station, ep, small_disk, "(never)")
    assert code == 0, out + err
    with sqlite3.connect(data / "results.sqlite") as db:
        assert db.execute("SELECT verdict FROM runs WHERE run_id = ?", (rec["run_id"],)).fetchone() == ("ERROR",)


def test_a_disk_too_full_for_the_records_space_refuses_the_cycle_before_motion(tmp_path, small_disk, sim_ep):
    sim, ep = sim_ep(time_scale=30.0)
    data = small_disk / "data"
    _fill(small_disk)
    code, out, err = _run_filling_at(_station(tmp_path, data), ep, small_disk, "(never)")
    assert code == 3 and "Traceback" not in err, err
    assert f"the data disk of {data} is full" in err and "results.disk_reserve_mb" in err, err
    assert "] home" not in err and not list(data.glob("SIM*")), err
    assert sim.firmware.source == eol_commands.SOURCE_FACTORY
