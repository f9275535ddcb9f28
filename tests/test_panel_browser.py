"""The operator panel in a real headless Chromium (Debian's, through chromium-driver), on the simulated
station: what the operator does and sees. Waits are on what the page shows, bounded only so that a broken
panel fails instead of hanging."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from compass_eol.panel.harness import PanelThread

from .pg import require_service

ROOT = Path(__file__).resolve().parents[1]
STATION = ROOT / "compass_eol" / "stations" / "sim.toml"
QUICK = ROOT / "compass_eol" / "recipes" / "quick.toml"
WAIT_S = 90
#: A prompt whose text looks like markup: the page must show it as text.
MARKUP = 'Place the unit, connector <b>left</b> <img src=x onerror="document.title=1">'


def _recipe(tmp_path) -> Path:
    pic = tmp_path / "pictures"
    pic.mkdir()
    (pic / "place.svg").write_text((ROOT / "compass_eol" / "recipes" / "pictures" / "place_unit.svg").read_text())
    r = tmp_path / "quick_prompts.toml"
    r.write_text(QUICK.read_text() + f'\n[[prompts]]\ntext = {json.dumps(MARKUP)}\npicture = "pictures/place.svg"\n')
    return r


@pytest.fixture
def browser():
    from compass_eol.panel.browser import BrowserMissing, chromium
    made = []

    def make():
        try:
            d = chromium(1400, 1000)
        except BrowserMissing as e:
            require_service(str(e))
        d.set_page_load_timeout(30)
        made.append(d)
        return d
    yield make
    for d in made:
        d.quit()


def _wait(driver, cond, what: str):
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.support.ui import WebDriverWait
    try:
        return WebDriverWait(driver, WAIT_S, poll_frequency=0.05).until(lambda d: cond(d))
    except TimeoutException:
        raise AssertionError(f"the page never showed {what}; it shows state "
                             f"{driver.execute_script('return document.body.dataset.state')!r}") from None


def _el(d, id_):
    from selenium.webdriver.common.by import By
    return d.find_element(By.ID, id_)


def _state_is(name):
    return lambda d: d.execute_script("return document.body.dataset.state") == name


def _type_serial(d, serial: str):
    from selenium.webdriver.common.keys import Keys
    _wait(d, lambda d: d.switch_to.active_element == _el(d, "serial"), "the serial input with focus")
    d.switch_to.active_element.send_keys(serial + Keys.ENTER)     # as a barcode scanner does


#: A start sent by the page's own code path (its CSRF value), answered with [status, error].
START_FROM_PAGE = """
const done = arguments[arguments.length - 1];
post("/api/start", {serial: "SIM000001"}).then(r => done([r.status, r.error]));
"""


def _fraction(d) -> float:
    return float(_el(d, "bar-fill").get_attribute("data-fraction") or 0)


def _points(d) -> int:
    return int(_el(d, "plot").get_attribute("data-points") or 0)


def test_an_operator_scans_confirms_watches_and_reads_pass_then_follows_the_report(tmp_path, browser):
    from selenium.webdriver.common.keys import Keys
    with PanelThread(STATION, _recipe(tmp_path), tmp_path / "data", operator="op-7") as p:
        d = browser()
        d.get(p.url)
        _wait(d, _state_is("ready"), "the ready screen")
        assert _el(d, "h-station").text == "SIM-01" and _el(d, "h-operator").text == "op-7"
        assert _el(d, "h-recipe").text == "quick-check"
        _type_serial(d, "SIM000001")
        _wait(d, _state_is("prompts"), "the operator step")
        assert _el(d, "prompt-text").text == MARKUP                 # shown as text, never as markup
        assert _el(d, "prompt-text").find_elements("tag name", "img") == [] and d.title == "compass-eol panel"
        assert _el(d, "prompt-picture").get_attribute("src").endswith("/recipe/picture/0")
        assert p.sim.snapshot()["axes"]["azimuth"]["requests"] == 0  # nothing has moved, nothing was asked
        d.switch_to.active_element.send_keys(Keys.ENTER)            # the confirm button has the focus
        _wait(d, _state_is("running"), "the running screen")
        first = _wait(d, lambda d: _fraction(d) > 0 and _fraction(d), "the progress bar moving")
        _wait(d, lambda d: _fraction(d) > first + 0.05, "the progress bar moving on")
        _wait(d, lambda d: _points(d) > 20, "the live heading error")
        assert "calibration" in _el(d, "plot-title").text or "verification" in _el(d, "plot-title").text
        _wait(d, _state_is("done"), "the verdict")
        assert _el(d, "verdict").text == "PASS" and "PASS" in _el(d, "banner").get_attribute("class")
        rows = _el(d, "measurements").find_elements("css selector", "tbody tr")
        assert {r.find_elements("tag name", "td")[0].text for r in rows} >= {"static_heading_rmse",
                                                                              "dynamic_heading_rmse"}
        assert _el(d, "n-PASS").text == "1" and "SIM000001" in _el(d, "history").text
        link = _el(d, "report-link").get_attribute("href")
        d.get(link)
        assert "SIM000001" in d.title and "PASS" in d.find_element("tag name", "body").text
        d.back()
        _wait(d, _state_is("done"), "the verdict again after the report")
        _wait(d, lambda d: d.switch_to.active_element == _el(d, "next"), "the next-unit button with focus")
        d.switch_to.active_element.send_keys(Keys.ENTER)
        _wait(d, _state_is("ready"), "ready for the next unit")
        assert "SIM000002" in _el(d, "sim-hint").text               # the simulated operator placed a new unit


def test_a_wrong_serial_is_refused_on_the_page_and_stores_nothing(tmp_path, browser):
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        d = browser()
        d.get(p.url)
        _type_serial(d, "../../etc")
        _wait(d, lambda d: "1-64 letters" in _el(d, "ready-msg").text, "the malformed serial refused")
        assert d.execute_script("return document.body.dataset.state") == "ready"
        _type_serial(d, "SIM999999")                                # well formed, but not the unit on the fixture
        _wait(d, lambda d: "wrong unit" in _el(d, "ready-msg").text, "the wrong unit refused")
        assert "SIM000001" in _el(d, "ready-msg").text and _state_is("ready")(d)
        assert not (tmp_path / "data" / "SIM999999").exists() and not (tmp_path / "data" / "SIM000001").exists()
        assert _el(d, "n-PASS").text == "0" and _el(d, "n-ERROR").text == "0"


def test_abort_in_the_middle_of_calibration_is_aborted_with_the_axes_stopped_and_level(tmp_path, browser):
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        d = browser()
        d.get(p.url)
        _type_serial(d, "")
        _wait(d, lambda d: _el(d, "run-phase").text == "calibration" and _points(d) > 5, "calibration running")
        _wait(d, lambda d: p.sim.snapshot()["axes"]["pitch"]["position_deg"] < -5.0, "the stage tilted")
        _el(d, "abort").click()
        _wait(d, _state_is("done"), "the verdict")
        assert _el(d, "verdict").text == "ABORTED" and "Abort pressed on the panel" in _el(d, "done-reason").text
        axes = p.sim.snapshot()["axes"]
        assert not any(a["moving"] for a in axes.values())
        assert all(abs(axes[a]["position_deg"]) < 0.1 for a in ("pitch", "roll"))
        assert _el(d, "n-ABORTED").text == "1"
        rec = json.loads(next((tmp_path / "data" / "SIM000001").glob("*/record.json")).read_text())
        assert rec["verdict"] == "ABORTED" and rec["phase"] == "calibration"


def test_a_second_browser_sees_the_same_run_and_a_refresh_reconnects_without_disturbing_it(tmp_path, browser):
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        a, b = browser(), browser()
        a.get(p.url)
        b.get(p.url)
        _type_serial(a, "SIM000001")
        for d in (a, b):
            _wait(d, lambda d: _state_is("running")(d) and _el(d, "run-serial").text == "SIM000001", "the run")
        _wait(b, lambda d: _el(d, "run-phase").text == "calibration", "calibration on the second screen")
        assert b.execute_async_script(START_FROM_PAGE) == [409, "a unit is already running"]   # one at a time
        a.refresh()
        _wait(a, lambda d: _state_is("running")(d) and _el(d, "run-phase").text in ("calibration", "fit",
                                                                                    "write-back", "verification"),
              "the run again after a refresh")
        _wait(a, lambda d: _points(d) > 0, "the live plot again after a refresh")
        for d in (a, b):
            _wait(d, _state_is("done"), "the verdict")
            assert _el(d, "verdict").text == "PASS"
