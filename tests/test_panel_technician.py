"""The technician's access to a station that is down (issue 33): a PIN that cannot be guessed (a doubling
delay per client, a lockout of the station), a session that ends (sign-out, the next ready, idle), every
act recorded in the store and listed by `results events`, and one owner of the fixture's ports. On the
simulated station over real sockets; the access's clock is the panel's, stepped by the test."""

from __future__ import annotations

import http.client
import json
import logging
import threading
from pathlib import Path
from urllib.parse import urlsplit

import pytest

from compass_eol.panel.down import PIN_ENV
from compass_eol.panel.harness import ApiClient, PanelThread
from compass_eol.results.store import SqliteStore
from compass_eol.stations.attention import Attention, Need

from .helpers import SteppedClock, el, wait_until

pytestmark = pytest.mark.sim

ROOT = Path(__file__).resolve().parents[1]
STATION = ROOT / "compass_eol" / "stations" / "sim.toml"
QUICK = ROOT / "compass_eol" / "recipes" / "quick.toml"
PIN = "Kx7Qp42"
ALARM = Attention(Need.DRIVE_ALARM, "azimuth axis (device 1)", "drive alarm 0x30 (overload)", 0x30)


def _station(tmp_path, panel: str = "", results: str = "") -> Path:
    """sim.toml with more [panel] and [results] keys."""
    text = STATION.read_text().replace("serial_from_unit = true", "serial_from_unit = true\n" + panel)
    text = text.replace('store = "results.sqlite"', 'store = "results.sqlite"\n' + results)
    p = tmp_path / "station.toml"
    p.write_text(text)
    return p


def _sign_in(p: PanelThread, pin: str, source: str = "127.0.0.1", screen: str = "") -> tuple[int, dict, dict]:
    """POST /api/technician/sign-in from ``source`` (another loopback address: another client)."""
    u = urlsplit(p.url)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=30, source_address=(source, 0))
    csrf = json.loads(p.get("/api/session"))["csrf"]
    headers = {"Content-Type": "application/json", "X-CSRF-Token": csrf, "Host": u.netloc}
    if screen:
        headers["X-Screen"] = screen
    try:
        conn.request("POST", "/api/technician/sign-in", json.dumps({"pin": pin}), headers)
        r = conn.getresponse()
        return r.status, json.loads(r.read() or b"{}"), {k.lower(): v for k, v in r.getheaders()}
    finally:
        conn.close()


def _go_down(p: PanelThread) -> None:
    """The station down as a drive alarm at the end of a run would put it (its down check starts)."""
    p.on_loop(lambda: p.control.desk.go_down(ALARM))
    wait_until(lambda: p.control.desk.down is not None and not p.control.desk.down.checking and
               p.control.desk.down.checks, "the down check")


def test_twenty_wrong_pins_end_in_a_lockout_and_the_right_pin_is_refused_until_it_ends(tmp_path, monkeypatch):
    monkeypatch.setenv(PIN_ENV, PIN)
    with PanelThread(_station(tmp_path, "technician_lockout_after = 20\ntechnician_lockout_s = 300"), QUICK,
                     tmp_path / "data") as p:
        p.control.clock = clock = SteppedClock()
        delays = []
        for i in range(19):
            code, doc, _ = _sign_in(p, f"wrong{i}")
            assert code == 403 and "wrong technician PIN" in doc["error"], doc
            delays.append(doc["retry_after_s"])
            clock.t += doc["retry_after_s"]             # each after its delay: the lockout counts wrong PINs
        assert delays == [min(2.0 ** i, 300.0) for i in range(19)]
        code, doc, headers = _sign_in(p, "wrong19")
        assert code == 423 and doc["retry_after_s"] == 300.0 and headers["retry-after"] == "300"
        code, doc, _ = _sign_in(p, PIN)                 # the 21st, right
        assert code == 423 and "locked" in doc["error"] and doc["retry_after_s"] == 300.0
        clock.t += 299.0
        code, doc, _ = _sign_in(p, PIN, source="127.0.0.9")     # from any client
        assert code == 423 and doc["retry_after_s"] == 1.0
        clock.t += 1.0
        code, doc, _ = _sign_in(p, PIN)
        assert code == 200 and doc["key"]


