"""``compass-eol screenshots``: the panel in each of its states, photographed in headless Chromium.

Runs the shipped fast recipe (five poses, two steps) on the simulated station (a panel in a thread, a fast clock, a
throw-away data directory) at 1280x720 and drives the page as an operator does (pagedriver.py): the
main flow (``tour``: ready, a step, armed, running, PASS, FAIL, the station down, the technician), each screen in
English, German and Chinese; then the e-stop, an Abort (Escape), a malformed serial, and a four-slot
cycle with an empty slot and a wrong unit. The pictures go to ``--out``; the gallery section of
docs/panel.md is rewritten to match. tests/test_panel_screens.py takes the same tour.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from compass_eol.common.errors import InputError
from compass_eol.sim.faults import parse_fault

from .browser import chromium
from .down import PIN_ENV
from .harness import PanelThread
from .pagedriver import (
    ENTER,
    ESCAPE,
    claim,
    confirm_steps,
    js,
    key,
    next_unit,
    scan,
    start_motion,
    state_is,
    type_serial,
    wait,
)

#: The smallest bench monitor the layout is made for (tests/test_panel_screens.py checks it).
SIZE = (1280, 720)
PIN = "2468"


class Camera:
    """Takes a screen's picture into ``out`` (None: none taken) after ``check(d, name)`` looked at it (the
    tests' check that nothing is cut and nothing left in English)."""

    def __init__(self, d, out: Path | None, progress, check=None):
        self.d, self.out, self.progress, self.check, self.shots = d, out, progress, check, []

    def shot(self, name: str, caption: str) -> None:
        if self.check is not None:
            self.check(self.d, name)
        if self.out is not None:
            self.d.save_screenshot(str(self.out / f"{name}.png"))
            self.progress(f"screenshots: {name}.png")
        self.shots.append((name, caption))


#: A serial a scanner may send that the station refuses (a space, a path, too long): the tour's refused screen.
BAD_SERIAL = "SIM 0001/../" + "x" * 60
#: The languages the main flow is photographed (and checked) in.
TOUR_LANGUAGES = ("en", "de", "zh-CN")


def set_language(d, lang: str) -> None:
    from selenium.webdriver.support.ui import Select
    Select(d.find_element("id", "lang")).select_by_value(lang)
    wait(d, lambda d: js(d, "document.documentElement.lang") == lang, f"the page in {lang}")


def _shots_in(d, cam: Camera, langs: tuple[str, ...], name: str, caption: str) -> None:
    """The screen on show, photographed in each of ``langs`` (``{lang}`` in the caption names it): one
    walk through the flow checks every language, where a walk per language would run its units again."""
    for lang in langs:
        if js(d, "document.documentElement.lang") != lang:
            set_language(d, lang)
        cam.shot(f"{name}-{lang}", caption.format(lang=lang))


def tour(d, p: PanelThread, cam: Camera, langs: tuple[str, ...] = TOUR_LANGUAGES) -> None:
    """The main flow, a picture of each screen in each of ``langs``: ready, the steps, armed, running, PASS,
    FAIL, the station down and the technician's view (control held by the page; the simulated unit on it)."""
    def shots(name: str, caption: str) -> None:
        _shots_in(d, cam, langs, name, caption)
    wait(d, state_is("ready"), "ready")
    shots("ready", "Ready ({lang}): the serial input has the focus for the scanner.")
    type_serial(d, BAD_SERIAL)
    wait(d, lambda d: js(d, "document.getElementById('ready-msg').textContent") != "", "the refusal")
    shots("refused", "A malformed serial refused whole ({lang}), before anything moves; the input keeps the "
          "focus for the next scan.")
    _tour_unit(d, p, shots, None)
    wait(d, lambda d: int(js(d, "document.getElementById('plot').dataset.points") or 0) > 50, "live points")
    shots("running", "Running ({lang}): phase, pose, the live heading error against the limits.")
    wait(d, state_is("done"), "the verdict")
    shots("pass", "PASS ({lang}): every measurement against its limit.")
    next_unit(d)
    _tour_unit(d, p, shots, "dead_axis")
    wait(d, state_is("done"), "the FAIL verdict")
    shots("fail", "FAIL ({lang}): the failed measurement named in the reason.")
    next_unit(d)
    p.sim.inject(parse_fault("alarm:azimuth"))          # the turntable's next move stops in alarm
    _tour_unit(d, p, shots, "good")
    wait(d, state_is("down"), "the station down")
    shots("down", "Station down ({lang}): what to do, in the operator's words.")
    _technician(d, shots)


def _technician(d, shots) -> None:
    """A wrong PIN, then the right one: the technician's view, then its reset."""
    d.execute_script("document.getElementById('tech').open = true")     # open, whatever the tour before left
    d.find_element("id", "tech-pin").send_keys("0000" + ENTER)
    wait(d, lambda d: js(d, "document.getElementById('tech-msg').textContent") != "", "the wrong PIN's answer")
    shots("pin-refused", "A wrong PIN ({lang}): said beside the form, with when to try again.")
    retry = time.monotonic() + 1.5                      # the first wrong PIN's delay: 1 s
    wait(d, lambda d: time.monotonic() > retry, "the wrong PIN's delay")
    d.find_element("id", "tech-pin").send_keys(PIN + ENTER)
    wait(d, lambda d: "0x30" in js(d, "document.getElementById('tech-checks').textContent"), "the fixture check")
    shots("technician", "The technician's view ({lang}): the devices' own lines, the reset.")
    d.find_element("id", "tech-reset").click()
    wait(d, state_is("ready"), "ready after the reset")


