"""Motion only on the start act (issue 33), in a real headless Chromium on the simulated station: no key, no
scan, no burst and no held key but F2 held on the armed screen starts the turntable or takes a unit into
motion, for a recipe without steps and for recipes with them, in production and in engineering mode; two
scans with no gap are two whole serials; F2 too early says so on the screen the operator looks at.

Motion is read off the simulator (the turntable drive's requests, every axis's ``moving``) and off the
panel's own state, after the page shows the state the keystrokes led to: nothing here waits on a clock."""

from __future__ import annotations

from pathlib import Path

import pytest

from compass_eol.panel.control import HOLD_S
from compass_eol.panel.harness import PanelThread
from compass_eol.panel.pagedriver import ENTER, ESCAPE, F2, claim, confirm_steps, js, key, next_unit, scan, \
    start_motion, state_is, type_serial, wait

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[1]
STATION = ROOT / "compass_eol" / "stations" / "sim.toml"
RECIPES = ROOT / "compass_eol" / "recipes"
SPACE = " "


def _el(d, id_):
    return d.find_element("id", id_)


def _pose(p) -> dict[str, float]:
    """Where the turntable and the stage are (the simulator's own axes, not what the station thinks)."""
    return {name: a["position_deg"] for name, a in p.sim.snapshot()["axes"].items()}


def _still(p, pose: dict[str, float]) -> bool:
    """No axis moving or moved since ``pose``, and the panel not running a unit."""
    axes = p.sim.snapshot()["axes"]
    return (not any(a["moving"] for a in axes.values()) and _pose(p) == pose
            and p.control.state != "running")


def _moving(p, pose: dict[str, float]) -> bool:
    return _pose(p) != pose or any(a["moving"] for a in p.sim.snapshot()["axes"].values())


def _shown(d, state: str) -> None:
    """The page shows ``state`` and every request the keys before it made has been answered."""
    wait(d, lambda d: state_is(state)(d) and js(d, "Panel.inflight") == 0, f"the {state} screen, settled")


def _keys_that_never_start(d) -> None:
    """Everything a scanner or a stray hand can do at the bench but the start act."""
    key(d, ENTER, 2 * HOLD_S)                                # Enter held past the start's hold: a scanner's Enter
    key(d, SPACE, 1.5)                                       # Space held (never a button's click)
    for _ in range(3):
        scan(d, "")                                          # empty Enters
    key(d, F2, 0.2)                                          # a tap of F2, not a hold


def _placed(d) -> None:
    wait(d, lambda d: js(d, "Panel.state.state") in ("prompts", "armed"), "the unit's steps or its armed start")


def _settled(d) -> None:
    wait(d, lambda d: js(d, "Date.now() - Panel.shownAt > 1000 * Panel.state.header.settle_s"), "the screen settled")


# a recipe without steps and one with them, in production; engineering mode on the one with steps (fast.toml's
# steps are five_pose.toml's: its run would only repeat the held keys' 30 s)
@pytest.mark.parametrize(("recipe", "engineering"), [("quick.toml", False), ("five_pose.toml", False),
                                                     ("five_pose.toml", True)],
                         ids=["quick-production", "five_pose-production", "five_pose-engineering"])
