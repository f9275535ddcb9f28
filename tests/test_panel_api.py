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

pytestmark = pytest.mark.sim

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


@pytest.mark.slow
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
        assert curl("/api/arm", {"units": {"1": serial}}, **key)[0] == 200
        state = curl("/api/state")[1]
        assert state["state"] == "prompts" and state["prompts"][0]["texts"]["de"] == "Die Einheit einlegen"
        clock.t += 2.5                                       # the step's settle time, then F2 held 1.5 s
        assert curl("/api/confirm", {"step": 0, "held_s": 1.5}, **key)[0] == 200
        assert curl("/api/state")[1]["state"] == "armed"     # the last step is not a start
        clock.t += 2.5
        assert curl("/api/start", {"held_s": 1.5}, **key) == (200, {"ok": True})
        while curl("/api/state")[1]["state"] == "running":
            pass
        state = curl("/api/state")[1]
        (unit,) = state["units"]
        assert (unit["serial"], unit["verdict"]) == (serial, "PASS"), unit["reason"]
        assert curl(unit["report"])[0] == 200
        assert curl("/api/units")[1][0]["serial"] == serial
        clock.t += 2.5
        assert curl("/api/next", {"held_s": 1.5}, **key) == (200, {"ok": True})
        assert curl("/api/state")[1]["state"] == "ready"


def test_a_body_too_large_nested_too_deep_or_naming_a_huge_slot_is_refused_in_one_line(tmp_path):
    import urllib.error
    import urllib.request
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        op = ApiClient(p.url)
        op.claim("OP1")

        def raw(body: bytes) -> tuple[int, dict]:
            req = urllib.request.Request(op.url + "/api/arm", body, {"Content-Type": "application/json",
                                                                     "X-CSRF-Token": op.csrf, "X-Control-Key": op.key})
            try:
                with urllib.request.urlopen(req, timeout=30) as r:
                    return r.status, json.loads(r.read())
            except urllib.error.HTTPError as e:
                return e.code, json.loads(e.read() or b"{}")
        assert raw(b'{"serial": "' + b"A" * (1 << 20) + b'"}') == (413, {"error": "the body is over 64 KiB"})
        assert raw(b'{"a":' * 50000 + b"1" + b"}" * 50000)[0] == 413           # 350 kB: refused by its size
        assert raw(b'{"a":' * 10000 + b"1" + b"}" * 10000) == (400, {"error": "the body is not JSON"})
        code, doc = raw(json.dumps({"units": {"9" * 5000: "SIM000001"}}).encode())
        assert code == 413 or (code == 400 and "expected a slot number" in doc["error"]), doc
        code, doc = raw(json.dumps({"units": {"9" * 50: "SIM000001"}}).encode())
        assert code == 400 and "expected a slot number" in doc["error"], doc
        assert raw(json.dumps({"serial": " SIM000001"}).encode())[0] == 400     # a space: refused, as by run
        assert op.state()["state"] == "ready"                              # nothing armed, the panel still answers


