"""One controlling screen in a real headless Chromium, on the simulated station: a closed controlling tab
loses control after its lease and another tab takes over; each tab has its own name in the journal; the
open page reconnects by itself after the panel process stops (SIGTERM) or dies (SIGKILL) and runs again,
and works without a reload; two panels on one host keep their own cookie. Waits are on what the page shows,
bounded only so that a broken panel fails instead of hanging."""

from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from compass_eol.panel.harness import PanelThread
from compass_eol.panel.pagedriver import ENTER, ESCAPE, claim as _claim, confirm_step as _confirm_step
from compass_eol.panel.pagedriver import js as _js, key as _key, start_motion as _start_motion, state_is as _state_is
from compass_eol.panel.pagedriver import type_serial as _type_serial, wait as _wait

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[1]
STATION = ROOT / "compass_eol" / "stations" / "sim.toml"
QUICK = ROOT / "compass_eol" / "recipes" / "quick.toml"
CLI = [sys.executable, "-m", "compass_eol"]
#: A lease short enough for a test to see it lapse (the default is 15 s).
LEASE_S = 3


def _el(d, id_):
    return d.find_element("id", id_)


def _short_lease(tmp_path) -> tuple[Path, Path]:
    """sim.toml with a short control lease, and the quick recipe with one operator step."""
    station = tmp_path / "station.toml"
    station.write_text(STATION.read_text().replace("serial_from_unit = true",
                                                   f"serial_from_unit = true\ncontrol_lease_s = {LEASE_S}"))
    recipe = tmp_path / "quick_step.toml"
    recipe.write_text(QUICK.read_text() + '\n[[prompts]]\ntext = "Place the unit"\n')
    return station, recipe


def _journal(data: Path) -> list[dict]:
    return [json.loads(line) for line in (data / "panel" / "control-SIM-01.jsonl").read_text().splitlines()]


def _positions(p) -> dict:
    return {n: round(a["position_deg"], 3) for n, a in p.sim.snapshot()["axes"].items()}


def _safe(p) -> bool:
    axes = p.sim.snapshot()["axes"]
    return not any(a["moving"] for a in axes.values()) and all(abs(axes[a]["position_deg"]) < 0.1
                                                               for a in ("pitch", "roll"))