@pytest.mark.slow
def test_no_key_scan_or_burst_moves_anything_only_f2_held_on_the_armed_screen_does(tmp_path, browser, recipe,
                                                                                   engineering):
    with PanelThread(STATION, RECIPES / recipe, tmp_path / "data", engineering=engineering) as p:
        d = browser()
        d.get(p.url)
        claim(d)
        rest = _pose(p)
        # serial_from_unit: two empty Enters read the serial from the unit, and only arm its start
        type_serial(d, "")
        wait(d, lambda d: "Enter again" in _el(d, "ready-msg").text, "the question, asked once")
        scan(d, "")
        _placed(d)
        confirm_steps(d)                                     # F2 held on each step: never a start
        _shown(d, "armed")
        assert _still(p, rest) and _el(d, "armed-serial").text == "(serial read from the unit)"
        _keys_that_never_start(d)
        scan(d, "SIM000042")                                 # a scan on the armed screen: kept, not a start
        wait(d, lambda d: "SIM000042" in _el(d, "queued").text, "the scan kept for the next unit")
        _shown(d, "armed")
        assert _still(p, rest)
        _settled(d)
        key(d, F2, 0.2)                                      # let go too soon: said on this screen
        wait(d, lambda d: "Keep holding" in _el(d, "armed-msg").text, "the hold asked for on the armed screen")
        assert _still(p, rest)
        key(d, ESCAPE)                                       # cancelled before motion
        _shown(d, "ready")
        assert _still(p, rest)

        serial = p.control.sim.on_fixture()["1"]
        type_serial(d, serial)                               # a scan: the serial checked, the start armed
        _placed(d)
        _keys_that_never_start(d)                            # on the first step (or the armed screen)
        confirm_steps(d)
        _shown(d, "armed")
        _keys_that_never_start(d)
        _shown(d, "armed")
        assert _still(p, rest) and _el(d, "armed-serial").text == serial
        start_motion(d)                                      # the start act: F2 held on the armed screen
        wait(d, lambda d: _moving(p, rest), "the turntable moving")
        assert js(d, "Panel.state.units[0].serial") == serial
        wait(d, lambda d: js(d, "Panel.state.run.phase") == "calibration", "calibration running")
        key(d, ESCAPE)                                       # aborted: the verdict screen comes sooner
        _shown(d, "done")
        moved = _pose(p)
        _keys_that_never_start(d)                            # on the verdict screen: no next unit, no motion
        scan(d, "SIM000077")
        wait(d, lambda d: "SIM000077" in _el(d, "queued").text, "the scan kept for the next unit")
        _shown(d, "done")
        assert _still(p, moved)
        next_unit(d)                                         # the verdict screen's own held act
        _shown(d, "ready")
        assert _still(p, moved) and _el(d, "serial").get_attribute("value") == "SIM000077"
        _keys_that_never_start(d)                            # a held Enter arms the kept serial, nothing more
        wait(d, lambda d: js(d, "Panel.state.state") in ("prompts", "armed", "done"), "the kept serial checked")
        assert _still(p, moved)


@pytest.mark.parametrize("recipe", ["quick.toml", "fast.toml"])
def test_two_scans_with_no_gap_are_two_whole_serials(tmp_path, browser, recipe):
    with PanelThread(STATION, RECIPES / recipe, tmp_path / "data") as p:
        d = browser()
        d.get(p.url)
        claim(d)
        rest = _pose(p)
        serial = p.control.sim.on_fixture()["1"]
        type_serial(d, serial + ENTER + "SIM000077")        # the second burst right behind the first's Enter
        wait(d, lambda d: js(d, "Panel.state.queued").__contains__("SIM000077"), "the second scan kept, whole")
        state = js(d, "Panel.state")
        assert state["state"] == ("armed" if recipe == "quick.toml" else "prompts")
        assert [u["serial"] for u in state["units"]] == [serial] and state["queued"] == ["SIM000077"]
        assert _still(p, rest)


@pytest.mark.parametrize("recipe, screen, line", [("fast.toml", "prompts", "prompt-msg"),
                                                  ("quick.toml", "armed", "armed-msg")])
def test_f2_before_the_screen_settled_says_wait_on_that_screen(tmp_path, browser, monkeypatch, recipe, screen,
                                                               line):
    import compass_eol.panel.control as control
    monkeypatch.setattr(control, "SETTLE_S", 600.0)          # every F2 of this test comes too early
    with PanelThread(STATION, RECIPES / recipe, tmp_path / "data") as p:
        d = browser()
        d.get(p.url)
        claim(d)
        rest = _pose(p)
        type_serial(d, p.control.sim.on_fixture()["1"])
        wait(d, state_is(screen), f"the {screen} screen")
        key(d, F2, 1.5)
        wait(d, lambda d: _el(d, line).is_displayed() and "only just come up" in _el(d, line).text,
             f"the hint on the {screen} screen")
        assert not _el(d, "ready-msg").is_displayed() and js(d, "Panel.state.state") == screen
        assert _still(p, rest)
