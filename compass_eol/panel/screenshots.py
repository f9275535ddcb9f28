"""``compass-eol screenshots``: the panel in each of its states, photographed in headless Chromium.

Runs the shipped five-pose recipe on the simulated station (a panel in a thread, a fast clock, a
throw-away data directory) and drives the page as an operator does (pagedriver.py): take control,
scan, hold F2 through the steps, watch, read the verdict; then a unit with a dead sensor axis (FAIL),
a drive alarm (the station down, the technician's view), the e-stop, an Abort (Escape), a malformed
serial; the German and Chinese screens; and a four-slot cycle with an empty slot and a wrong unit. The
pictures go to ``--out``; the gallery section of docs/panel.md is rewritten to match.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from compass_eol.sim.faults import parse_fault

from .browser import chromium
from .down import PIN_ENV
from .harness import PanelThread
from .pagedriver import ENTER, ESCAPE, claim, confirm_steps, js, key, scan, state_is, type_serial, wait

#: A bench monitor's size: the layout is checked from 1280x720 up (tests/test_panel_browser.py).
SIZE = (1366, 768)
PIN = "2468"


class Camera:
    def __init__(self, d, out: Path, progress):
        self.d, self.out, self.progress, self.shots = d, out, progress, []

    def shot(self, name: str, caption: str) -> None:
        self.d.save_screenshot(str(self.out / f"{name}.png"))
        self.shots.append((name, caption))
        self.progress(f"screenshots: {name}.png")


def _good_unit(d, cam: Camera):
    type_serial(d, "SIM000001")
    wait(d, state_is("prompts"), "the first operator step")
    wait(d, lambda d: js(d, "document.getElementById('prompt-picture').complete"), "the step's picture")
    cam.shot("prompt", "An operator step of the recipe, with its picture. Only holding F2 (or the button) for a "
             "second confirms it, once it has been on screen a second: a scanner's Enter never does. Nothing "
             "moves until every step is confirmed.")
    confirm_steps(d)
    wait(d, lambda d: js(d, "document.getElementById('run-pose').textContent").startswith("pose 3"),
         "the third calibration pose")
    wait(d, lambda d: int(js(d, "document.getElementById('plot').dataset.points") or 0) > 150, "live points")
    cam.shot("running-calibration", "Running, calibration: phase, pose 3 of 5, the bar with the time left and "
             "the unit's heading error against the reference, live, before write-back (not judged).")
    wait(d, lambda d: js(d, "document.getElementById('plot').dataset.phase") == "verification"
         and int(js(d, "document.getElementById('plot').dataset.points") or 0) > 250, "verification")
    cam.shot("running-verification", "Running, verification: the calibrated output, with the recipe's limits "
             "drawn and the live RMS per segment.")
    wait(d, state_is("done"), "the verdict")
    scan(d, "SIM000002")
    wait(d, lambda d: "SIM000002" in js(d, "document.getElementById('queued').textContent"), "the kept scan")
    cam.shot("pass", "PASS: every measurement against its limit, the report one click away. A scan on this "
             "screen is kept as the next unit's serial (the blue bar); a lone Enter takes the next unit.")
    key(d, ENTER)


def _from_unit(d):
    """A unit whose serial is read from it (an empty Enter asks once, the second reads it), its steps
    confirmed: the cycle runs."""
    wait(d, state_is("ready"), "ready")
    d.execute_script("document.getElementById('serial').value = ''")
    type_serial(d, "")
    type_serial(d, "")
    wait(d, lambda d: js(d, "document.body.dataset.state") != "ready", "the unit's steps")
    confirm_steps(d)


def _bad_unit(d, p: PanelThread, cam: Camera):
    wait(d, state_is("ready"), "ready")
    p.sim.place_unit(7, kind="dead_axis")
    _from_unit(d)
    wait(d, state_is("done"), "the FAIL verdict")
    cam.shot("fail", "FAIL: the unit is defective (here a dead magnetometer axis); the reason says which "
             "measurement failed.")
    key(d, ENTER)


def _station_down(d, p: PanelThread, cam: Camera):
    wait(d, state_is("ready"), "ready")
    p.sim.place_unit(8)
    p.sim.inject(parse_fault("alarm:azimuth"))
    _from_unit(d)
    wait(d, state_is("down"), "the station down")
    cam.shot("down", "Station down: a drive alarm needs a person. The operator reads what to do; no unit is "
             "taken until the fixture is put right.")
    d.find_element("css selector", "#tech summary").click()
    d.find_element("id", "tech-pin").send_keys(PIN + ENTER)
    wait(d, lambda d: "0x30" in js(d, "document.getElementById('tech-checks').textContent"), "the fixture check")
    cam.shot("down-technician", "The technician, signed in with the station's PIN: the drive's own line, the "
             "fixture's check (the doctor's view), and the reset of the alarms the station config allows.")
    d.find_element("id", "tech-reset").click()
    wait(d, state_is("ready"), "ready after the reset")


def _estop(d, p: PanelThread, cam: Camera):
    p.sim.inject(parse_fault("estop"))
    _from_unit(d)
    wait(d, state_is("down"), "the e-stop")
    cam.shot("estop", "The e-stop, shown as such: release it at the fixture. Software never resets it; the "
             "panel returns to ready by itself once it is released and the fixture checks out.")
    p.sim.release_estop()
    wait(d, state_is("ready"), "ready after the e-stop")


def _abort(d, cam: Camera):
    _from_unit(d)
    wait(d, lambda d: js(d, "document.getElementById('run-pose').textContent").startswith("pose 2"), "pose 2")
    key(d, ESCAPE)
    wait(d, state_is("done"), "the ABORTED verdict")
    cam.shot("aborted", "ABORTED: Escape (or the Abort button) takes the same path as Ctrl-C: axes stopped and "
             "the stage levelled before anything is stored.")
    key(d, ENTER)


def _refused(d, cam: Camera):
    wait(d, state_is("ready"), "ready")
    type_serial(d, "SIM 0001/../x")
    wait(d, lambda d: "1-64 letters" in js(d, "document.getElementById('ready-msg').textContent"), "the refusal")
    cam.shot("refused", "A malformed serial is refused on the page, before anything moves; the input keeps the "
             "focus for the next scan. The shift's counters and the last units are on the right.")


def _languages(d, cam: Camera):
    from selenium.webdriver.support.ui import Select
    for lang, title in (("de", "Bereit für die nächste Einheit"), ("zh-CN", "准备测试下一个产品")):
        Select(d.find_element("id", "lang")).select_by_value(lang)
        wait(d, lambda d, title=title: js(d, "document.querySelector('#s-ready h1').textContent") == title, lang)
        type_serial(d, "SIM000009")
        wait(d, state_is("prompts"), "the step in " + lang)
        cam.shot(f"prompt-{lang}", f"The operator texts and the recipe's steps in {lang} (the station's "
                 "panel.language, or the language chosen on the page).")
        key(d, ESCAPE)
        wait(d, state_is("ready"), "ready")
    Select(d.find_element("id", "lang")).select_by_value("en")


def _slots(out: Path, tmp: str, progress) -> list[tuple[str, str]]:
    with PanelThread("sim4", "quick", Path(tmp) / "data4", time_scale=6.0, operator="A. Operator") as p:
        d = chromium(*SIZE)
        try:
            d.get(p.url)
            cam = Camera(d, out, progress)
            claim(d, "A. Operator")
            on = p.control.sim.on_fixture()
            d.find_element("css selector", '#slot-inputs input.empty-box[data-slot="4"]').click()
            d.find_element("css selector", '#slot-inputs input.serial[data-slot="1"]').click()
            for serial in (on["1"], "SIM999999", on["3"]):
                scan(d, serial)
            wait(d, state_is("running"), "the cycle")
            wait(d, lambda d: js(d, "document.getElementById('run-phase').textContent") == "calibration", "motion")
            cam.shot("slots-running", "A four-slot fixture: a tile per slot with its unit's phase, one motion "
                     "for the cycle.")
            wait(d, state_is("done"), "the cycle's verdicts")
            cam.shot("slots-done", "The cycle's verdicts, a tile per slot, readable from two metres: slot 2 held "
                     "another unit than the one scanned (WRONG UNIT, nothing stored), slot 4 was marked empty. "
                     "The shift counts units, not cycles.")
            return cam.shots
        finally:
            d.quit()


def run(out: Path, progress=print) -> list[tuple[str, str]]:
    """Take every screenshot into ``out``; returns (name, caption) in order."""
    out.mkdir(parents=True, exist_ok=True)
    os.environ[PIN_ENV] = PIN           # this process's demo PIN, typed by the camera
    with tempfile.TemporaryDirectory(prefix="compass-eol-shots-") as tmp:
        with PanelThread("sim", "five_pose", Path(tmp) / "data", time_scale=15.0, operator="A. Operator") as p:
            d = chromium(*SIZE)
            try:
                d.get(p.url)
                cam = Camera(d, out, progress)
                wait(d, state_is("ready"), "the ready screen")
                cam.shot("view", "Every screen starts as a view: it shows who holds the station's control and "
                         "has nothing to press. The operator takes control at the bench.")
                claim(d, "A. Operator")
                cam.shot("ready", "Ready, this screen in control: the serial input has the focus (a barcode "
                         "scanner types and sends Enter); station, recipe with its hash, operator and software "
                         "in the header.")
                _good_unit(d, cam)
                _bad_unit(d, p, cam)
                _station_down(d, p, cam)
                _estop(d, p, cam)
                _abort(d, cam)
                _refused(d, cam)
                _languages(d, cam)
                shots = cam.shots
            finally:
                d.quit()
        return shots + _slots(out, tmp, progress)


def gallery(shots: list[tuple[str, str]], out: Path, doc: Path) -> str:
    import os
    rel = Path(os.path.relpath(out.resolve(), doc.resolve().parent)).as_posix()
    return "\n\n".join(f"![{name}]({rel}/{name}.png)\n\n*{caption}*" for name, caption in shots)


def update_doc(doc: Path, body: str) -> None:
    """Replace the gallery between its markers in docs/panel.md (temp file and rename)."""
    import re

    from compass_eol.common.fileio import atomic_write_text, read_text
    text = read_text(doc, 16 << 20, "document")      # docs/panel.md is tens of kB
    pat = re.compile(r"<!-- BEGIN screenshots -->.*?<!-- END screenshots -->", re.S)
    block = ("<!-- BEGIN screenshots -->\nTaken with `compass-eol screenshots` (headless Chromium, the simulated "
             f"station, recipes/five_pose.toml).\n\n{body}\n<!-- END screenshots -->")
    if not pat.search(text):
        raise ValueError(f"{doc}: no <!-- BEGIN screenshots --> ... <!-- END screenshots --> section")
    atomic_write_text(doc, pat.sub(lambda _: block, text))