def _tour_unit(d, p: PanelThread, shots, kind: str | None) -> None:
    """A unit scanned, its steps and its armed start (pictured for the first unit: ``kind`` None; else one
    of that kind placed first, "good" for a good one), started."""
    wait(d, state_is("ready"), "ready")
    if kind is not None:
        p.sim.place_unit(12 if kind == "good" else 11, kind=None if kind == "good" else kind)
    type_serial(d, p.control.sim.on_fixture()["1"])
    wait(d, lambda d: js(d, "document.body.dataset.state") in ("prompts", "armed"), "the unit placed")
    if kind is None and js(d, "document.body.dataset.state") == "prompts":
        shots("prompt", "A step of the recipe ({lang}): F2 held confirms it, never a scan.")
    confirm_steps(d)
    wait(d, state_is("armed"), "the armed start")
    if kind is None:
        shots("armed", "Armed ({lang}): only F2 (or the button) held starts the motion.")
    start_motion(d)


def _estop(d, p: PanelThread, cam: Camera):
    p.sim.inject(parse_fault("estop"))                 # pressed while idle: the idle watch finds it
    wait(d, state_is("down"), "the e-stop")
    cam.shot("estop", "The e-stop, shown as such: release it at the fixture. Software never resets it; the "
             "panel returns to ready by itself once it is released and the fixture checks out.")
    p.sim.release_estop()
    wait(d, state_is("ready"), "ready after the e-stop")


def _abort(d, p: PanelThread, cam: Camera):
    _tour_unit(d, p, lambda name, caption: _shots_in(d, cam, ("en",), name, caption), "good")
    wait(d, lambda d: js(d, "document.getElementById('run-pose').textContent").startswith("pose 2"), "pose 2")
    key(d, ESCAPE)
    wait(d, state_is("done"), "the ABORTED verdict")
    cam.shot("aborted", "ABORTED: Escape (or the Abort button) takes the same path as Ctrl-C: axes stopped and "
             "the stage levelled before anything is stored.")
    next_unit(d)


def slots_tour(d, p: PanelThread, cam: Camera) -> None:
    """A four-slot cycle (stations/sim4.toml): slot 4 marked empty, slot 2 scanned with another unit's
    serial; running and the cycle's verdicts, in every tour language."""
    claim(d, "A. Operator")
    on = p.control.sim.on_fixture()
    d.find_element("css selector", '#slot-inputs input.empty-box[data-slot="4"]').click()
    d.find_element("css selector", '#slot-inputs input.serial[data-slot="1"]').click()
    for serial in (on["1"], "SIM999999", on["3"]):
        scan(d, serial)
    start_motion(d)
    wait(d, state_is("running"), "the cycle")
    wait(d, lambda d: js(d, "document.getElementById('run-phase').textContent") == "calibration", "motion")
    cam.shot("slots-running", "A four-slot fixture: a tile per slot with its unit's phase, one motion "
             "for the cycle.")
    wait(d, state_is("done"), "the cycle's verdicts")
    for lang in TOUR_LANGUAGES:
        set_language(d, lang)
        cam.shot("slots-done" + ("" if lang == "en" else f"-{lang}"), f"The cycle's verdicts ({lang}), a tile "
                 "per slot, readable from two metres: slot 2 held another unit than the one scanned (WRONG UNIT, "
                 "nothing stored), slot 4 was marked empty. The shift counts units, not cycles.")


def _slots(out: Path, tmp: str, progress) -> list[tuple[str, str]]:
    with PanelThread("sim4", "quick", Path(tmp) / "data4", time_scale=6.0, operator="A. Operator") as p:
        d = chromium(*SIZE)
        try:
            d.get(p.url)
            cam = Camera(d, out, progress)
            slots_tour(d, p, cam)
            return cam.shots
        finally:
            d.quit()


def run(out: Path, progress=print) -> list[tuple[str, str]]:
    """Take every screenshot into ``out``; returns (name, caption) in order."""
    out.mkdir(parents=True, exist_ok=True)
    os.environ[PIN_ENV] = PIN           # this process's demo PIN, typed by the camera
    with tempfile.TemporaryDirectory(prefix="compass-eol-shots-") as tmp:
        with PanelThread("sim", "fast", Path(tmp) / "data", time_scale=15.0, operator="A. Operator") as p:
            d = chromium(*SIZE)
            try:
                d.get(p.url)
                cam = Camera(d, out, progress)
                wait(d, state_is("ready"), "the ready screen")
                cam.shot("view", "Every screen starts as a view: it shows who holds the station's control and "
                         "has nothing to press. The operator takes control at the bench.")
                claim(d, "A. Operator")
                tour(d, p, cam)
                set_language(d, "en")
                _estop(d, p, cam)
                _abort(d, p, cam)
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
             f"station, recipes/fast.toml, at 1280x720).\n\n{body}\n<!-- END screenshots -->")
    if not pat.search(text):
        raise InputError(f"{doc}: no <!-- BEGIN screenshots --> ... <!-- END screenshots --> section")
    atomic_write_text(doc, pat.sub(lambda _: block, text))
