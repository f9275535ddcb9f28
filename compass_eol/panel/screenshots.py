"""``compass-eol screenshots``: the panel in each of its states, photographed in headless Chromium.

Runs the shipped five-pose recipe on the simulated station (a panel in a
thread, a fast clock, a throw-away data directory) and drives the page as an
operator does: scan, confirm the steps, watch, read the verdict; then a unit
with a dead sensor axis (FAIL), a table that does not turn (ERROR), an Abort,
and a malformed serial. The pictures go to ``--out``; the gallery section of
docs/panel.md is rewritten to match.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from compass_eol.sim.faults import parse_fault

from .browser import chromium
from .harness import PanelThread

WAIT_S = 120
SIZE = (1400, 1050)


def _wait(d, cond, what):
    from selenium.webdriver.support.ui import WebDriverWait
    try:
        return WebDriverWait(d, WAIT_S, poll_frequency=0.05).until(lambda d: cond(d))
    except Exception:
        raise RuntimeError(f"screenshots: the panel never showed {what}") from None


def _js(d, expr):
    return d.execute_script("return " + expr)


def _state(name):
    return lambda d: _js(d, "document.body.dataset.state") == name


def _scan(d, serial: str):
    from selenium.webdriver.common.keys import Keys
    _wait(d, lambda d: _js(d, "document.activeElement.id") == "serial", "the serial input with focus")
    d.switch_to.active_element.send_keys(serial + Keys.ENTER)


def _enter(d):
    from selenium.webdriver.common.keys import Keys
    d.switch_to.active_element.send_keys(Keys.ENTER)


class Camera:
    def __init__(self, d, out: Path, progress):
        self.d, self.out, self.progress, self.shots = d, out, progress, []

    def shot(self, name: str, caption: str) -> None:
        self.d.save_screenshot(str(self.out / f"{name}.png"))
        self.shots.append((name, caption))
        self.progress(f"screenshots: {name}.png")


def _good_unit(d, cam: Camera):
    _scan(d, "SIM000001")
    _wait(d, _state("prompts"), "the first operator step")
    _wait(d, lambda d: _js(d, "document.getElementById('prompt-picture').complete"), "the step's picture")
    cam.shot("prompt", "An operator step of the recipe, with its picture: Enter or the button confirms it. "
             "Nothing moves until every step is confirmed.")
    _enter(d)
    _wait(d, lambda d: _js(d, "document.getElementById('prompt-count').textContent") == "Step 2 of 2", "step 2")
    _enter(d)
    _wait(d, lambda d: _js(d, "document.getElementById('run-pose').textContent").startswith("pose 3"),
          "the third calibration pose")
    _wait(d, lambda d: int(_js(d, "document.getElementById('plot').dataset.points") or 0) > 150, "live points")
    cam.shot("running-calibration", "Running, calibration: phase, pose 3 of 5, the bar with the time left and "
             "the unit's heading error against the reference, live, before write-back.")
    _wait(d, lambda d: _js(d, "document.getElementById('plot').dataset.phase") == "verification"
          and int(_js(d, "document.getElementById('plot').dataset.points") or 0) > 250, "verification")
    cam.shot("running-verification", "Running, verification: the calibrated output, with the recipe's limits "
             "drawn and the live RMS per segment.")
    _wait(d, _state("done"), "the verdict")
    cam.shot("pass", "PASS: every measurement against its limit, the report one click away; Enter starts the next "
             "unit.")
    _enter(d)


def _bad_unit(d, p: PanelThread, cam: Camera):
    _wait(d, _state("ready"), "ready")
    p.sim.place_unit(7, kind="dead_axis")
    _scan(d, "")
    _confirm_steps(d)
    _wait(d, _state("done"), "the FAIL verdict")
    cam.shot("fail", "FAIL: the unit is defective (here a dead magnetometer axis); the reason says which "
             "measurement failed.")
    _enter(d)


def _confirm_steps(d):
    for _ in range(2):
        _wait(d, _state("prompts"), "an operator step")
        step = _js(d, "document.getElementById('prompt-count').textContent")
        _enter(d)
        _wait(d, lambda d, step=step: _js(d, "document.getElementById('prompt-count').textContent") != step
              or _js(d, "document.body.dataset.state") != "prompts", "the next step")


def _station_fault(d, p: PanelThread, cam: Camera):
    _wait(d, _state("ready"), "ready")
    p.sim.place_unit(8)
    _scan(d, "")
    _confirm_steps(d)
    _wait(d, lambda d: _js(d, "document.getElementById('run-phase').textContent") == "calibration", "calibration")
    p.sim.inject(parse_fault("stuck:azimuth"))
    _wait(d, _state("done"), "the ERROR verdict")
    cam.shot("error", "ERROR: the station, not the unit (here the turntable did not turn as commanded); the "
             "unit is not judged.")
    p.sim.service()
    _enter(d)


def _abort(d, p: PanelThread, cam: Camera):
    _wait(d, _state("ready"), "ready")
    _scan(d, "")
    _confirm_steps(d)
    _wait(d, lambda d: _js(d, "document.getElementById('run-pose').textContent").startswith("pose 2"), "pose 2")
    d.find_element("id", "abort").click()
    _wait(d, _state("done"), "the ABORTED verdict")
    cam.shot("aborted", "ABORTED: the Abort button takes the same path as Ctrl-C: axes stopped and the stage "
             "levelled before anything is stored.")
    _enter(d)


def _refused(d, cam: Camera):
    _wait(d, _state("ready"), "ready")
    _scan(d, "SIM 0001/../x")
    _wait(d, lambda d: "1-64 letters" in _js(d, "document.getElementById('ready-msg').textContent"), "the refusal")
    cam.shot("refused", "A malformed serial is refused on the page, before anything moves; the input keeps the "
             "focus for the next scan. The shift's counters and the last units are on the right.")


def run(out: Path, progress=print) -> list[tuple[str, str]]:
    """Take every screenshot into ``out``; returns (name, caption) in order."""
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="compass-eol-shots-") as tmp:
        with PanelThread("sim", "five_pose", Path(tmp) / "data",
                         time_scale=15.0, operator="A. Operator") as p:
            d = chromium(*SIZE)
            try:
                d.get(p.url)
                cam = Camera(d, out, progress)
                _wait(d, _state("ready"), "the ready screen")
                cam.shot("ready", "Ready: the serial input has the focus (a barcode scanner types and sends Enter); "
                         "station, recipe with its hash, operator and software in the header.")
                _good_unit(d, cam)
                _bad_unit(d, p, cam)
                _station_fault(d, p, cam)
                _abort(d, p, cam)
                _refused(d, cam)
                return cam.shots
            finally:
                d.quit()


def gallery(shots: list[tuple[str, str]], out: Path, doc: Path) -> str:
    import os
    rel = Path(os.path.relpath(out.resolve(), doc.resolve().parent)).as_posix()
    return "\n\n".join(f"![{name}]({rel}/{name}.png)\n\n*{caption}*" for name, caption in shots)


def update_doc(doc: Path, body: str) -> None:
    """Replace the gallery between its markers in docs/panel.md (temp file and rename)."""
    import re

    from compass_eol.common.fileio import atomic_write_text
    text = doc.read_text(encoding="utf-8")
    pat = re.compile(r"<!-- BEGIN screenshots -->.*?<!-- END screenshots -->", re.S)
    block = ("<!-- BEGIN screenshots -->\nTaken with `compass-eol screenshots` (headless Chromium, the simulated "
             f"station, recipes/five_pose.toml).\n\n{body}\n<!-- END screenshots -->")
    if not pat.search(text):
        raise ValueError(f"{doc}: no <!-- BEGIN screenshots --> ... <!-- END screenshots --> section")
    atomic_write_text(doc, pat.sub(lambda _: block, text))
