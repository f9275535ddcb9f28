"""The operator panel in a real headless Chromium (Debian's, through chromium-driver), on the simulated
station: what the operator does and sees. Waits are on what the page shows, bounded only so that a broken
panel fails instead of hanging."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from compass_eol.panel.harness import PanelThread
from compass_eol.panel.pagedriver import ENTER, ESCAPE, F2, claim as _claim, confirm_step as _confirm_step, key as _key
from compass_eol.panel.pagedriver import next_unit as _next_unit, scan as _scan, start_motion as _start_motion
from compass_eol.panel.pagedriver import state_is as _state_is, type_serial as _type_serial, wait as _wait
from compass_eol.panel.pagedriver import ready_after_estop_release, recover_stage

from .helpers import el, fixture_state

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[1]
STATION = ROOT / "compass_eol" / "stations" / "sim.toml"
QUICK = ROOT / "compass_eol" / "recipes" / "quick.toml"
SIM4 = ROOT / "compass_eol" / "stations" / "sim4.toml"
#: A prompt whose text looks like markup: the page must show it as text.
MARKUP = 'Place the unit, connector <b>left</b> <img src=x onerror="document.title=1">'


def _recipe(tmp_path) -> Path:
    pic = tmp_path / "pictures"
    pic.mkdir()
    (pic / "place.svg").write_text((ROOT / "compass_eol" / "recipes" / "pictures" / "place_unit.svg").read_text())
    r = tmp_path / "quick_prompts.toml"
    r.write_text(QUICK.read_text() + f'\n[[prompts]]\ntext = {json.dumps(MARKUP)}\npicture = "pictures/place.svg"\n')
    return r


#: A start sent by the page's own code path (its CSRF value and this screen's control key).
START_FROM_PAGE = """
const done = arguments[arguments.length - 1];
act("/api/start", {held_s: 2.0}).then(r => done([r.status, r.error]));
"""


def _fraction(d) -> float:
    return float(el(d, "bar-fill").get_attribute("data-fraction") or 0)


def _points(d) -> int:
    return int(el(d, "plot").get_attribute("data-points") or 0)


@pytest.mark.slow
def test_an_operator_scans_confirms_watches_and_reads_pass_then_follows_the_report(tmp_path, browser):
    with PanelThread(STATION, _recipe(tmp_path), tmp_path / "data", operator="op-7") as p:
        d = browser()
        d.get(p.url)
        _wait(d, _state_is("ready"), "the ready screen")
        assert el(d, "h-station").text == "SIM-01" and el(d, "h-operator").text == "op-7"
        assert el(d, "h-recipe").text == "quick-check"
        _claim(d)
        _type_serial(d, "SIM000001")
        _wait(d, _state_is("prompts"), "the operator step")
        assert el(d, "prompt-text").text == MARKUP                  # shown as text, never as markup
        assert el(d, "prompt-text").find_elements("tag name", "img") == [] and d.title == "compass-eol panel"
        assert el(d, "prompt-picture").get_attribute("src").endswith("/recipe/picture/0")
        assert p.sim.snapshot()["axes"]["azimuth"]["writes"] == 0  # nothing has moved or been commanded
        _confirm_step(d)
        _wait(d, _state_is("armed"), "the start armed, not started, by the last step")
        _start_motion(d)
        _wait(d, _state_is("running"), "the running screen")
        first = _wait(d, lambda d: _fraction(d) > 0 and _fraction(d), "the progress bar moving")
        _wait(d, lambda d: _fraction(d) > first + 0.05, "the progress bar moving on")
        _wait(d, lambda d: _points(d) > 20, "the live heading error")
        assert "calibration" in el(d, "plot-title").text or "verification" in el(d, "plot-title").text
        _wait(d, _state_is("done"), "the verdict")
        assert el(d, "verdict").text == "PASS" and "PASS" in el(d, "banner").get_attribute("class")
        rows = el(d, "measurements").find_elements("css selector", "tbody tr")
        assert {r.find_elements("tag name", "td")[0].text for r in rows} >= {"static_heading_rmse",
                                                                              "dynamic_heading_rmse"}
        assert el(d, "n-PASS").text == "1" and "SIM000001" in el(d, "history").text
        link = el(d, "report-link").get_attribute("href")
        d.get(link)
        assert "SIM000001" in d.title and "PASS" in d.find_element("tag name", "body").text
        d.back()
        _wait(d, _state_is("done"), "the verdict again after the report")
        _scan(d, "SIM000002")                                       # a scan on the verdict screen: kept
        _wait(d, lambda d: "SIM000002" in el(d, "queued").text, "the scan kept for the next unit")
        assert _state_is("done")(d)                                 # its Enter pressed nothing
        _key(d, ENTER, 1.5)                                         # a lone Enter, held: nothing either
        assert _state_is("done")(d)
        _next_unit(d)                                               # F2 held: the next unit
        _wait(d, _state_is("ready"), "ready for the next unit")
        assert "SIM000002" in el(d, "sim-hint").text                # the simulated operator placed a new unit
        assert el(d, "serial").get_attribute("value") == "SIM000002"       # the kept scan, ready to start


@pytest.mark.parametrize("interval_s", [0.3, 0.8, 2.0])
@pytest.mark.slow
def test_scanner_bursts_never_confirm_a_step_or_start_motion(tmp_path, browser, interval_s):
    import time
    recipe = _recipe(tmp_path)
    recipe.write_text(recipe.read_text() + '\n[[prompts]]\ntext = "Close the lid and step back"\n')
    with PanelThread(STATION, recipe, tmp_path / "data") as p:
        d = browser()
        d.get(p.url)
        _claim(d)
        _scan(d, "")                                                # a stray Enter on the ready screen
        _wait(d, lambda d: "Enter again" in el(d, "ready-msg").text, "the question, asked once")
        _type_serial(d, "SIM" + "0" * 197)                          # a 200-character scan: refused whole
        _wait(d, lambda d: "1-64 letters" in el(d, "ready-msg").text, "the long scan refused")
        assert _state_is("ready")(d) and p.sim.snapshot()["axes"]["azimuth"]["writes"] == 0
        _type_serial(d, "SIM000001")
        _wait(d, _state_is("prompts"), "the first step")
        for serial in ("SIM000002", "SIM000003", "SIM000004"):
            time.sleep(interval_s)                                  # the scanner's pace, not a wait for the panel
            _scan(d, serial)
        _wait(d, lambda d: "SIM000004" in el(d, "queued").text, "the scans kept for the next units")
        assert d.execute_script("return [Panel.state.state, Panel.state.step]") == ["prompts", 0]
        assert p.sim.snapshot()["axes"]["azimuth"]["writes"] == 0
        _key(d, ESCAPE)                                         # Escape: the prompts cancelled
        _wait(d, _state_is("ready"), "the ready screen again")
        assert p.sim.snapshot()["axes"]["azimuth"]["writes"] == 0


def test_a_wrong_serial_is_refused_on_the_page_and_stores_nothing(tmp_path, browser):
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        d = browser()
        d.get(p.url)
        _claim(d)
        _type_serial(d, "../../etc")
        _wait(d, lambda d: "1-64 letters" in el(d, "ready-msg").text, "the malformed serial refused")
        assert d.execute_script("return document.body.dataset.state") == "ready"
        _type_serial(d, "SIM999999")                                # well formed, but not the unit on the fixture
        _start_motion(d)
        _wait(d, _state_is("done"), "the wrong unit refused")
        assert el(d, "verdict").text == "WRONG UNIT" and "SIM000001" in el(d, "done-reason").text
        assert not (tmp_path / "data" / "SIM999999").exists() and not (tmp_path / "data" / "SIM000001").exists()
        assert el(d, "n-PASS").text == "0" and el(d, "n-ERROR").text == "0"


def test_escape_in_the_middle_of_calibration_aborts_with_the_axes_stopped_and_level(tmp_path, browser):
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        d = browser()
        d.get(p.url)
        _claim(d)
        _type_serial(d, "SIM000001")
        _start_motion(d)
        _wait(d, lambda d: el(d, "run-phase").text == "calibration" and _points(d) > 5, "calibration running")
        _wait(d, lambda d: p.sim.snapshot()["axes"]["pitch"]["position_deg"] < -5.0, "the stage tilted")
        d.execute_script("document.getElementById('history').focus()")     # any focus: the key still aborts
        _key(d, ESCAPE)
        _wait(d, _state_is("done"), "the verdict")
        assert el(d, "verdict").text == "ABORTED" and "Abort pressed on the panel" in el(d, "done-reason").text
        axes = p.sim.snapshot()["axes"]
        assert not any(a["moving"] for a in axes.values())
        assert all(abs(axes[a]["position_deg"]) < 0.1 for a in ("pitch", "roll"))
        assert el(d, "n-ABORTED").text == "1"
        rec = json.loads(next((tmp_path / "data" / "SIM000001").glob("*/record.json")).read_text())
        assert rec["verdict"] == "ABORTED" and rec["phase"] == "calibration"


@pytest.mark.slow
def test_a_second_screen_is_a_view_its_confirm_and_abort_are_refused_and_a_refresh_reconnects(tmp_path, browser):
    with PanelThread(STATION, _recipe(tmp_path), tmp_path / "data") as p:
        a, b = browser(), browser()
        a.get(p.url)
        b.get(p.url)
        _claim(a, "op-7")
        _wait(b, lambda d: "VIEW ONLY" in el(d, "seat-text").text and "op-7" in el(d, "seat-text").text,
              "the second screen showing who holds control")
        _type_serial(a, "SIM000001")
        _wait(b, _state_is("prompts"), "the step on the second screen")
        assert not el(b, "confirm").is_displayed() and not el(b, "abort").is_displayed()
        _key(b, F2, 1.5)                                       # the supervisor's confirm: nothing happens
        _key(b, ESCAPE)
        assert b.execute_async_script(START_FROM_PAGE)[0] == 403
        assert a.execute_script("return [Panel.state.state, Panel.state.step]") == ["prompts", 0]
        _confirm_step(a)
        _wait(b, _state_is("armed"), "the start armed on the second screen")
        assert not el(b, "start-hold").is_displayed()
        _key(b, F2, 1.5)                                       # the second screen's start: nothing happens
        assert b.execute_async_script(START_FROM_PAGE)[0] == 403
        assert a.execute_script("return Panel.state.state") == "armed"
        _start_motion(a)
        for d in (a, b):
            _wait(d, lambda d: _state_is("running")(d) and el(d, "run-serial").text == "SIM000001", "the run")
        _wait(b, lambda d: el(d, "run-phase").text == "calibration", "calibration on the second screen")
        _key(b, ESCAPE)                                          # the second screen's abort: refused
        code, error = b.execute_async_script("""const done = arguments[arguments.length - 1];
            act("/api/abort").then(r => done([r.status, r.error]));""")
        assert code == 403 and "control is held by op-7" in error
        a.refresh()
        _wait(a, lambda d: _state_is("running")(d) and el(d, "run-phase").text in ("calibration", "fit",
                                                                                    "write-back", "verification"),
              "the run again after a refresh")
        _wait(a, lambda d: _points(d) > 0, "the live plot again after a refresh")
        for d in (a, b):
            _wait(d, _state_is("done"), "the verdict")
            assert el(d, "verdict").text == "PASS"
        assert "controls the station" in el(a, "seat-text").text       # the tab kept its control over a refresh


@pytest.mark.slow
def test_an_alarm_puts_the_station_down_the_technician_resets_it_and_the_next_unit_passes(
        tmp_path, browser, monkeypatch):
    from compass_eol.panel.down import PIN_ENV
    from compass_eol.sim.faults import parse_fault
    monkeypatch.setenv(PIN_ENV, "4711")
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        d = browser()
        d.get(p.url)
        _claim(d)
        p.sim.inject(parse_fault("alarm:azimuth"))
        _type_serial(d, "SIM000001")
        _start_motion(d)
        _wait(d, _state_is("down"), "the station down")
        assert el(d, "down-title").text == "STATION DOWN"
        assert el(d, "down-say").text == "call the technician: the turntable drive reports overload"
        assert not el(d, "next").is_displayed()                     # no next unit until it is put right
        el(d, "tech").find_element("tag name", "summary").click()
        el(d, "tech-pin").send_keys("4711\n")
        _wait(d, lambda d: "0x30" in el(d, "tech-detail").text, "the device detail for the technician")
        _wait(d, lambda d: "0x30" in el(d, "tech-checks").text, "the fixture's lines (the doctor's view)")
        el(d, "tech-reset").click()
        _wait(d, _state_is("ready"), "ready once the fixture checks out")
        _type_serial(d, "SIM000002")
        _start_motion(d)
        _wait(d, _state_is("done"), "the next unit's verdict")
        assert el(d, "verdict").text == "PASS", el(d, "done-reason").text


def test_an_estop_shows_as_such_and_clears_when_it_is_released(tmp_path, browser):
    from compass_eol.sim.faults import parse_fault
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        d = browser()
        d.get(p.url)
        _claim(d)
        _type_serial(d, "SIM000001")
        _start_motion(d)
        _wait(d, _state_is("running"), "the unit running")
        p.sim.inject(parse_fault("estop"))              # found by the run (pressed while idle: the idle watch's)
        _wait(d, _state_is("down"), "the e-stop shown")
        assert el(d, "down-title").text == "E-STOP PRESSED"
        assert el(d, "down-say").text == "release the e-stop at the fixture"
        assert el(d, "verdict").text == "ABORTED"
        p.sim.release_estop()
        ready_after_estop_release(d)                    # the stage may have stopped tilted: then its recovery


@pytest.mark.slow
def test_a_four_slot_cycle_with_an_empty_slot_and_a_wrong_unit_shows_each_slots_verdict(tmp_path, browser):
    with PanelThread(SIM4, QUICK, tmp_path / "data", time_scale=6.0) as p:
        d = browser()
        d.get(p.url)
        _claim(d)
        on = p.control.sim.on_fixture()
        inputs = {i.get_attribute("data-slot"): i for i in d.find_elements("css selector", "#slot-inputs input.serial")}
        assert sorted(inputs) == ["1", "2", "3", "4"]
        d.find_element("css selector", '#slot-inputs input.empty-box[data-slot="4"]').click()
        inputs["1"].click()
        for serial in (on["1"], "SIM999999", on["3"]):              # slot 2's scan is not its unit
            _scan(d, serial)
        _start_motion(d)
        _wait(d, _state_is("running"), "the cycle running")
        _wait(d, lambda d: len(d.find_elements("css selector", "#run-tiles .tile")) == 3, "a tile per unit")
        _wait(d, lambda d: d.find_elements("css selector", '#run-tiles .tile[data-slot="3"] .tile-rms'),
              "slot 3's own live error, paired through the sync slot")
        _wait(d, _state_is("done"), "the cycle's verdicts")
        tiles = {t.get_attribute("data-slot"): t.get_attribute("data-verdict")
                 for t in d.find_elements("css selector", "#done-tiles .tile")}
        assert tiles == {"1": "PASS", "2": "WRONG UNIT", "3": "PASS", "4": "EMPTY"}, el(d, "done-tiles").text
        assert el(d, "done-reason").text == "This cycle: 2 PASS · 1 WRONG UNIT · 1 EMPTY"
        size = d.find_element("css selector", '#done-tiles .tile[data-slot="1"] .tile-verdict').value_of_css_property(
            "font-size")
        assert float(size.removesuffix("px")) >= 40                 # readable from two metres
        _wait(d, lambda d: el(d, "units").text.startswith("2 "), "the shift counting units, not cycles")


@pytest.mark.parametrize("width, height", [(1280, 720), (1920, 1080)])
@pytest.mark.slow
def test_the_verdict_and_the_current_step_stay_on_screen_from_1280x720_to_full_hd(tmp_path, browser, width, height):
    with PanelThread(STATION, _recipe(tmp_path), tmp_path / "data") as p:
        d = browser()
        d.set_window_size(width, height)
        d.get(p.url)
        _claim(d)
        _type_serial(d, "SIM000001")
        _wait(d, _state_is("prompts"), "the step")
        assert _on_screen(d, "prompt-text") and _on_screen(d, "confirm")
        _confirm_step(d)
        _wait(d, _state_is("armed"), "the start armed")
        assert _on_screen(d, "armed-serial") and _on_screen(d, "start-hold")
        _start_motion(d)
        _wait(d, _state_is("done"), "the verdict")
        assert _on_screen(d, "banner") and _on_screen(d, "next")


def _on_screen(d, id_) -> bool:
    return d.execute_script("""const r = document.getElementById(arguments[0]).getBoundingClientRect();
        return r.width > 0 && r.top >= 0 && r.left >= 0 && r.bottom <= window.innerHeight
               && r.right <= window.innerWidth;""", id_)


@pytest.mark.parametrize("lang, title, step", [("de", "Bereit für die nächste Einheit", "Die Einheit einlegen"),
                                               ("zh-CN", "准备测试下一个产品", "放入产品")])
def test_the_operator_texts_and_the_recipes_steps_render_in_german_and_chinese(tmp_path, browser, lang, title, step):
    recipe = tmp_path / "r.toml"
    recipe.write_text(QUICK.read_text() + '\n[[prompts]]\ntext = "Place the unit"\n'
                      'texts = { de = "Die Einheit einlegen", zh-CN = "放入产品" }\n')
    station = tmp_path / "station.toml"
    station.write_text(STATION.read_text().replace("serial_from_unit = true",
                                                   f'serial_from_unit = true\nlanguage = "{lang}"'))
    with PanelThread(station, recipe, tmp_path / "data") as p:
        d = browser()
        d.get(p.url)
        _wait(d, lambda d: el(d, "s-ready").find_element("tag name", "h1").text == title, "the page in " + lang)
        _claim(d)
        _type_serial(d, "SIM000001")
        _wait(d, lambda d: el(d, "prompt-text").text == step, "the recipe's step in " + lang)


# -- the fixture's truth between cycles (panel/truth.py) ---------------------------------------

def test_an_estop_pressed_while_idle_is_on_screen_within_a_poll_and_clears_by_itself_when_released(tmp_path, browser):
    from compass_eol.panel.harness import ApiClient
    from compass_eol.sim.faults import parse_fault
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        d = browser()
        d.get(p.url)
        _claim(d)
        _wait(d, _state_is("ready"), "the ready screen")
        api = ApiClient(p.url)
        api.wait(lambda s: s["fixture"]["watching"] and s["fixture"]["polls"] >= 1, "the idle watch reading")
        on_fixture = p.control.sim.on_fixture()
        p.sim.inject(parse_fault("estop"))
        polls = api.state()["fixture"]["polls"]          # reads done by now; the one after the next began after it
        _wait(d, lambda d: _state_is("down")(d) and el(d, "down-title").text == "E-STOP PRESSED", "the e-stop", 30)
        assert el(d, "down-say").text == "release the e-stop at the fixture"
        assert not el(d, "banner").is_displayed() and not el(d, "done-reason").is_displayed()     # no verdict
        s = api.state()
        # within 1 s: found by the first read begun after the press, the reads 0.5 s apart
        assert s["fixture"]["poll_s"] <= 0.5 and s["down"]["found_at_poll"] <= polls + 2, (s["fixture"], s["down"])
        assert d.execute_async_script("""const done = arguments[arguments.length - 1];
            act("/api/arm", {serial: "SIM000001"}).then(r => done(r.status));""") == 409     # no unit taken
        p.sim.release_estop()
        _wait(d, _state_is("ready"), "ready again once the e-stop is released")
        assert p.control.sim.on_fixture() == on_fixture       # the unit on the fixture is still the one to run


def _station_after_a_crash(tmp_path) -> Path:
    """sim.toml whose self-check may clear the drive watchdog's alarm (0x84), as a killed master leaves it,
    and whose line controller may start a unit (the first run is started over the API)."""
    st = tmp_path / "station.toml"
    text = STATION.read_text().replace("[safety]\n", "[safety]\nclear_alarms = [0x84]\n", 1)
    st.write_text(text.replace("[panel]\n", "[panel]\nremote_start = true\n", 1))
    return st


def _tilt(station: Path, ep: Path) -> dict:
    """The simulator process's axes read over Modbus, as any master would: {axis: (position, moving)}."""
    return {n: (st.position_deg, st.moving) for n, st in fixture_state(ep, station).items()}


