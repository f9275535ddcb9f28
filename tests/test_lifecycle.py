"""One unit lifecycle for every front end (stations/production.py): the command line and the panel refuse,
warn and store the same way for the same gate, hook and wrong-unit case."""

import socket

import pytest

from compass_eol.cli import entry as cli
from compass_eol.panel.harness import ApiClient, PanelThread

from .helpers import QUICK, STATION, hook_server

pytestmark = pytest.mark.sim

GOLDEN = ('\n[golden]\nevery_hours = 8\n\n[[golden.units]]\nserial = "GOLD01"\n'
          '[golden.units.baseline.hard_iron_x_uT]\nexpected = 1.0\ntolerance = 2.0\n')


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(params=["gate", "hook refuses", "hook down", "gates down", "wrong unit"])
def case(request, tmp_path):
    """(station file, serial, exit status, HTTP status, what both say): one refusal each."""
    srv = None
    extra, serial = "", "SIM000001"
    if request.param == "gate":
        extra, code, status, says = GOLDEN, 2, 409, "golden check required on SIM-01: no GOLDEN-PASS yet"
    elif request.param == "hook refuses":
        srv, _ = hook_server([409] * 4)
        extra = f'\n[hooks.before_start]\nurl = "http://127.0.0.1:{srv.server_address[1]}/mes"\n'
        code, status, says = 2, 409, "refused by the line (before_start hook): unit skipped station OP-20"
    elif request.param == "hook down":
        extra = f'\n[hooks.before_start]\nurl = "http://127.0.0.1:{_closed_port()}/mes"\ntimeout_s = 1\n'
        code, status, says = 3, 503, "ERROR before motion: hook before_start"
    elif request.param == "gates down":         # the store the gates read cannot be opened: never let through
        (tmp_path / "data" / "results.sqlite").mkdir(parents=True)
        code, status, says = 3, 503, "ERROR before motion: the production gates could not be checked"
    else:
        serial, code, status, says = "SIM999999", 2, 200, "wrong unit: "
    station = tmp_path / "station.toml"
    station.write_text(STATION.read_text() + extra)
    yield station, serial, code, status, says
    if srv is not None:
        srv.shutdown()


def test_the_command_line_refuses_and_stores_nothing(case, tmp_path, capsys):
    station, serial, code, _, says = case
    data = tmp_path / "data"
    assert cli.main(["run", "--station", str(station), "--recipe", str(QUICK), "--serial", serial,
                     "--time-scale", "20", "--data-dir", str(data)]) == code
    said = capsys.readouterr()
    # a unit refused at its gates has a verdict line (stdout); a wrong unit is a diagnostic (stderr)
    assert says in (said.err if says == "wrong unit: " else said.out), said
    assert not list(data.glob("*/*/record.json"))


def test_the_panel_refuses_the_same_way_and_stores_nothing(case, tmp_path):
    station, serial, _, status, says = case
    data = tmp_path / "data"
    with PanelThread(station, QUICK, data) as p:
        op = ApiClient(p.url)
        op.claim("OP1")
        got, body = op.call("/api/arm", {"serial": serial})
        assert got == status, body
        if status == 200:           # the unit is identified in self-check: the run is then refused
            assert op.held("/api/start")[0] == 200
            (unit,) = op.wait(lambda s: s["state"] == "done", "the wrong unit's tile")["units"]
            assert unit["verdict"] == "WRONG UNIT" and says in unit["reason"]
        else:
            assert says in body["error"]
            assert p.sim.snapshot()["axes"]["azimuth"]["writes"] == 0
            assert op.state()["state"] == "ready"
    assert not list(data.glob("*/*/record.json"))


@pytest.mark.slow
def test_one_run_reads_its_station_config_once_from_a_shipped_name(tmp_path, sim_factory, monkeypatch, capsys):
    import compass_eol.stations.config as config
    sim = sim_factory(time_scale=20.0)
    ep = tmp_path / "ep.json"
    sim.write_endpoints(ep)
    parsed = []
    real = config.parse_station
    monkeypatch.setattr(config, "parse_station", lambda doc, path: parsed.append(path) or real(doc, path))
    assert cli.main(["run", "--station", "sim", "--recipe", "quick", "--endpoints", str(ep), "--serial",
                     "SIM000001", "--data-dir", str(tmp_path / "data")]) == 0
    assert len(parsed) == 1 and parsed[0].endswith("stations/sim.toml")
    assert "SIM000001: PASS" in capsys.readouterr().out


@pytest.fixture
def hook_down_after(tmp_path):
    """A station whose line answers nothing after the verdict: a warning, the verdict and the record stand."""
    station = tmp_path / "station.toml"
    station.write_text(STATION.read_text() + f'\n[hooks.after_verdict]\nurl = "http://127.0.0.1:{_closed_port()}/mes"'
                       '\ntimeout_s = 1\n')
    return station