def test_a_lockout_and_the_wrong_pins_in_a_row_outlive_a_restart_of_the_panel(tmp_path, monkeypatch):
    monkeypatch.setenv(PIN_ENV, PIN)
    station = _station(tmp_path, "technician_lockout_after = 3\ntechnician_lockout_s = 600")
    with PanelThread(station, QUICK, tmp_path / "data") as p:
        p.control.clock = clock = SteppedClock()
        for i in range(2):
            clock.t += _sign_in(p, f"wrong{i}")[1]["retry_after_s"]
    with PanelThread(station, QUICK, tmp_path / "data") as p:        # restarted (a crash, systemd): 2 in a row
        code, doc, _ = _sign_in(p, "wrong2")
        assert code == 423 and doc["retry_after_s"] == 600.0, doc      # the third wrong PIN locks
    with PanelThread(station, QUICK, tmp_path / "data") as p:        # restarted again, inside the lockout
        code, doc, _ = _sign_in(p, PIN)
        assert code == 423 and 0 < doc["retry_after_s"] <= 600.0, doc  # the right PIN still refused
    db = SqliteStore(tmp_path / "data" / "results.sqlite", create=False)
    try:                                                              # restarts are no way round it: one lockout
        assert [e["kind"] for e in db.station_events("SIM-01")] == ["wrong-pin"] * 3 + ["lockout"]
    finally:
        db.close()


def test_the_delay_doubles_per_client_and_a_sign_in_inside_it_is_refused_429_even_with_the_right_pin(
        tmp_path, monkeypatch):
    monkeypatch.setenv(PIN_ENV, PIN)
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        p.control.clock = clock = SteppedClock()
        assert _sign_in(p, "wrong")[1]["retry_after_s"] == 1.0
        clock.t += 0.5
        code, doc, headers = _sign_in(p, PIN)
        assert (code, doc["retry_after_s"], headers["retry-after"]) == (429, 0.5, "1"), doc
        assert _sign_in(p, "wrong", source="127.0.0.2")[0] == 403          # another client: its own delay
        clock.t += 0.5
        assert _sign_in(p, "wrong")[1]["retry_after_s"] == 2.0
        clock.t += 1.5
        code, doc, _ = _sign_in(p, PIN)
        assert code == 429 and doc["retry_after_s"] == 0.5 and "too soon" in doc["error"]
        clock.t += 0.5
        assert _sign_in(p, "wrong")[1]["retry_after_s"] == 4.0
        clock.t += 4.0
        # the station's fifth wrong PIN in a row (default technician_lockout_after = 5), from a third client
        code, doc, _ = _sign_in(p, "wrong", source="127.0.0.3")
        assert code == 423 and doc["retry_after_s"] == 300.0               # the station's lockout, not a client's
        assert _sign_in(p, PIN, source="127.0.0.5")[0] == 423


def test_a_session_ends_at_sign_out_after_the_idle_time_and_at_the_next_ready(tmp_path, monkeypatch):
    monkeypatch.setenv(PIN_ENV, PIN)
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        p.control.clock = clock = SteppedClock()
        _go_down(p)
        a, b, c, d = (ApiClient(p.url) for _ in range(4))
        for t in (a, b, c, d):
            t.technician = _sign_in(p, PIN)[1]["key"]
        assert a.call("/api/technician/sign-out", {}) == (200, {"ok": True})
        code, doc = a.call("/api/technician/check", {})
        assert code == 403 and "sign in" in doc["error"]
        assert a.call("/api/technician/sign-out", {}) == (200, {"ok": True})     # nothing left to end
        clock.t += 599.0
        assert c.call("/api/technician/check", {}, timeout_s=120)[0] == 200 and c.state()["state"] == "ready"
        assert d.call("/api/technician/check", {})[0] == 403                     # ended with the down state
        _go_down(p)                                                              # the next station-down
        assert c.call("/api/technician/check", {})[0] == 403
        b.technician = _sign_in(p, PIN)[1]["key"]
        clock.t += 600.5                                                         # idle past technician_idle_s
        code, doc = b.call("/api/technician/check", {})
        assert code == 403 and "idle" in doc["error"] and b.state()["state"] == "down"


