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


def test_doctor_waits_on_a_mute_drive_once_and_scans_without_the_runs_long_quiet(sim_ep, monkeypatch):
    """A run leaves an RS-485 line quiet for two reply timeouts after a lost reply (the drive may still answer);
    doctor asks each device once, and a late reply is told from the next device's by its id: so the mute drive
    costs one timeout, each scanned id one short one, and no wait on the line is as long as a reply timeout."""
    import asyncio

    from compass_eol.fixture.modbus import axis
    from compass_eol.operations import doctor
    from compass_eol.sim.endpoints import with_endpoints
    from compass_eol.sim.faults import FaultSpec
    from compass_eol.stations.config import load_station
    sim, _ = sim_ep(faults=(FaultSpec("no_response", "pitch"),))
    st = load_station(SIM)
    fixture = with_endpoints(st.fixture, sim.endpoints)
    quiet, real_sleep = [], asyncio.sleep

    async def sleep(s, *a, **k):
        quiet.append(s)
        return await real_sleep(s, *a, **k)
    monkeypatch.setattr(axis.asyncio, "sleep", sleep)
    checks = asyncio.run(doctor._line(fixture, "tilt", st.safety.estop_alarms))
    said = {c.device.split(" (")[0]: c for c in checks}
    assert not said["pitch axis"].ok and "no reply within 0.5 s" in said["pitch axis"].detail
    assert said["roll axis"].ok and said["RS-485 scan of " + fixture.lines["tilt"].port].detail.endswith("answering: 3")
    assert quiet and max(quiet) < fixture.lines["tilt"].timeout_s, quiet


def test_doctor_asks_a_mute_reference_and_compass_once_each_and_says_so_in_one_line(sim_ep):
    """A run asks a lost read again (a noisy line); doctor says what answers, so each device is asked once,
    the reference and the compass side by side, with no warnings about sending it again."""
    from compass_eol.sim.faults import FaultSpec
    sim, ep = sim_ep(faults=(FaultSpec("drop", "compass", 1.0), FaultSpec("drop", "reference", 1.0)))
    p = cli("doctor", "--station", SIM, "--endpoints", ep)
    assert p.returncode == 3, p.stdout + p.stderr
    bad = [ln for ln in p.stdout.splitlines() if "NOT READY" in ln]
    assert len(bad) == 2, p.stdout
    assert bad[0].startswith("reference (VN-100) on ") and bad[0].endswith("no reply to $VNRRG,01 within 0.5 s")
    assert bad[1].startswith("compass on ") and bad[1].endswith("no reply to identity within 0.5 s")
    assert p.stderr.strip() == "compass-eol doctor: NOT READY: 2 of 13 checks failed", p.stderr


def test_a_tcp_peer_that_accepts_and_closes_is_not_a_line_that_connects(tmp_path):
    """A port that takes the connection and drops it (not a Modbus server, a gateway with no client left): the line
    is not ready, and its devices say the connection was closed instead of each waiting out a reply timeout."""
    import asyncio
    import dataclasses
    import socket
    import threading

    from compass_eol.operations import doctor
    from compass_eol.stations.config import load_station
    server = socket.create_server(("127.0.0.1", 0))
    stop = threading.Event()

    def refuse():
        server.settimeout(0.1)
        while not stop.is_set():
            try:
                server.accept()[0].close()
            except TimeoutError:
                pass
    worker = threading.Thread(target=refuse, daemon=True)
    worker.start()
    try:
        st = load_station(_real_station(tmp_path))
        line = dataclasses.replace(st.fixture.lines["turntable"], port=server.getsockname()[1])
        fixture = dataclasses.replace(st.fixture, lines={**st.fixture.lines, "turntable": line})
        checks = asyncio.run(doctor._line(fixture, "turntable", st.safety.estop_alarms))
    finally:
        stop.set()
        worker.join()
        server.close()
    assert not checks[0].ok and "closes the connection" in checks[0].detail, checks
    assert len(checks) == 5 and all(not c.ok and c.detail.endswith("closed the connection") for c in checks[1:]), checks