@pytest.mark.slow
def test_only_the_screen_holding_control_acts_and_a_view_is_told_who_holds_it(tmp_path):
    with PanelThread(STATION, _prompt_recipe(tmp_path), tmp_path / "data") as p:
        p.control.clock = clock = SteppedClock()
        bench, view = ApiClient(p.url), ApiClient(p.url)
        serial = _on_fixture(bench)
        code, doc = view.call("/api/arm", {"serial": serial})
        assert code == 403 and "claim it first" in doc["error"]
        assert bench.claim("OP1", "bench") == 200
        assert view.claim("SUP") == 409                         # held: only an explicit takeover
        code, doc = view.call("/api/arm", {"serial": serial})
        assert code == 403 and "view: control is held by OP1 (bench)" in doc["error"]
        assert bench.call("/api/arm", {"serial": serial})[0] == 200
        clock.t += 5.0
        for action, body in (("/api/confirm", {"step": 0, "held_s": 2.0}), ("/api/abort", {}), ("/api/cancel", {})):
            assert view.call(action, body)[0] == 403, action
        assert view.claim("SUP", takeover=True) == 409         # not while a unit is being placed
        assert bench.state()["state"] == "prompts" and p.sim.snapshot()["axes"]["azimuth"]["writes"] == 0
        assert bench.call("/api/cancel", {})[0] == 200
        assert bench.call("/api/arm", {"serial": serial})[0] == 200
        clock.t += 5.0
        assert bench.call("/api/confirm", {"step": 0, "held_s": 2.0})[0] == 200
        clock.t += 5.0
        assert view.call("/api/start", {"held_s": 2.0})[0] == 403          # a view never starts it
        assert view.claim("SUP", takeover=True) == 409                     # nor takes it over armed
        assert bench.call("/api/start", {"held_s": 2.0})[0] == 200
        assert bench.state()["state"] == "running"
        assert view.call("/api/abort", {})[0] == 403            # a view never stops the operator's unit
        assert view.claim("SUP", takeover=True) == 409
        s = bench.wait(_done, "the verdict")
        assert s["units"][0]["verdict"] == "PASS", s["units"][0]["reason"]
        assert view.claim("SUP", "supervisor", takeover=True) == 200
        assert bench.call("/api/arm", {"serial": serial})[0] == 403        # its key is gone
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
        code, doc = op.call("/api/arm", {"serial": "SIM" + "0" * 197})       # a 200-character scan
        assert code == 400 and "1-64 letters" in doc["error"]
        assert op.call("/api/arm", {"serial": ""})[0] == 400                   # an empty Enter arms nothing
        code, doc = op.call("/api/arm", {"serial": None})
        assert code == 400 and "does not read serials from the unit" in doc["error"]
        assert op.state()["state"] == "ready" and not (tmp_path / "data" / "results.sqlite").exists()
        serial = _on_fixture(op)
        assert op.call("/api/arm", {"serial": serial})[0] == 200
        code, doc = op.call("/api/confirm", {"step": 0, "held_s": 5.0})          # a scan's Enter, at once
        assert code == 409 and "only just come up" in doc["error"]
        clock.t += 30.0
        code, doc = op.call("/api/confirm", {"step": 0, "held_s": 0.05})         # a tap, not a hold
        assert code == 409 and "hold the confirm key" in doc["error"]
        assert op.call("/api/queue", {"serial": "SIM000099"})[0] == 200         # a scan during the prompts
        assert op.call("/api/queue", {"serial": "SIM" + "9" * 197})[0] == 400  # refused whole, never cut
        s = op.state()
        assert s["state"] == "prompts" and s["queued"] == ["SIM000099"]
        assert p.sim.snapshot()["axes"]["azimuth"]["writes"] == 0
        assert op.call("/api/cancel", {})[0] == 200


def _at_rest(p) -> dict:
    """The axes as the simulator has them, but for the requests they answered (the panel's idle watch reads
    the drives twice a second: reads are not motion); their writes say whether anything was commanded."""
    return {n: {k: v for k, v in a.items() if k != "requests"} for n, a in p.sim.snapshot()["axes"].items()}


