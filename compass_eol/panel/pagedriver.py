"""The panel page driven as an operator does it, in a Selenium WebDriver: the browser tests and
``compass-eol screenshots`` share these steps. Waits are on what the page shows, bounded only so that a
broken panel fails instead of hanging."""

from __future__ import annotations

from compass_eol.common.errors import DeviceError

WAIT_S = 120
ESCAPE, ENTER, F2 = "\ue00c", "\ue007", "\ue032"


class PageTimeout(DeviceError, RuntimeError):
    """The page never showed what a step waited for."""


def wait(d, cond, what: str, timeout_s: float = WAIT_S):
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.support.ui import WebDriverWait
    try:
        return WebDriverWait(d, timeout_s, poll_frequency=0.05).until(lambda d: cond(d))
    except TimeoutException:
        raise PageTimeout(f"the page never showed {what}; it shows state "
                          f"{d.execute_script('return document.body.dataset.state')!r}, saying "
                          f"{d.execute_script(_SAYS)!r}") from None


_SAYS = "return ['ready-msg', 'queued', 'seat-text'].map(i => document.getElementById(i).textContent).join(' | ')"


def js(d, expr: str):
    return d.execute_script("return " + expr)


def state_is(name: str):
    return lambda d: js(d, "document.body.dataset.state") == name


def scan(d, serial: str) -> None:
    """A barcode scanner: a burst of keys ending in Enter, into whatever has the focus."""
    from selenium.webdriver.common.action_chains import ActionChains
    ActionChains(d).send_keys(serial + ENTER).perform()


def key(d, k: str, hold_s: float = 0.0) -> None:
    from selenium.webdriver.common.action_chains import ActionChains
    ActionChains(d).key_down(k).pause(hold_s).key_up(k).perform()


def type_serial(d, serial: str) -> None:
    """A scan into the ready screen's serial input, once it has the focus."""
    wait(d, lambda d: js(d, "document.activeElement.id") == "serial", "the serial input with focus")
    scan(d, serial)


def claim(d, operator: str = "op-7") -> None:
    """The operator takes control of the station at the bench (every page starts as a view)."""
    wait(d, lambda d: d.find_element("id", "claim").is_displayed(), "the claim button")
    d.find_element("id", "claim").click()
    field = d.find_element("id", "claim-operator")
    field.clear()
    field.send_keys(operator + ENTER)
    wait(d, lambda d: d.find_element("id", "seat").get_attribute("data-mine") == "1", "control of the station")


def hold_f2(d, screen: str) -> None:
    """The deliberate act a scanner cannot make: F2 held past the ``screen``'s settle time, until the page
    leaves that screen (a step confirmed, the armed units started, the next unit taken)."""
    wait(d, state_is(screen), f"the {screen} screen")
    here = js(d, "[Panel.state.state, Panel.state.step]")
    for _ in range(40):
        key(d, F2, 1.3)
        if d.execute_script("return Panel.state.state !== arguments[0] || Panel.state.step !== arguments[1]", *here):
            return
    raise PageTimeout(f"holding F2 never left the {screen} screen")


def recover_stage(d) -> None:
    """The station-down screen's held act (the stage not level, a run cut short): F2 held past its settle time
    until the panel levels and homes the stage (or is ready again)."""
    wait(d, lambda d: el_displayed(d, "recover"), "the held start of the recovery")
    for _ in range(20):
        key(d, F2, 1.3)
        if d.execute_script("return Panel.state.state === 'ready' || !!(Panel.state.down || {}).checking"):
            return
    raise PageTimeout("holding F2 never started the recovery")


def el_displayed(d, id_: str) -> bool:
    return d.find_element("id", id_).is_displayed()


def ready_after_estop_release(d) -> None:
    """Once the e-stop is released: ready, after the held recovery where the e-stop had stopped the stage off
    level (the panel then asks for it, as a person at the fixture would see)."""
    wait(d, lambda d: state_is("ready")(d) or el_displayed(d, "recover"), "ready, or the recovery offered")
    if not state_is("ready")(d):
        recover_stage(d)
    wait(d, state_is("ready"), "ready once the e-stop is released")


def confirm_step(d) -> None:
    hold_f2(d, "prompts")


def confirm_steps(d) -> None:
    while js(d, "Panel.state.state") == "prompts":
        confirm_step(d)


def start_motion(d) -> None:
    """The start act: the armed units started by F2 held (the only thing on the page that moves an axis)."""
    hold_f2(d, "armed")


def next_unit(d) -> None:
    """The verdict screen's own held act: the next unit, into ready (never into motion)."""
    hold_f2(d, "done")