def _acts(p: PanelThread) -> None:
    """One of each technician act: a wrong PIN, a sign-in, a reset (and its check), a check, a sign-out, a
    lockout; every session ends at the ready."""
    clock = p.control.clock
    assert _sign_in(p, "Wrong9")[0] == 403
    clock.t += 1.0
    tech = ApiClient(p.url)
    _go_down(p)
    tech.technician = _sign_in(p, PIN, screen="bench 2")[1]["key"]
    assert tech.call("/api/technician/reset-alarms", {}, timeout_s=120)[0] == 200
    assert tech.state()["state"] == "ready"
    _go_down(p)
    tech.technician = _sign_in(p, PIN)[1]["key"]
    assert tech.call("/api/technician/sign-out", {})[0] == 200
    tech.technician = _sign_in(p, PIN)[1]["key"]
    assert tech.call("/api/technician/check", {}, timeout_s=120)[0] == 200
    assert _sign_in(p, "Wrong9")[0] == 403
    clock.t += 1.0
    assert _sign_in(p, "Wrong9", source="127.0.0.2")[0] == 423


EXPECTED = [("wrong-pin", "refused"), ("sign-in", "ok"), ("reset", "done"), ("sign-out", "station ready"),
            ("check", "ready"), ("sign-in", "ok"), ("sign-out", "signed out"), ("sign-in", "ok"),
            ("sign-out", "station ready"), ("check", "ready"), ("wrong-pin", "refused"), ("wrong-pin", "refused"),
            ("lockout", "locked")]


def _listed(store: str, *args) -> str:
    from compass_eol.cli import main as cli
    import contextlib
    import io
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert cli(["results", "--store", store, "events", *args]) == 0
    return out.getvalue()


@pytest.mark.parametrize("where", ["sqlite", "postgresql"])
def test_every_technician_act_is_recorded_and_listed_by_results_events(tmp_path, monkeypatch, caplog, request,
                                                                     where):
    monkeypatch.setenv(PIN_ENV, PIN)
    line = ""
    if where == "postgresql":
        line = request.getfixturevalue("pg_url")[0]
    station = _station(tmp_path, "technician_lockout_after = 2", f'line_store = "{line}"' if line else "")
    caplog.set_level(logging.INFO, logger="compass_eol.panel.technician")
    with PanelThread(station, QUICK, tmp_path / "data") as p:
        p.control.clock = SteppedClock()
        _acts(p)
        wait_until(lambda: not p.control.desk.events.pending, "every station event written")
        local = str(p.control.cfg.store_path)
    for store in [local] + ([line] if line else []):
        rows = [json.loads(x) for x in _listed(store, "--json").splitlines()]
        got = [(r["kind"], r["outcome"]) for r in rows]
        # a reset's own check and the ready's sign-out are one instant apart: the order within it may vary
        assert sorted(got) == sorted(EXPECTED) and got[:2] == EXPECTED[:2] and got[-1] == EXPECTED[-1], got
        assert {r["station_id"] for r in rows} == {"SIM-01"}
        assert rows[1]["screen"] == "127.0.0.1 (bench 2)" and rows[-1]["screen"] == "127.0.0.2"
        assert [r.get("delay_s") for r in rows if r["kind"] == "wrong-pin"] == [1.0, 1.0, None]
        assert next(r for r in rows if r["kind"] == "lockout")["for_s"] == 300.0
        assert PIN not in json.dumps(rows) and "Wrong9" not in json.dumps(rows)       # never a PIN
        table = _listed(store, "--kind", "lockout", "--station-id", "SIM-01")
        assert "lockout" in table and "sign-in" not in table and table.endswith("1 event(s), oldest first\n")
        assert _listed(store, "--since", "2999-01-01").endswith("0 event(s), oldest first\n")
    logged = [r.getMessage() for r in caplog.records if r.name == "compass_eol.panel.technician"]
    assert sum(m.startswith("technician ") for m in logged) == len(EXPECTED) and PIN not in "".join(logged)


