"""The panel's HTTP API (docs/api.md) as a line controller, a second screen and a technician use it, on
the simulated station over real sockets: one controlling screen, scans that are only ever serials, the
station-down state and its technician, and a whole unit driven with curl alone."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from compass_eol.panel.down import PIN_ENV
from compass_eol.panel.harness import ApiClient, PanelThread
from compass_eol.sim.faults import parse_fault

from .helpers import SteppedClock

ROOT = Path(__file__).resolve().parents[1]
STATION = ROOT / "compass_eol" / "stations" / "sim.toml"
QUICK = ROOT / "compass_eol" / "recipes" / "quick.toml"


def _prompt_recipe(tmp_path) -> Path:
    r = tmp_path / "quick_prompt.toml"
    r.write_text(QUICK.read_text() + '\n[[prompts]]\ntext = "Place the unit"\n'
                 'texts = { de = "Die Einheit einlegen", zh-CN = "放入产品" }\n')
    return r


def _on_fixture(client: ApiClient) -> str:
    return client.state()["unit_on_fixture"]["1"]


def _done(s: dict) -> bool:
    return s["state"] in ("done", "down")


def test_a_whole_unit_runs_through_the_documented_api_with_curl_alone(tmp_path):
    if shutil.which("curl") is None:
        pytest.fail("curl is needed for this test (apt install curl)")
    with PanelThread(STATION, _prompt_recipe(tmp_path), tmp_path / "data") as p:
        p.control.clock = clock = SteppedClock()

        def curl(path, body=None, **headers):
            args = ["curl", "-sS", "-w", "\n%{http_code}", p.url.rstrip("/") + path]
            for k, v in headers.items():
                args += ["-H", f"{k.replace('_', '-')}: {v}"]
            if body is not None:
                args += ["-H", "Content-Type: application/json", "--data", json.dumps(body)]
            out = subprocess.run(args, capture_output=True, text=True, timeout=60, check=True).stdout
            text, code = out.rsplit("\n", 1)
            return int(code), (json.loads(text) if text.startswith(("{", "[")) else text)

        csrf = curl("/api/session")[1]["csrf"]
        code, claim = curl("/api/control/claim", {"operator": "LINE-CTRL", "screen": "line controller"},
                           X_CSRF_Token=csrf)
        assert code == 200 and claim["ok"]
        key = {"X_CSRF_Token": csrf, "X_Control_Key": claim["key"]}
        serial = curl("/api/state")[1]["unit_on_fixture"]["1"]
        assert curl("/api/start", {"units": {"1": serial}}, **key) == (200, {"ok": True})
        state = curl("/api/state")[1]
        assert state["state"] == "prompts" and state["prompts"][0]["texts"]["de"] == "Die Einheit einlegen"
        clock.t += 2.0                                       # the step has been on screen its settle time
        assert curl("/api/confirm", {"step": 0, "held_s": 1.5}, **key)[0] == 200
        while curl("/api/state")[1]["state"] == "running":
            pass
        state = curl("/api/state")[1]
        (unit,) = state["units"]
        assert (unit["serial"], unit["verdict"]) == (serial, "PASS"), unit["reason"]
        assert curl(unit["report"])[0] == 200
        assert curl("/api/units")[1][0]["serial"] == serial
        assert curl("/api/next", {}, **key) == (200, {"ok": True})
        assert curl("/api/state")[1]["state"] == "ready"


def test_only_the_screen_holding_control_acts_and_a_view_is_told_who_holds_it(tmp_path):
    with PanelThread(STATION, _prompt_recipe(tmp_path), tmp_path / "data") as p:
        p.control.clock = clock = SteppedClock()
        bench, view = ApiClient(p.url), ApiClient(p.url)
        serial = _on_fixture(bench)
        code, doc = view.call("/api/start", {"serial": serial})
        assert code == 403 and "claim it first" in doc["error"]
        assert bench.claim("OP1", "bench") == 200
        assert view.claim("SUP") == 409                         # held: only an explicit takeover
        code, doc = view.call("/api/start", {"serial": serial})
        assert code == 403 and "view: control is held by OP1 (bench)" in doc["error"]
        assert bench.call("/api/start", {"serial": serial})[0] == 200
        clock.t += 5.0
        for action, body in (("/api/confirm", {"step": 0, "held_s": 2.0}), ("/api/abort", {}), ("/api/cancel", {})):
            assert view.call(action, body)[0] == 403, action
        assert view.claim("SUP", takeover=True) == 409         # not while a unit is being placed
        assert bench.state()["state"] == "prompts" and p.sim.snapshot()["axes"]["azimuth"]["requests"] == 0
        assert bench.call("/api/cancel", {})[0] == 200
        assert bench.call("/api/start", {"serial": serial})[0] == 200
        clock.t += 5.0
        assert bench.call("/api/confirm", {"step": 0, "held_s": 2.0})[0] == 200
        assert bench.state()["state"] == "running"
        assert view.call("/api/abort", {})[0] == 403            # a view never stops the operator's unit
        assert view.claim("SUP", takeover=True) == 409
        s = bench.wait(_done, "the verdict")
        assert s["units"][0]["verdict"] == "PASS", s["units"][0]["reason"]
        assert view.claim("SUP", "supervisor", takeover=True) == 200
        assert bench.call("/api/start", {"serial": serial})[0] == 403      # its key is gone
        assert bench.state()["control"] == {**bench.state()["control"], "operator": "SUP", "held": True}
        assert view.call("/api/control/release", {})[0] == 200
        assert not view.state()["control"]["held"]
    journal = (tmp_path / "data" / "panel" / "control-SIM-01.jsonl").read_text().splitlines()
    events = [(e["event"], e["operator"]) for e in map(json.loads, journal)]
    assert events == [("claimed", "OP1"), ("taken over", "OP1"), ("claimed", "SUP"), ("released", "SUP")]
    assert bench.key not in "".join(journal) and view.key not in "".join(journal)


def test_a_scan_is_only_ever_a_serial_and_a_step_needs_its_settle_time_and_a_held_confirm(tmp_path):
    station = tmp_path / "station.toml"
    station.write_text(STATION.read_text().replace("serial_from_unit = true", "serial_from_unit = false"))
    with PanelThread(station, _prompt_recipe(tmp_path), tmp_path / "data") as p:
        p.control.clock = clock = SteppedClock()
        op = ApiClient(p.url)
        op.claim("OP1")
        code, doc = op.call("/api/start", {"serial": "SIM" + "0" * 197})     # a 200-character scan
        assert code == 400 and "1-64 letters" in doc["error"]
        assert op.call("/api/start", {"serial": ""})[0] == 400                 # an empty Enter starts nothing
        code, doc = op.call("/api/start", {"serial": None})
        assert code == 400 and "does not read serials from the unit" in doc["error"]
        assert op.state()["state"] == "ready" and not (tmp_path / "data" / "results.sqlite").exists()
        serial = _on_fixture(op)
        assert op.call("/api/start", {"serial": serial})[0] == 200
        code, doc = op.call("/api/confirm", {"step": 0, "held_s": 5.0})          # a scan's Enter, at once
        assert code == 409 and "only just come up" in doc["error"]
        clock.t += 30.0
        code, doc = op.call("/api/confirm", {"step": 0, "held_s": 0.05})         # a tap, not a hold
        assert code == 409 and "hold the confirm key" in doc["error"]
        assert op.call("/api/queue", {"serial": "SIM000099"})[0] == 200         # a scan during the prompts
        assert op.call("/api/queue", {"serial": "SIM" + "9" * 197})[0] == 400  # refused whole, never cut
        s = op.state()
        assert s["state"] == "prompts" and s["queued"] == ["SIM000099"]
        assert p.sim.snapshot()["axes"]["azimuth"]["requests"] == 0
        assert op.call("/api/cancel", {})[0] == 200


def test_a_drive_alarm_puts_the_station_down_until_a_technician_resets_it_then_the_next_unit_passes(
        tmp_path, monkeypatch):
    monkeypatch.setenv(PIN_ENV, "4711")
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        op = ApiClient(p.url)
        op.claim("OP1")
        p.sim.inject(parse_fault("alarm:azimuth"))
        assert op.call("/api/start", {"serial": _on_fixture(op)})[0] == 200
        s = op.wait(lambda s: _done(s) and s["down"] and s["down"]["checks"], "the station down")
        assert s["state"] == "down" and s["units"][0]["verdict"] == "ERROR"
        assert s["down"]["say"]["text"] == "call the technician: the turntable drive reports overload"
        assert s["down"]["say"]["key"] == "down.alarm" and "0x30" in s["down"]["detail"]
        assert any(not c["ok"] and "0x30" in c["detail"] for c in s["down"]["checks"])   # the doctor's view
        for action in ("/api/next", "/api/start"):
            code, doc = op.call(action, {"serial": "SIM000002"})
            assert code == 409 and "down" in doc["error"], action
        tech = ApiClient(p.url)
        assert tech.call("/api/technician/reset-alarms", {})[0] == 403
        code, doc = tech.call("/api/technician/sign-in", {"pin": "4711"})
        assert code == 200
        assert tech.call("/api/technician/sign-in", {"pin": "1234"})[0] == 403     # (its delay: after the right one)
        tech.technician = doc["key"]
        assert tech.call("/api/technician/reset-alarms", {})[0] == 200
        s = op.state()
        assert s["state"] == "ready" and s["down"] is None
        assert op.call("/api/start", {"serial": _on_fixture(op)})[0] == 200
        s = op.wait(_done, "the next unit's verdict")
        assert s["units"][0]["verdict"] == "PASS", s["units"][0]["reason"]


def test_an_estop_is_shown_as_such_and_clears_itself_when_released_at_the_fixture(tmp_path, monkeypatch):
    monkeypatch.setenv(PIN_ENV, "4711")
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        op = ApiClient(p.url)
        op.claim("OP1")
        p.sim.inject(parse_fault("estop"))
        assert op.call("/api/start", {"serial": _on_fixture(op)})[0] == 200
        s = op.wait(_done, "the verdict")
        assert s["state"] == "down" and s["units"][0]["verdict"] == "ABORTED"
        assert s["down"]["estop"] and s["down"]["say"]["text"] == "release the e-stop at the fixture"
        tech = ApiClient(p.url)
        tech.technician = tech.call("/api/technician/sign-in", {"pin": "4711"})[1]["key"]
        assert tech.call("/api/technician/reset-alarms", {})[0] == 200
        s = op.state()
        assert s["state"] == "down" and any("never resets it" in a for a in s["down"]["actions"])
        assert all(d["alarm_code"] == 0xE0 for d in p.sim.snapshot()["axes"].values())     # software never did
        p.sim.release_estop()                                   # the person at the fixture
        op.wait(lambda s: s["state"] == "ready", "ready once the e-stop is released")
