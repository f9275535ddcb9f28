"""One unit lifecycle for every front end (stations/production.py): the command line and the panel refuse,
warn and store the same way for the same gate, hook and wrong-unit case."""

import socket

import pytest

from compass_eol.cli import entry as cli
from compass_eol.panel.harness import ApiClient, PanelThread

from .test_quality import QUICK, STATION, _hook_server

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
        srv, _ = _hook_server([409] * 4)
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
    assert says in capsys.readouterr().out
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


def test_the_command_line_warns_when_the_line_misses_the_verdict_and_stores_the_run(hook_down_after, tmp_path,
                                                                                     capsys):
    data = tmp_path / "data"
    assert cli.main(["run", "--station", str(hook_down_after), "--recipe", str(QUICK), "--serial", "SIM000001",
                     "--time-scale", "20", "--data-dir", str(data)]) == 0
    out = capsys.readouterr().out
    assert "SIM000001: PASS" in out and "compass-eol: warning: hook after_verdict" in out, out
    assert "(the verdict stands)" in out and len(list(data.glob("SIM000001/*/record.json"))) == 1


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