@pytest.mark.slow
def test_the_command_line_warns_when_the_line_misses_the_verdict_and_stores_the_run(hook_down_after, tmp_path,
                                                                                     capsys):
    data = tmp_path / "data"
    assert cli.main(["run", "--station", str(hook_down_after), "--recipe", str(QUICK), "--serial", "SIM000001",
                     "--time-scale", "20", "--data-dir", str(data)]) == 0
    out = capsys.readouterr().out
    assert "SIM000001: PASS" in out and "compass-eol: warning: hook after_verdict" in out, out
    assert "(the verdict stands)" in out and len(list(data.glob("SIM000001/*/record.json"))) == 1


@pytest.mark.slow
def test_the_panel_warns_the_same_way_and_stores_the_run(hook_down_after, tmp_path):
    data = tmp_path / "data"
    with PanelThread(hook_down_after, QUICK, data) as p:
        op = ApiClient(p.url)
        op.claim("OP1")
        assert op.start_unit("SIM000001")[0] == 200
        (result,) = op.wait(lambda s: s["state"] == "done", "the verdict")["units"]
    assert result["verdict"] == "PASS"
    assert any(w.startswith("hook after_verdict") and w.endswith("(the verdict stands)") for w in result["problems"])
    assert len(list(data.glob("SIM000001/*/record.json"))) == 1


# -- the cycle policy (stations/production.py): a refused unit is left out and named, the others run; a cycle
# -- with no admitted unit, or none in the sync slot, does not start. The same through both front ends.

SIM4 = STATION.parent / "sim4.toml"
#: A golden unit of the four-slot station: a production run refuses its serial at the gates (quality/gates.py 0).
GOLDEN4 = '\n[golden]\n\n[[golden.units]]\nserial = "GOLD01"\n[golden.units.baseline.hard_iron_x_uT]\n' \
          'expected = 1.0\ntolerance = 2.0\n'


@pytest.fixture
def sim4_golden(tmp_path):
    station = tmp_path / "sim4.toml"
    station.write_text(SIM4.read_text() + GOLDEN4)
    return station


def _run4(station, data, *slots):
    import subprocess
    import sys
    return subprocess.run([sys.executable, "-m", "compass_eol", "run", "--station", str(station), "--recipe",
                           str(QUICK), "--data-dir", str(data), "--time-scale", "6", *slots],
                          capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_the_command_line_leaves_a_refused_unit_out_and_runs_the_others(sim4_golden, tmp_path):
    data = tmp_path / "data"
    p = _run4(sim4_golden, data, "--slot", "1", "--slot", "2=GOLD01")
    assert p.returncode == 2, p.stdout + p.stderr                     # the worst unit: a refused one
    lines = p.stdout.splitlines()
    assert any(x.startswith("slot 2: compass-eol: refused: ") and "GOLD01" in x for x in lines), p.stdout
    assert "cycle: slot 1 SIM000021: PASS" in lines, p.stdout
    assert [r.parent.parent.name for r in data.glob("*/*/record.json")] == ["SIM000021"]


def test_the_command_line_does_not_start_a_cycle_whose_sync_slots_unit_is_refused(sim4_golden, tmp_path):
    data = tmp_path / "data"
    p = _run4(sim4_golden, data, "--slot", "1=GOLD01", "--slot", "2")
    assert p.returncode == 2, p.stdout + p.stderr
    assert "slot 1's unit is refused: its SYNC OUT clocks the reference" in p.stdout, p.stdout
    assert "cycle:" not in p.stdout and not list(data.glob("*/*/record.json"))


@pytest.mark.slow
def test_the_panel_applies_the_same_cycle_policy(sim4_golden, tmp_path):
    data = tmp_path / "data"
    with PanelThread(sim4_golden, QUICK, data, time_scale=6.0) as p:
        op = ApiClient(p.url)
        op.claim("OP1")
        got, body = op.call("/api/arm", {"units": {"1": "GOLD01", "2": None}})   # the sync slot's unit refused
        assert got == 409 and body["error"].startswith("slot 1: refused: "), body
        assert "slot 1's unit is refused: its SYNC OUT clocks the reference" in body["error"], body
        assert op.state()["state"] == "ready" and p.sim.snapshot()["axes"]["azimuth"]["writes"] == 0
        got, body = op.call("/api/arm", {"units": {"1": None, "2": "GOLD01"}})   # slot 2 left out, slot 1 runs
        assert got == 200, body
        s = op.state()
        assert s["state"] == "armed" and any(w.startswith("slot 2 left out of the cycle: refused: ")
                                             for w in s["warnings"]), s["warnings"]
        assert {u["slot"]: u["verdict"] for u in s["units"]} == {1: "", 2: "REFUSED"}, s["units"]
        assert op.held("/api/start")[0] == 200
        done = op.wait(lambda s: s["state"] == "done", "the cycle's verdicts")
    tiles = {u["slot"]: u for u in done["units"]}
    assert tiles[1]["verdict"] == "PASS" and tiles[2]["verdict"] == "REFUSED", tiles
    assert "GOLD01" in tiles[2]["reason"] and tiles[2]["serial"] == "GOLD01"
    assert [r.parent.parent.name for r in data.glob("*/*/record.json")] == ["SIM000021"]