def test_a_store_that_fails_costs_a_warning_never_the_act(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv(PIN_ENV, PIN)
    station = _station(tmp_path, results='line_store = "postgresql://root@127.0.0.1:1/test"')   # nobody there
    caplog.set_level(logging.INFO, logger="compass_eol.panel.technician")
    with PanelThread(station, QUICK, tmp_path / "data") as p:
        p.control.clock = SteppedClock()
        _go_down(p)
        tech = ApiClient(p.url)
        tech.technician = _sign_in(p, PIN)[1]["key"]
        assert tech.call("/api/technician/check", {}, timeout_s=120)[0] == 200
        assert tech.state()["state"] == "ready"
        wait_until(lambda: not p.control.desk.events.pending, "every station event tried")
        rows = SqliteStore(p.control.cfg.store_path).station_events()
    assert sorted(r["kind"] for r in rows) == ["check", "sign-in", "sign-out"]
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING and
              r.name == "compass_eol.panel.technician"]
    assert len(warned) == 3 and all("not recorded: postgresql://root@127.0.0.1:1/test" in w for w in warned)


def test_a_reset_right_after_going_down_waits_for_the_down_check_instead_of_a_false_port_lock(
        tmp_path, monkeypatch):
    """The down check holds the reference port (held there by the test); the technician's reset comes in:
    it waits for the check, then resets and checks, and the station is ready (no "could not exclusively
    lock port")."""
    from compass_eol.stations import service
    held, release, calls = threading.Event(), threading.Event(), []
    real = service.reference

    def reference_held_by_the_down_check(fixture):
        out = real(fixture)                 # the port open, exclusively
        calls.append(1)
        if len(calls) == 1:
            held.set()
            release.wait(60.0)
        return out

    monkeypatch.setattr(service, "reference", reference_held_by_the_down_check)
    monkeypatch.setenv(PIN_ENV, PIN)
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        tech = ApiClient(p.url)
        tech.technician = _sign_in(p, PIN)[1]["key"]
        p.on_loop(lambda: p.control.desk.go_down(ALARM))
        assert held.wait(60.0), "the down check never reached the reference"
        answer = []
        t = threading.Thread(target=lambda: answer.append(tech.call("/api/technician/reset-alarms", {},
                                                                    timeout_s=120)))
        t.start()
        try:
            wait_until(lambda: p.control.desk.ports.waiting == 1 or not t.is_alive(), "the reset asked")
        finally:
            release.set()
            t.join(120.0)
        s = tech.state()
        assert answer == [(200, {"ok": True})]
        assert s["state"] == "ready", [c for c in (s["down"] or {}).get("checks", []) if not c["ok"]]
        assert len(calls) == 2                               # the down check's and the reset's own, one after the other


def test_the_technician_screen_says_when_to_try_again_and_signs_out(tmp_path, monkeypatch, browser):
    from compass_eol.panel.pagedriver import state_is, wait
    monkeypatch.setenv(PIN_ENV, PIN)
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        p.control.clock = clock = SteppedClock()
        _go_down(p)
        d = browser()
        d.get(p.url)
        wait(d, state_is("down"), "the station down")
        el(d, "tech").find_element("tag name", "summary").click()
        el(d, "tech-pin").send_keys("Wrong9\n")
        wait(d, lambda d: el(d, "tech-msg").text == "Wrong PIN: try again in 1 s", "the wrong PIN's delay")
        el(d, "tech-pin").send_keys(PIN + "\n")
        wait(d, lambda d: el(d, "tech-msg").text == "Too soon after a wrong PIN: try again in 1 s", "the 429")
        clock.t += 1.0
        el(d, "tech-pin").send_keys(PIN + "\n")
        wait(d, lambda d: el(d, "tech-sign-out").is_displayed(), "the technician's tools")
        assert len(p.control.desk.technician.sessions) == 1
        el(d, "tech-sign-out").click()
        wait(d, lambda d: el(d, "tech-pin").is_displayed(), "the sign-in form again")
        assert p.control.desk.technician.sessions == {}


@pytest.mark.parametrize("line", ["technician_lockout_after = 0", "technician_lockout_s = -1",
                                  "technician_idle_s = 1", 'technician_idle_s = "600"'])
def test_a_technician_setting_out_of_range_is_refused_naming_the_key(tmp_path, line):
    from compass_eol.stations.config import ConfigError, load_station
    with pytest.raises(ConfigError, match=f"panel.{line.split()[0]}"):
        load_station(_station(tmp_path, line))