@pytest.mark.parametrize("phase", ["prompts", "running"])
def test_a_closed_controlling_tab_loses_control_after_its_lease_and_another_tab_takes_over_and_stops_it(
        tmp_path, browser, phase):
    station, recipe = _short_lease(tmp_path)
    with PanelThread(station, recipe, tmp_path / "data", time_scale=4.0) as p:
        d = browser()
        d.get(p.url)
        bench = d.current_window_handle
        _claim(d, "op-7")
        _type_serial(d, "SIM000001")
        _wait(d, _state_is("prompts"), "the operator step")
        placed = _positions(p)
        if phase == "running":
            _confirm_step(d)
            _start_motion(d)
            _wait(d, lambda d: _el(d, "run-phase").text == "calibration" or not _state_is("running")(d),
                  "calibration running")
            assert _state_is("running")(d), _el(d, "done-reason").text
        d.switch_to.new_window("tab")                          # the supervisor's tab in the same browser
        d.get(p.url)
        _wait(d, _state_is(phase), "the unit on the second tab")
        d.switch_to.window(bench)
        d.close()                                              # the bench's tab is gone: nobody renews its lease
        d.switch_to.window(d.window_handles[0])
        _wait(d, lambda d: _el(d, "takeover").is_displayed(), "the take-over offered once the lease is over", 60)
        assert "gone silent" in _el(d, "seat-text").text and _state_is(phase)(d)
        _el(d, "takeover").click()
        assert _el(d, "claim-operator").get_attribute("value") == ""       # who takes over: asked, not assumed
        _el(d, "claim-operator").send_keys("sup-1" + ENTER)
        _wait(d, lambda d: _el(d, "seat").get_attribute("data-mine") == "1", "control of the station")
        assert _state_is(phase)(d)                             # taking over neither started nor stopped anything
        _js(d, "document.getElementById('history').focus()")
        _key(d, ESCAPE)                                        # the new holder cancels the steps / aborts the run
        if phase == "prompts":
            _wait(d, _state_is("ready"), "the steps cancelled")
            assert _positions(p) == placed and _safe(p)        # nothing moved
        else:
            _wait(d, _state_is("done"), "the verdict")
            assert _el(d, "verdict").text == "ABORTED" and _safe(p)
    journal = _journal(tmp_path / "data")
    claimed = [e["screen"] for e in journal if e["event"] == "claimed"]
    assert len(claimed) == 2 and claimed[0] != claimed[1], claimed          # two tabs, two names
    assert all(re.fullmatch(r"bench-[0-9a-f]{4}", s) for s in claimed), claimed
    (taken,) = [e for e in journal if e["event"] == "taken over"]
    assert (taken["operator"], taken["screen"], taken["by"], taken["by_screen"], taken["phase"], taken["lapsed"]) \
        == ("op-7", claimed[0], "sup-1", claimed[1], phase, True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _panel_process(tmp_path, port: int) -> subprocess.Popen:
    """``compass-eol panel --station sim --recipe quick`` on ``port``, once it listens."""
    url_file = tmp_path / "url.txt"
    url_file.unlink(missing_ok=True)                           # a killed panel leaves its URL file behind
    proc = subprocess.Popen([*CLI, "panel", "--station", "sim", "--recipe", "quick", "--bind", f"127.0.0.1:{port}",
                             "--url-file", str(url_file), "--data-dir", str(tmp_path / "data"), "--time-scale", "20"],
                            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not url_file.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"the panel did not start: {proc.communicate()[1]}")
        time.sleep(0.05)
    return proc


def _link(d) -> str:
    return _el(d, "link").get_attribute("class")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
@pytest.mark.slow
def test_the_open_page_reconnects_after_the_panel_restarts_and_takes_control_and_starts_without_a_reload(
        tmp_path, browser, sig):
    port = _free_port()
    proc = _panel_process(tmp_path, port)
    try:
        d = browser()
        d.get(f"http://127.0.0.1:{port}/")
        _claim(d, "op-7")
        _js(d, "window.sameDocument = true")                   # gone if anything reloads the page
        proc.send_signal(sig)
        proc.wait(60)
        _wait(d, lambda d: "down" in _link(d), "the link down", 30)
        if sig == signal.SIGTERM:
            assert "reconnects by itself" in _el(d, "lost").text
        proc = _panel_process(tmp_path, port)                  # the same port, a new process: a new CSRF value
        _wait(d, lambda d: "up" in _link(d) and _el(d, "claim").is_displayed(), "the page reconnected, a view", 60)
        assert _js(d, "window.sameDocument") is True and _el(d, "lost").get_attribute("hidden") is not None
        assert _el(d, "seat").get_attribute("data-mine") == ""              # its old key died with the old process
        assert "restarted" in _el(d, "seat-note").text
        _claim(d, "op-7")
        _type_serial(d, "SIM000001")
        _start_motion(d)
        _wait(d, _state_is("running"), "the unit running")
        assert _js(d, "window.sameDocument") is True
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()


@pytest.mark.slow
def test_two_panels_on_one_host_keep_their_own_cookie_in_one_browser(tmp_path, browser):
    with PanelThread(STATION, QUICK, tmp_path / "a", bind="0.0.0.0:0") as a, \
            PanelThread(STATION, QUICK, tmp_path / "b", bind="0.0.0.0:0") as b:
        base = {p: f"http://127.0.0.1:{p.sock.getsockname()[1]}/" for p in (a, b)}
        d = browser()
        for p in (a, b):                                       # each opened once with its token: its cookie set
            d.get(base[p] + "?token=" + p.access.token)
            _wait(d, _state_is("ready"), "the panel opened with its token")
        for p in (a, b, a):                                    # then each again by its plain URL
            d.get(base[p])
            _wait(d, _state_is("ready"), f"the panel on {base[p]} opened by its own cookie", 30)
        names = sorted(c["name"] for c in d.get_cookies())
        assert names == sorted(p.access.cookie_name(p.sock.getsockname()[1]) for p in (a, b)), names


@pytest.mark.slow
def test_a_page_whose_panel_comes_back_with_a_new_token_says_to_open_its_token_url_again(
        tmp_path, browser, monkeypatch):
    monkeypatch.delenv("COMPASS_EOL_PANEL_TOKEN", raising=False)      # each start generates its own token
    port = _free_port()
    d = browser()
    with PanelThread(STATION, QUICK, tmp_path / "data", bind=f"0.0.0.0:{port}") as p:
        d.get(f"http://127.0.0.1:{port}/?token={p.access.token}")
        _wait(d, _state_is("ready"), "the panel opened with its token")
    with PanelThread(STATION, QUICK, tmp_path / "data", bind=f"0.0.0.0:{port}") as p:
        _wait(d, lambda d: "?token=" in _el(d, "lost").text, "the page saying its token is stale", 60)
        assert "down" in _link(d)
        d.get(f"http://127.0.0.1:{port}/?token={p.access.token}")
        _wait(d, lambda d: _state_is("ready")(d) and "up" in _link(d), "the panel again with the new token")
