"""The station-down state: a fault of the fixture that needs a person (stations/attention.py) stops the
panel taking units until it is put right, and says what to do in the operator's words.

- The e-stop: "release the e-stop at the fixture"; the panel watches the drives and, once no drive
  reports it, checks the fixture and returns to ready by itself.
- Anything else (a drive alarm, a stuck axis, a device that does not answer): "call the technician".
  The technician signs in with the PIN of the station config, sees the devices' own lines (the
  ``doctor`` view of the fixture), may reset the alarms the station config lets a technician reset, and
  asks for the fixture check: only a fixture that passes it returns the panel to ready.

The operator's words are message keys with their parameters (the page renders them in its language);
the devices' own lines are kept as they are, for the technician.
"""

from __future__ import annotations

import asyncio
import dataclasses
import os
from pathlib import Path

from compass_eol.common.fileio import InputError, read_line
from compass_eol.fixture.probe import Check
from compass_eol.results.record import utc_now
from compass_eol.stations.attention import Attention, Need
from compass_eol.stations.offloop import Job, off_loop

from .access import MAX_SECRET_FILE_BYTES
from .i18n import english
from .seat import SeatRefused
from .technician import AccessPolicy, Caller, EventKind, EventLog, Technician

PIN_ENV = "COMPASS_EOL_TECHNICIAN_PIN"
DOWN = "down"
#: Wall seconds the fixture may take to answer a technician's check, and between e-stop polls.
CHECK_TIMEOUT_S = 60.0
ESTOP_POLL_S = 1.0

#: A device named by its driver, in the operator's words (the first name that matches).
_DEVICE_WORDS = (("azimuth", "device.turntable"), ("pitch", "device.tilt"), ("roll", "device.tilt"),
                 ("reference", "device.reference"))


class PinError(ValueError):
    """The technician PIN cannot be read (the panel then has no technician role)."""


def read_pin(cfg) -> str | None:
    """The technician's PIN: $COMPASS_EOL_TECHNICIAN_PIN, else the station config's technician_pin_file."""
    pin = os.environ.get(PIN_ENV, "")
    if not pin and cfg.panel.technician_pin_file:
        f = Path(cfg.panel.technician_pin_file)
        f = f if f.is_absolute() else Path(cfg.path).parent / f
        try:
            pin = read_line(f, MAX_SECRET_FILE_BYTES, "technician PIN file")
        except InputError as e:
            raise PinError(f"{cfg.path}: panel.technician_pin_file: {e}") from None
    if pin and not (4 <= len(pin) <= 32 and pin.isalnum()):
        raise PinError("the technician PIN: 4-32 letters or digits")
    return pin or None


@dataclasses.dataclass
class Down:
    attention: Attention
    #: The operator's instruction: a message key and its parameters.
    say: dict
    since_utc: str
    #: The fixture's lines from the last check (the technician's view), and what the last reset did.
    checks: list = dataclasses.field(default_factory=list)
    actions: list = dataclasses.field(default_factory=list)
    checking: bool = False

    @property
    def estop(self) -> bool:
        return self.attention.need == Need.ESTOP

    def public(self) -> dict:
        """What the screens show (the page shows the device lines on the technician's view only)."""
        return {"need": str(self.attention.need), "say": self.say, "since_utc": self.since_utc,
                "estop": self.estop, "checking": self.checking, "device": self.attention.device,
                "detail": self.attention.detail, "checks": self.checks, "actions": self.actions}


def instruction(a: Attention, alarm_text: str = "") -> dict:
    """The operator's words for ``a``: a message key with its parameters (the page's catalogue renders
    them) and the same in English ("text": for the API and the log)."""
    device = next((w for k, w in _DEVICE_WORDS if k in a.device), "device.fixture")
    key = {Need.ESTOP: "down.estop", Need.DRIVE_ALARM: "down.alarm", Need.AXIS_STUCK: "down.stuck",
           Need.DEVICE_SILENT: "down.silent"}[a.need]
    what = alarm_text or "an alarm"
    return {"key": key, "device": device, "what": what,
            "text": english(key, device=device, what=what)}


def alarm_words(a: Attention) -> str:
    """The alarm's own name from the detail line ("drive alarm 0x30 (overload)" -> "overload")."""
    d = a.detail
    if a.code is None or "(" not in d:
        return ""
    return d[d.index("(", d.index(f"{a.code:#04x}")) + 1:].split(")")[0] if f"{a.code:#04x}" in d else ""


class FixturePorts:
    """One owner of the fixture's ports at a time: the down check, a technician's reset and check each wait
    for the one before (two at once fail each other with "could not exclusively lock port"). A call that
    outlives its bound keeps the ports until its thread ends."""

    def __init__(self):
        self._lock = asyncio.Lock()
        #: Acts waiting for the ports (the technician's reset behind the down check, say).
        self.waiting = 0

    async def run(self, what: str, timeout_s: float, fn, *args):
        self.waiting += 1
        try:
            await self._lock.acquire()
        finally:
            self.waiting -= 1
        job = Job(what, fn, *args)
        try:
            return await job.wait(timeout_s)
        finally:
            if job.future.done():
                self._lock.release()