@pytest.mark.slow
def test_the_start_is_a_held_act_unless_the_station_names_a_remote_start_and_the_next_unit_is_one_too(tmp_path):
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        p.control.clock = clock = SteppedClock()
        op = ApiClient(p.url)
        op.claim("OP1")
        rest = _at_rest(p)
        assert op.call("/api/start", {"held_s": 5.0})[0] == 409                # nothing armed: nothing to start
        assert op.call("/api/arm", {"serial": _on_fixture(op)})[0] == 200       # the scan: a recipe without steps
        assert op.state()["state"] == "armed"
        for body, status, says in (({}, 409, "no remote start"), ({"held_s": 0.5}, 409, "hold the start key"),
                                   ({"held_s": "1.5"}, 400, "held_s"), ({"held_s": None}, 400, "held_s"),
                                   ({"held_s": 1.5}, 409, "only just come up"),
                                   ({"serial": "SIM000001", "held_s": 1.5}, 400, "/api/arm")):
            code, doc = op.call("/api/start", body)
            assert (code, says in doc["error"]) == (status, True), (body, doc)
        clock.t += 2.0                                          # settled, but a 1.5 s hold began before that
        assert "only just come up" in op.call("/api/start", {"held_s": 1.5})[1]["error"]
        assert _at_rest(p) == rest and op.state()["state"] == "armed"
        clock.t += 1.0
        assert op.call("/api/start", {"held_s": 1.5})[0] == 200
        s = op.wait(_done, "the verdict")
        assert s["units"][0]["verdict"] == "PASS", s["units"][0]["reason"]
        for body, says in (({}, "hold the next key"), ({"held_s": 0.2}, "hold the next key"),
                           ({"held_s": 1.5}, "only just come up")):
            code, doc = op.call("/api/next", body)
            assert (code, says in doc["error"]) == (409, True), (body, doc)
        clock.t += 3.0
        assert op.call("/api/next", {"held_s": 1.5})[0] == 200
        assert op.state()["state"] == "ready"                   # the next unit waits for its scan and start
    journal = (tmp_path / "data" / "panel" / "control-SIM-01.jsonl").read_text()
    assert "remote start" not in journal


def _polls(p, n: int = 2) -> None:
    """``n`` more of the panel's idle reads of the fixture (its inputs with them) have been made."""
    import time
    start, deadline = p.control.desk.truth.polls, time.monotonic() + 60.0
    while p.control.desk.truth.polls < start + n:
        assert time.monotonic() < deadline, "the idle watch stopped reading the fixture"
        time.sleep(0.05)


@pytest.mark.slow
def test_the_fixtures_start_button_held_starts_the_armed_unit_and_a_stuck_one_never_does(tmp_path):
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        p.control.clock = clock = SteppedClock()
        op = ApiClient(p.url)
        op.claim("OP1")
        rest = _at_rest(p)
        p.sim.set_input("start", True)                          # pressed (stuck, taped) before the unit is armed
        _polls(p)
        assert op.state()["state"] == "ready"                   # nothing armed: a button starts nothing
        assert op.call("/api/arm", {"serial": _on_fixture(op)})[0] == 200
        _polls(p)
        for step in (5.0, 1.5, 1.5):                            # held on and on, the screen long settled
            clock.t += step
            _polls(p)
        assert (op.state()["state"], _at_rest(p)) == ("armed", rest)     # held since before the screen: no start
        assert op.state()["fixture"]["inputs"]["start_pressed"] is True
        p.sim.set_input("start", False)                         # let go, then pressed anew
        _polls(p)
        p.sim.set_input("start", True)
        _polls(p)
        assert op.state()["state"] == "armed"                   # pressed, not yet held
        clock.t += 1.5
        s = op.wait(lambda s: s["state"] != "armed", "the start")
        p.sim.set_input("start", False)
        assert s["state"] in ("running", "done"), s
        s = op.wait(_done, "the verdict")
        assert s["units"][0]["verdict"] == "PASS", s["units"][0]["reason"]


