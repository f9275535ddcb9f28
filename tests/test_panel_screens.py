"""The main flow's screens at a bench monitor's 1280x720, in each language, as a reader sees them: nothing cut
off its box; in German and Chinese no English word left (the page's visible text against the catalogues);
each screen's act and message on screen without scrolling. The tour is the screenshots command's own
(panel/screenshots.py), so the pictures in docs/panel.md are the screens checked here."""

from __future__ import annotations

from pathlib import Path

import pytest

from compass_eol.panel.down import PIN_ENV
from compass_eol.panel.harness import PanelThread
from compass_eol.panel.pagecheck import clipped, out_of_view, untranslated
from compass_eol.panel.pagedriver import claim
from compass_eol.panel.screenshots import BAD_SERIAL, PIN, TOUR_LANGUAGES, Camera, slots_tour, tour

from .pg import require_service

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[1]
FAST = ROOT / "compass_eol" / "recipes" / "fast.toml"
OPERATOR = "A. Operator"


def _data(p: PanelThread) -> tuple[str, ...]:
    """What is the run's own on every screen, in any language: serials, names, the devices' own lines."""
    s = p.control.snapshot(live=False)
    h = s["header"]
    steps = tuple(text for prompt in p.control.recipe.prompts for text in (prompt.text, *dict(prompt.texts).values()))
    return (h["station"], h["line"] or "", h["recipe"]["name"], h["recipe"]["version"], OPERATOR, h["software"],
            BAD_SERIAL,
            *steps, *p.control.sim.on_fixture().values(), *(u.get("serial") or "" for u in s["units"]))


@pytest.mark.slow
def test_every_screen_of_the_main_flow_fits_1280x720_and_speaks_each_language(tmp_path, monkeypatch):
    from compass_eol.panel.browser import BrowserMissing, chromium
    monkeypatch.setenv(PIN_ENV, PIN)
    found: dict[str, list[str]] = {}
    with PanelThread("sim", FAST, tmp_path / "data", time_scale=20.0, operator=OPERATOR) as p:
        try:
            d = chromium(1280, 720)
        except BrowserMissing as e:
            require_service(str(e))
        try:
            d.get(p.url)
            claim(d, OPERATOR)

            def check(d, name):
                lang = next(lang for lang in TOUR_LANGUAGES if name.endswith("-" + lang))
                bad = clipped(d) + untranslated(d, lang, _data(p) + _device_lines(d)) + \
                    out_of_view(d, name.removesuffix("-" + lang))
                if bad:
                    found[name] = bad
            cam = Camera(d, None, print, check)
            tour(d, p, cam)
        finally:
            d.quit()
    assert found == {}
    screens = ("ready", "refused", "prompt", "armed", "running", "pass", "fail", "down", "pin-refused", "technician")
    assert [name for name, _ in cam.shots] == [f"{s}-{lang}" for s in screens for lang in TOUR_LANGUAGES]


def _device_lines(d) -> tuple[str, ...]:
    """The technician's view keeps the devices' own lines as they are (docs/panel.md): data, not text."""
    return tuple(d.execute_script(
        "return Array.from(document.querySelectorAll('#tech-checks li, #tech-checks td')).map(e => e.textContent)"))


@pytest.mark.slow
def test_a_four_slot_cycles_tiles_fit_1280x720_in_every_language(tmp_path):
    from compass_eol.panel.browser import BrowserMissing, chromium
    found: dict[str, list[str]] = {}
    with PanelThread("sim4", "quick", tmp_path / "data", time_scale=6.0, operator=OPERATOR) as p:
        try:
            d = chromium(1280, 720)
        except BrowserMissing as e:
            require_service(str(e))
        try:
            d.get(p.url)

            def check(d, name):
                lang = next((lang for lang in TOUR_LANGUAGES if name.endswith("-" + lang)), "en")
                wrong = tuple(u.get("reason") or "" for u in p.control.snapshot(live=False)["units"])
                bad = clipped(d) + untranslated(d, lang, _data(p) + ("SIM999999",) + wrong)
                if bad:
                    found[name] = bad
            slots_tour(d, p, Camera(d, None, print, check))
        finally:
            d.quit()
    assert found == {}            # EMPTY ran 17 px past its tile at 1280x720
