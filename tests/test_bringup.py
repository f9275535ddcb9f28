"""First contact with a station: absent ports are named one line each, before any prompt or record;
``compass-eol doctor`` is ready against the simulator and names a drive that went silent."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .helpers import ROOT, cli

pytestmark = pytest.mark.sim

SIM = ROOT / "compass_eol" / "stations" / "sim.toml"
RECIPE = ROOT / "compass_eol" / "recipes" / "five_pose.toml"


def _real_station(tmp_path: Path) -> Path:
    """sim.toml as a line integrator first writes it: real ports, nothing connected, no [sim] table."""
    text = SIM.read_text()
    text = text[:text.index("\n[sim]")]
    text = text.replace("port = 0\n", "port = 1\n", 1)          # TCP port 1: nothing listens there
    text = text.replace('transport = "rtu"\nport = "sim"', f'transport = "rtu"\nport = "{tmp_path}/ttyUSB0"')
    text = text.replace('[reference]\nport = "sim"', f'[reference]\nport = "{tmp_path}/ttyUSB1"')
    text = text.replace('[compass.serial]\nport = "sim"', f'[compass.serial]\nport = "{tmp_path}/ttyUSB2"')
    path = tmp_path / "real.toml"
    path.write_text(text)
    return path


def test_absent_ports_are_one_line_each_exit_3_and_nothing_is_stored(tmp_path):
    p = cli("run", "--station", _real_station(tmp_path), "--recipe", RECIPE, "--serial", "SN1",
            "--data-dir", tmp_path / "data", cwd=tmp_path)
    assert p.returncode == 3, p.stdout + p.stderr
    errors = [ln for ln in p.stderr.splitlines() if ln.startswith("compass-eol: device error:")]
    assert len(errors) == 4, p.stderr
    assert "turntable (TCP 127.0.0.1:1): connection refused" in errors[0]
    assert all("no such device" in e for e in errors[1:]) and "ttyUSB0" in errors[1]
    assert "Traceback" not in p.stderr and "Modbus Error" not in p.stderr and "Errno" not in p.stderr
    assert "Place the unit" not in p.stdout + p.stderr          # no prompt before the fixture answered
    assert not (tmp_path / "data").exists()                      # no run, no record, no store


def test_doctor_on_absent_ports_names_every_device_once_in_words(tmp_path):
    """Each line, drive, input, reference and compass one line, whatever failed first: a drive whose line did
    not open is named as not asked; no library or errno text; the plugins with their versions."""
    p = cli("doctor", "--station", _real_station(tmp_path), cwd=tmp_path)
    assert p.returncode == 3, p.stdout + p.stderr
    devices = [ln.split(": ", 1)[0] for ln in p.stdout.splitlines()]
    assert len(devices) == len(set(devices)), p.stdout                 # no device twice
    expect = ["modbus line turntable", "azimuth axis", "guard input", "light curtain input", "start input",
              "modbus line tilt", "pitch axis", "roll axis", "reference (VN-100)", "compass on", "plugins",
              "results store", "clock"]
    assert [next(d for d in devices if d.startswith(e)) for e in expect], p.stdout
    assert len(devices) == len(expect), p.stdout
    bad = [ln for ln in p.stdout.splitlines() if "NOT READY" in ln]
    assert len(bad) == 10 and "10 of 13 checks failed" in p.stderr, p.stdout + p.stderr
    assert "pitch axis (device 2 on " in p.stdout and "not asked: its line tilt did not open" in p.stdout
    assert "Errno" not in p.stdout + p.stderr and "could not open port" not in p.stdout
    assert "cannot open " in p.stdout and "no such device (is the adapter plugged in" in p.stdout
    assert "plugins: ok: compass compass-eol (compass-eol " in p.stdout
    # the store is not made by doctor (a data share not mounted would get a local store, called ready)
    assert (f"results store {tmp_path}/data/results.sqlite: ok: not there yet: the first run makes it (and its "
            f"folder {tmp_path}/data); {tmp_path} can be written") in p.stdout
    assert not (tmp_path / "data").exists()


def test_doctor_says_the_simulated_station_is_ready():
    p = cli("doctor", "--station", SIM, "--json")
    assert p.returncode == 0, p.stdout + p.stderr
    checks = json.loads(p.stdout)
    assert all(c["ok"] for c in checks)
    names = " ".join(c["device"] for c in checks)
    for part in ("azimuth axis", "pitch axis", "roll axis", "reference", "SYNC IN", "compass", "results store",
                 "clock"):
        assert part in names


@pytest.mark.slow
def test_doctor_names_a_drive_gone_silent_and_the_ids_that_answer(tmp_path):
    exe = Path(sys.executable).with_name("compass-eol")
    ep = tmp_path / "ep.json"
    sim = subprocess.Popen([str(exe), "sim", "--station", str(SIM), "--fault", "no_response:pitch",
                            "--endpoints", str(ep)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=ROOT)
    try:
        deadline = time.monotonic() + 60
        while not ep.exists():
            assert sim.poll() is None and time.monotonic() < deadline, sim.stderr.read()
            time.sleep(0.1)
        p = cli("doctor", "--station", SIM, "--endpoints", ep)
    finally:
        sim.terminate()
        sim.wait(30)
    assert p.returncode == 3, p.stdout + p.stderr
    bad = [ln for ln in p.stdout.splitlines() if "NOT READY" in ln]
    assert len(bad) == 1 and bad[0].startswith("pitch axis (device 2") and "no reply" in bad[0], p.stdout
    assert "answering: 3" in p.stdout and "roll axis (device 3" in p.stdout


@pytest.mark.slow
def test_stored_names_only_the_stores_that_took_the_run(tmp_path):
    """A line database that is down does not take the run: the line says it is spooled, not stored."""
    text = SIM.read_text().replace('store = "results.sqlite"',
                                   'store = "results.sqlite"\nline_store = "postgresql://eol@127.0.0.1:1/line"')
    station = tmp_path / "line.toml"
    station.write_text(text)
    p = cli(
        "run",
        "--station",
        station,
        "--recipe",
        ROOT / "compass_eol" / "recipes" / "quick.toml",
        "--data-dir",
        tmp_path / "d",
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stdout + p.stderr
    line = next(ln for ln in p.stdout.splitlines() if ln.startswith("stored: "))
    assert "results.sqlite" in line and "postgresql" not in line.split(";")[0], line
    assert "spooled for the line database" in line


def test_a_port_that_is_not_a_serial_device_is_said_in_words(tmp_path):
    """What integrators point a config at by mistake, each opened for real: the reason in words, never pyserial's,
    python-can's or the OS's own text."""
    import os

    from compass_eol.fixture.config import CanConfig
    from compass_eol.fixture.probe import can_check, port_check
    (tmp_path / "folder").mkdir()
    (tmp_path / "file").write_text("")
    os.symlink(tmp_path / "loop", tmp_path / "loop")
    said = {name: port_check(name, str(tmp_path / name), 115200).detail for name in ("folder", "file", "loop")}
    assert said == {"folder": "a folder, not a serial port", "file": "not a serial port (a regular file or a FIFO?)",
                    "loop": "a link that leads back to itself (a loop of symbolic links)"}
    kvaser = can_check("compass", CanConfig("kvaser", "0")).detail      # no Kvaser canlib on this host
    assert kvaser == "its vendor library is not installed (python-can could not load it)", kvaser


def test_doctor_asks_the_compass_links_side_by_side_each_bus_in_turn(monkeypatch):
    """sim4: two serial slots and two on one CAN bus are three links. Each link's first check waits at a barrier
    of three (asked one after another, the first would wait alone and break it). The bus's first unit then waits
    for its second to be asked: asked in turn, it never is while the first is being asked, and the wait runs out;
    asked side by side, it is. The lines come back in slot order."""
    import threading

    from compass_eol.fixture.probe import Check
    from compass_eol.operations import doctor
    from compass_eol.stations.config import load_station
    fixture = load_station(ROOT / "compass_eol" / "stations" / "sim4.toml").fixture
    barrier, second_asked, overlapped = threading.Barrier(3, timeout=30), threading.Event(), []

    def compass(fx, slot, buses, time_scale, ref, rate):
        if slot.number == 4:                                 # the bus's second unit
            second_asked.set()
            return [Check("slot 4", True, "")]
        barrier.wait()
        if slot.number == 3:
            overlapped.append(second_asked.wait(timeout=2.0))
        return [Check(f"slot {slot.number}", True, "")]

    monkeypatch.setattr(doctor, "_compass", compass)
    monkeypatch.setattr(doctor, "reference", lambda fx: (Check("reference", True, ""), None))
    checks = doctor._serial_devices(fixture, (100,), 1.0)
    assert [c.device for c in checks] == ["reference", "slot 1", "slot 2", "slot 3", "slot 4"]
    assert overlapped == [False]                            # slot 4 was not asked while slot 3 was