class Desk:
    """The panel's station-down state and the technician's actions on it, for one PanelControl."""

    def __init__(self, control):
        self.control = control
        p = control.cfg.panel
        self.events = EventLog(control.cfg.station_id, control.cfg.store_path, control.cfg.line_store)
        self.technician = Technician(read_pin(control.cfg), AccessPolicy(
            p.technician_lockout_after, p.technician_lockout_s, p.technician_idle_s),
            lambda: self.control.clock(), self.events)
        self.ports = FixturePorts()
        self.down: Down | None = None
        self.watch: asyncio.Task | None = None

    def go_down(self, attention: Attention) -> None:
        """The panel takes no unit until the fixture is put right; the e-stop is watched, anything else
        checked once for the technician's view."""
        self.control.state = DOWN
        self.down = Down(attention, instruction(attention, alarm_words(attention)), utc_now())
        watch = self._watch_estop() if self.down.estop else self._check_fixture(ready_if_ok=False)
        self.watch = asyncio.create_task(watch, name="panel-down")

    def close(self) -> None:
        if self.watch is not None:
            self.watch.cancel()

    @property
    def _fixture(self):
        return self.control.station.fixture, self.control.cfg.safety

    def _is_down(self) -> bool:
        return self.control.state == DOWN and self.down is not None

    async def _watch_estop(self) -> None:
        """Until the e-stop is released at the fixture (software never resets it): then the fixture check."""
        from compass_eol.stations.service import estop_pressed
        while self._is_down() and self.down.estop:
            try:
                pressed = await off_loop("asking the drives about the e-stop", 15.0, estop_pressed, *self._fixture)
            except Exception:
                pressed = None
            if pressed is False:
                await self._check_fixture(ready_if_ok=True)
                return
            await asyncio.sleep(ESTOP_POLL_S)

    def sign_in(self, pin: str, caller: Caller) -> dict:
        return {"key": self.technician.sign_in(pin, caller)}

    def sign_out(self, key: str, caller: Caller) -> None:
        self.technician.sign_out(key, caller)

    def station_ready(self) -> None:
        """The station is ready again: every technician's session ends with its down state."""
        self.technician.end_all("station ready")

    def _allowed(self, key: str) -> None:
        if not self.technician.ok(key):
            raise SeatRefused(403, "a technician's action: sign in with the technician PIN (signed out, or idle "
                              f"for more than {self.technician.policy.idle_s:g} s)")
        if not self._is_down():
            raise SeatRefused(409, "the station is not down")

    async def reset_alarms(self, key: str, caller: Caller) -> None:
        """The drive alarms the station config lets a technician reset, then the fixture check (each after the
        check that may still hold the ports: the one taken when the station went down)."""
        from compass_eol.stations.service import reset_alarms
        self._allowed(key)
        down = self.down
        try:
            down.actions = await self.ports.run("resetting drive alarms", CHECK_TIMEOUT_S, reset_alarms,
                                                *self._fixture)
        except Exception as e:
            self.events(EventKind.RESET, f"failed: {_line(e)}", caller)
            raise
        self.events(EventKind.RESET, "done", caller, actions=down.actions)
        await self._technician_check(caller)

    async def check(self, key: str, caller: Caller) -> None:
        """The technician asks for the fixture check; ready again only if it passes."""
        self._allowed(key)
        await self._technician_check(caller)

    async def _technician_check(self, caller: Caller) -> None:
        """The fixture check a technician asked for (or the one after a reset), recorded with its outcome."""
        down = self.down
        ready = await self._check_fixture(ready_if_ok=True)
        bad = [f"{c['device']}: {c['detail']}" for c in down.checks if not c["ok"]]
        self.events(EventKind.CHECK, "ready" if ready else "not ready", caller, **({"not_ready": bad} if bad else {}))

    async def _check_fixture(self, ready_if_ok: bool) -> bool:
        """The fixture's lines (the technician's view); ready again only when asked and every line is ok
        (a stuck axis answers like a good one: it needs a person's look, not only a check)."""
        from compass_eol.stations.service import fixture_ready
        down = self.down
        down.checking = True
        self.control.publish()
        try:
            checks = await self.ports.run("checking the fixture", CHECK_TIMEOUT_S, fixture_ready, *self._fixture)
        except Exception as e:
            checks = [Check("fixture check", False, _line(e))]
        down.checks = [{"device": c.device, "ok": c.ok, "detail": c.detail} for c in checks]
        down.checking = False
        if ready_if_ok and all(c.ok for c in checks) and self._is_down():
            await self.control.ready()
            return True
        self.control.publish()
        return False


def _line(e: Exception) -> str:
    return str(e).splitlines()[0] if str(e) else type(e).__name__