def test_a_store_that_is_not_one_or_is_damaged_is_said_in_words_not_sqlites(tmp_path):
    import sqlite3
    from types import SimpleNamespace

    from compass_eol.operations import doctor
    good = tmp_path / "good.sqlite"
    with sqlite3.connect(good) as db:
        db.execute("CREATE TABLE schema_version (v INTEGER)")
        db.executemany("INSERT INTO schema_version VALUES (?)", [(i,) for i in range(3000)])
    said = {}
    files = (("other.sqlite", b"a text file, not a store\n" * 8), ("cut.sqlite", good.read_bytes()[:6000]))
    for name, content in files:
        (tmp_path / name).write_bytes(content)
        check, = doctor._stores(SimpleNamespace(store_path=tmp_path / name, line_store=""))
        said[name] = (check.ok, check.detail)
    assert said["other.sqlite"] == (False, f"{tmp_path}/other.sqlite: cannot read the results store: not an SQLite "
                                           "database (another file at this path?)"), said
    assert not said["cut.sqlite"][0] and "the file is damaged (cut short or overwritten)" in said["cut.sqlite"][1]
    assert not any("malformed" in d or "file is not a database" in d for _, d in said.values())
    # another program's database at the store's path is said, and left as it was (never given the schema)
    foreign = tmp_path / "foreign.sqlite"
    with sqlite3.connect(foreign) as db:
        db.execute("CREATE TABLE inventory (part TEXT)")
    check, = doctor._stores(SimpleNamespace(store_path=foreign, line_store=""))
    assert not check.ok and "not a compass-eol results store" in check.detail, check
    with sqlite3.connect(foreign) as db:
        assert db.execute("SELECT name FROM sqlite_master").fetchall() == [("inventory",)]


def test_a_line_database_that_cannot_be_reached_is_said_in_words_and_never_with_its_password(tmp_path):
    """Refused, a name that does not resolve, something other than PostgreSQL on the port: each in words, none in
    libpq's, no byte it echoed, no password."""
    import socket
    import threading
    from types import SimpleNamespace

    from compass_eol.operations import doctor
    server = socket.create_server(("127.0.0.1", 0))

    def babble():
        conn, _ = server.accept()
        conn.recv(64)
        conn.sendall(b"\xff\xfeHELLO")
        conn.close()
    threading.Thread(target=babble, daemon=True).start()
    said = {}
    for name, url in (("refused", "postgresql://eol:S3cretPW@127.0.0.1:1/line"),
                      ("unknown", "postgresql://eol:S3cretPW@nohost.invalid/line"),
                      ("other", f"postgresql://eol:S3cretPW@127.0.0.1:{server.getsockname()[1]}/line")):
        store, line = doctor._stores(SimpleNamespace(store_path=tmp_path / "none.sqlite", line_store=url))
        said[name] = line.detail
    server.close()
    assert said["refused"].endswith("cannot connect: connection refused (is PostgreSQL running there, on that port?)")
    assert said["unknown"].endswith("its host name does not resolve (a typo, or no DNS on this PC?)"), said
    assert said["other"].endswith("what answers on that port is not PostgreSQL"), said
    assert not any("S3cretPW" in d or "Errno" in d or "\ufffd" in d or "Connection refused" in d
                   for d in said.values()), said


def test_a_line_where_nothing_answers_costs_one_timeout_not_one_a_device(tmp_path):
    """A gateway that takes the connection and never answers: the first device waits its whole timeout, the others
    on that line are asked briefly (a device that answers does so in milliseconds) and say so."""
    import asyncio
    import dataclasses
    import socket
    import threading

    from compass_eol.operations import doctor
    from compass_eol.stations.config import load_station
    server = socket.create_server(("127.0.0.1", 0))
    held, stop = [], threading.Event()

    def hold():
        server.settimeout(0.1)
        while not stop.is_set():
            try:
                held.append(server.accept()[0])
            except TimeoutError:
                pass
    worker = threading.Thread(target=hold, daemon=True)
    worker.start()
    try:
        st = load_station(_real_station(tmp_path))
        line = dataclasses.replace(st.fixture.lines["turntable"], port=server.getsockname()[1], timeout_s=2.0)
        fixture = dataclasses.replace(st.fixture, lines={**st.fixture.lines, "turntable": line})
        checks = asyncio.run(doctor._line(fixture, "turntable", st.safety.estop_alarms))
    finally:
        stop.set()
        worker.join()
        for c in held:
            c.close()
        server.close()
    assert checks[1].detail == "no reply within 2 s reading output_status at 0x007e", checks
    assert len(checks) == 5 and all(c.detail.endswith("(asked briefly: a device on line turntable had already taken "
                                                      "its whole 2 s)") and "within 0.2 s" in c.detail
                                    for c in checks[2:]), checks