def _process(tmp_path, name: str, *args: str):
    import subprocess
    import sys
    return subprocess.Popen([sys.executable, "-m", "compass_eol", *args], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=open(tmp_path / f"{name}.err", "w"), text=True)


def _panel_process(tmp_path, station: Path, ep: Path):
    url = tmp_path / "url.txt"
    url.unlink(missing_ok=True)
    proc = _process(tmp_path, "panel", "panel", "--station", str(station), "--recipe", str(QUICK), "--endpoints",
                    str(ep), "--bind", "127.0.0.1:0", "--url-file", str(url), "--data-dir", str(tmp_path / "data"))
    _until(lambda: url.exists() or proc.poll() is not None, "the panel's URL")
    assert proc.poll() is None, (tmp_path / "panel.err").read_text()
    return proc, url.read_text().strip()


def _until(cond, what: str, bound_s: float = 120.0):
    import time
    deadline = time.monotonic() + bound_s
    while not cond():
        assert time.monotonic() < deadline, f"gave up waiting for {what}"
        time.sleep(0.02)


@pytest.mark.slow
def test_after_a_crash_mid_pose_the_restarted_panel_says_so_and_its_held_start_levels_and_homes_the_stage(
        tmp_path, browser):
    import signal

    from compass_eol.panel.harness import ApiClient
    from compass_eol.results.store import SqliteStore
    station, ep = _station_after_a_crash(tmp_path), tmp_path / "ep.json"
    sim = _process(tmp_path, "sim", "sim", "--station", str(station), "--endpoints", str(ep), "--time-scale", "5")
    panel = None
    try:
        _until(lambda: ep.exists() or sim.poll() is not None, "the simulator's endpoints")
        panel, url = _panel_process(tmp_path, station, ep)
        op = ApiClient(url)
        assert op.claim("op-7") == 200 and op.call("/api/arm", {"serial": "SIM000001"})[0] == 200
        assert op.call("/api/start", {})[0] == 200
        # the third pose's static points: the stage stands rolled 30 deg while the turntable steps
        op.wait(lambda s: s["state"] == "running" and "(rolled right): static point" in (s["run"] or {}).get(
            "detail", ""), "the calibration's third pose", 120)
        panel.kill()                                            # SIGKILL: no safe state, no record
        panel.wait(30)
        _until(lambda: not any(m for _, m in _tilt(station, ep).values()), "the stage standing still")
        tilt = _tilt(station, ep)
        assert abs(tilt["pitch"][0]) > 1.0 or abs(tilt["roll"][0]) > 1.0, tilt
        panel, url = _panel_process(tmp_path, station, ep)
        d = browser()
        d.get(url)
        _wait(d, lambda d: _state_is("down")(d) and el(d, "down-title").text == "LAST RUN CUT SHORT", "cut short")
        say = el(d, "down-say").text
        assert "serial SIM000001" in say and "not level" in say, say
        op = ApiClient(url)
        assert op.claim("op-7", "api") == 200 and op.call("/api/arm", {"serial": "SIM000002"})[0] == 409
        assert op.call("/api/recover", {"held_s": 0.2})[0] == 409          # not held: nothing moves
        seen = op.state()["fixture"]["axes"]                    # the panel owns the ports now: its own read
        assert [round(seen[a]["position_deg"], 1) for a in ("pitch", "roll")] == [round(tilt[a][0], 1)
                                                                                 for a in ("pitch", "roll")]
        op.call("/api/control/release", {})
        _claim(d)
        recover_stage(d)                                        # F2 held past the screen's settle time
        _wait(d, _state_is("ready"), "ready once the stage is levelled and homed")
        panel.send_signal(signal.SIGTERM)                       # its idle watch owns the tilt line's port
        assert panel.wait(60) == 0
        after = _tilt(station, ep)
        assert all(abs(after[a][0]) < 0.1 and not after[a][1] for a in ("pitch", "roll", "azimuth")), after
        assert not (tmp_path / "data" / ".current-run").exists()
        store = SqliteStore(tmp_path / "data" / "results.sqlite", create=False)
        try:
            assert [r["verdict"] for r in store.history("SIM000001")] == ["INCOMPLETE"]    # no record: no verdict
        finally:
            store.close()
    finally:
        for proc in (panel, sim):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                proc.wait(60)


def test_a_quit_browser_leaves_nothing_in_the_temporary_directory(monkeypatch, browser):
    """Chromium ended by chromedriver at quit leaves its singleton socket's directory: each browser's own is
    removed with it, so a CI host or a station PC taking screenshots does not collect them in /tmp."""
    import shutil
    import tempfile
    short = Path(tempfile.mkdtemp(dir="/tmp"))          # room for Chromium's socket path (panel/browser.py)
    try:
        monkeypatch.setattr(tempfile, "tempdir", str(short))
        d = browser()
        d.get("about:blank")
        assert list(short.iterdir())                    # the browser's own directory, in use
        d.quit()
        assert not list(short.iterdir())
    finally:
        shutil.rmtree(short, ignore_errors=True)