@pytest.mark.slow
def test_a_remote_start_named_in_the_station_config_starts_at_once_and_is_recorded(tmp_path, caplog):
    import logging
    station = tmp_path / "station.toml"
    station.write_text(STATION.read_text().replace("serial_from_unit = true", "serial_from_unit = true\n"
                                                   "remote_start = true"))
    caplog.set_level(logging.INFO, logger="compass_eol.panel")
    with PanelThread(station, QUICK, tmp_path / "data") as p:
        p.control.clock = SteppedClock()                        # no settle time passes: a call, not a hand
        line = ApiClient(p.url)
        assert line.claim("LINE-CTRL", "line controller") == 200
        serial = _on_fixture(line)
        assert line.call("/api/start", {})[0] == 409             # nothing armed yet
        assert line.call("/api/arm", {"units": {"1": serial}})[0] == 200
        assert line.call("/api/start", {"held_s": 0.2})[0] == 409       # a hold given is a hold checked
        assert line.call("/api/start", {}) == (200, {"ok": True})
        s = line.wait(_done, "the verdict")
        assert s["units"][0]["verdict"] == "PASS", s["units"][0]["reason"]
        assert line.call("/api/next", {})[0] == 200              # the line controller takes the next unit
    (entry,) = [json.loads(x) for x in (tmp_path / "data" / "panel" / "control-SIM-01.jsonl").read_text()
                .splitlines() if '"remote start"' in x]
    assert (entry["operator"], entry["screen"], entry["units"]) == ("LINE-CTRL", "line controller", {"1": serial})
    assert any("remote start" in r.getMessage() and "LINE-CTRL" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("value", ['"yes"', "1"])
def test_a_remote_start_that_is_not_true_or_false_is_refused_naming_the_key(tmp_path, value):
    from compass_eol.stations.config import ConfigError, load_station
    station = tmp_path / "station.toml"
    station.write_text(STATION.read_text().replace("serial_from_unit = true", f"remote_start = {value}"))
    with pytest.raises(ConfigError, match="panel.remote_start"):
        load_station(station)


@pytest.mark.slow
def test_a_drive_alarm_puts_the_station_down_until_a_technician_resets_it_then_the_next_unit_passes(
        tmp_path, monkeypatch):
    monkeypatch.setenv(PIN_ENV, "4711")
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        op = ApiClient(p.url)
        op.claim("OP1")
        p.sim.inject(parse_fault("alarm:azimuth"))
        assert op.start_unit(_on_fixture(op))[0] == 200
        s = op.wait(lambda s: _done(s) and s["down"] and s["down"]["checks"], "the station down")
        assert s["state"] == "down" and s["units"][0]["verdict"] == "ERROR"
        assert s["down"]["say"]["text"] == "call the technician: the turntable drive reports overload"
        assert s["down"]["say"]["key"] == "down.alarm" and "0x30" in s["down"]["detail"]
        assert any(not c["ok"] and "0x30" in c["detail"] for c in s["down"]["checks"])   # the doctor's view
        for action in ("/api/next", "/api/arm"):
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
        assert op.start_unit(_on_fixture(op))[0] == 200
        s = op.wait(_done, "the next unit's verdict")
        assert s["units"][0]["verdict"] == "PASS", s["units"][0]["reason"]


@pytest.mark.slow
def test_an_estop_is_shown_as_such_and_clears_itself_when_released_at_the_fixture(tmp_path, monkeypatch):
    monkeypatch.setenv(PIN_ENV, "4711")
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        op = ApiClient(p.url)
        op.claim("OP1")
        assert op.start_unit(_on_fixture(op))[0] == 200
        op.wait(lambda s: s["state"] == "running", "the unit running")
        p.sim.inject(parse_fault("estop"))                      # while idle the idle watch finds it (no verdict)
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
        if op.wait(_ready_or_recovery, "ready, or the recovery offered")["state"] != "ready":
            op.wait(lambda s: op.call("/api/recover", {"held_s": 2.0})[0] == 200, "the held recovery taken")
        op.wait(lambda s: s["state"] == "ready", "ready once the e-stop is released")


def _ready_or_recovery(s: dict) -> bool:
    """Ready, or (the e-stop stopped the stage off level) the held recovery offered."""
    return s["state"] == "ready" or (s["state"] == "down" and s["down"]["recover"] is not None
                                     and not s["down"]["checking"])


def _reference_check_failed(s: dict) -> bool:
    return s["state"] == "down" and any(not c["ok"] and "reference" in c["device"].lower()
                                        for c in s["down"]["checks"])


def test_a_fixture_check_that_fails_after_the_estops_release_is_taken_again_until_it_passes(tmp_path):
    """The e-stop released while the reference's USB adapter is away (re-enumerating for 4 s): the check after
    the release fails on the reference, a later one finds it back, and the panel is ready by itself."""
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        op = ApiClient(p.url)
        op.claim("OP1")
        op.wait(lambda s: s["fixture"]["watching"] and s["fixture"]["polls"] >= 1, "the idle watch reading")
        p.sim.inject(parse_fault("estop"))
        op.wait(lambda s: s["state"] == "down" and s["down"]["estop"], "the e-stop")
        p.sim.inject(parse_fault("replug:reference:4"))
        p.sim.release_estop()
        op.wait(_reference_check_failed, "a fixture check failing on the reference")
        op.wait(lambda s: s["state"] == "ready", "ready once a later check finds the reference")


def _place(client: ApiClient, serial: str) -> int:
    """The unit's serial scanned: its steps come up (nothing moves)."""
    return client.call("/api/arm", {"serial": serial})[0]


def _start_held(client: ApiClient, clock: SteppedClock) -> int:
    """The start act, held past its settle time (the last step confirmed: the start is armed)."""
    clock.t += 5.0
    return client.call("/api/start", {"held_s": 2.0})[0]


def _safe(p) -> bool:
    axes = p.sim.snapshot()["axes"]
    return not any(a["moving"] for a in axes.values()) and all(abs(axes[a]["position_deg"]) < 0.1
                                                               for a in ("pitch", "roll"))


def test_a_screen_that_stops_renewing_loses_control_after_its_lease_in_the_steps_and_while_running(tmp_path):
    with PanelThread(STATION, _prompt_recipe(tmp_path), tmp_path / "data") as p:
        p.control.clock = clock = SteppedClock()             # the lease and the settle time on one test clock
        bench, sup = ApiClient(p.url), ApiClient(p.url)
        lease = bench.state()["header"]["control_lease_s"]
        assert lease == 15.0                                  # [panel] control_lease_s's default
        assert bench.claim("OP1", "bench-aaaa") == 200
        serial = _on_fixture(bench)
        assert _place(bench, serial) == 200
        clock.t += lease - 1
        assert bench.call("/api/control/renew", {}) == (200, {"ok": True, "lease_s": lease})
        clock.t += lease - 1                                  # renewed: still its screen
        assert sup.claim("SUP", "bench-bbbb", takeover=True) == 409
        assert not sup.state()["control"]["lapsed"]
        clock.t += 2                                          # the bench went silent past its lease (tab closed)
        assert sup.state()["control"]["lapsed"]
        code, doc = sup.call("/api/control/claim", {"operator": "", "screen": "bench-bbbb", "takeover": True})
        assert code == 400 and "operator id" in doc["error"]  # a unit in progress: who takes it over, recorded
        assert sup.claim("SUP", "bench-bbbb", takeover=True) == 200
        assert sup.state()["state"] == "prompts"               # taking over moved nothing and cancelled nothing
        assert p.sim.snapshot()["axes"]["azimuth"]["writes"] == 0
        assert bench.call("/api/cancel", {})[0] == 403 and bench.call("/api/control/renew", {})[0] == 403
        assert sup.call("/api/cancel", {})[0] == 200
        assert _place(sup, serial) == 200
        clock.t += 5.0
        assert sup.call("/api/confirm", {"step": 0, "held_s": 2.0})[0] == 200
        assert _start_held(sup, clock) == 200
        sup.wait(lambda s: s["run"].get("phase") == "calibration", "calibration running")
        assert bench.claim("OP1", "bench-cccc", takeover=True) == 409      # sup's lease is live
        clock.t += lease + 1                                  # sup's screen gone while its unit runs
        assert bench.claim("OP1", "bench-cccc", takeover=True) == 200
        assert bench.state()["state"] == "running"            # the run goes on until the new holder decides
        assert sup.call("/api/abort", {})[0] == 403
        assert bench.call("/api/abort", {})[0] == 200
        s = bench.wait(_done, "the aborted verdict")
        assert s["units"][0]["verdict"] == "ABORTED" and _safe(p)
    journal = [json.loads(line) for line in (tmp_path / "data" / "panel" / "control-SIM-01.jsonl").read_text()
               .splitlines()]
    taken = [e for e in journal if e["event"] == "taken over"]
    assert [(e["screen"], e["by_screen"], e["by"], e["phase"], e["lapsed"]) for e in taken] == [
        ("bench-aaaa", "bench-bbbb", "SUP", "prompts", True), ("bench-bbbb", "bench-cccc", "OP1", "running", True)]


@pytest.mark.slow
def test_the_record_names_who_started_the_unit_after_a_takeover_of_its_armed_start(tmp_path):
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        p.control.clock = clock = SteppedClock()
        bench, sup = ApiClient(p.url), ApiClient(p.url)
        assert bench.claim("OPA", "bench-aaaa") == 200
        assert _place(bench, _on_fixture(bench)) == 200           # armed, then the bench went silent
        clock.t += bench.state()["header"]["control_lease_s"] + 1
        assert sup.claim("OPB", "bench-bbbb", takeover=True) == 200
        assert _start_held(sup, clock) == 200                      # OPB's start act, on OPA's armed unit
        s = sup.wait(_done, "the verdict")
        assert s["units"][0]["verdict"] == "PASS", s["units"][0]["reason"]
    (record,) = (tmp_path / "data").glob("SIM*/*/record.json")
    assert json.loads(record.read_text())["operator"] == "OPB"


def test_a_takeover_of_a_live_screen_between_units_names_who_takes_over_and_is_recorded(tmp_path):
    station = tmp_path / "station.toml"
    station.write_text(STATION.read_text().replace("serial_from_unit = true",
                                                   "serial_from_unit = true\ncontrol_lease_s = 40"))
    with PanelThread(station, QUICK, tmp_path / "data") as p:
        p.control.clock = clock = SteppedClock()
        bench, sup = ApiClient(p.url), ApiClient(p.url)
        assert bench.state()["header"]["control_lease_s"] == 40.0
        assert bench.claim("OP1", "bench-aaaa") == 200
        clock.t += 39.0                                       # live, and between units
        code, doc = sup.call("/api/control/claim", {"operator": " ", "screen": "bench-bbbb", "takeover": True})
        assert code == 400 and "operator id" in doc["error"]
        assert sup.claim("SUP", "bench-bbbb", takeover=True) == 200
        assert bench.call("/api/control/renew", {})[0] == 403        # its screen is a view now
    (taken,) = [json.loads(line) for line in (tmp_path / "data" / "panel" / "control-SIM-01.jsonl").read_text()
                .splitlines() if '"taken over"' in line]
    assert (taken["screen"], taken["by"], taken["by_screen"], taken["phase"], taken["lapsed"]) == (
        "bench-aaaa", "SUP", "bench-bbbb", "ready", False)


@pytest.mark.parametrize("value", ["0", "1.5", "-3", "1e9", '"15"'])
def test_a_control_lease_out_of_range_is_refused_naming_the_key(tmp_path, value):
    from compass_eol.stations.config import ConfigError, load_station
    station = tmp_path / "station.toml"
    station.write_text(STATION.read_text().replace("serial_from_unit = true", f"control_lease_s = {value}"))
    with pytest.raises(ConfigError, match=r"panel\.control_lease_s: (.* is outside \[2\.0, 3600\.0\]|expected float)"):
        load_station(station)
