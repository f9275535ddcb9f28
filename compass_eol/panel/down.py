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

import dataclasses
import hmac
import os
import secrets
from pathlib import Path

from compass_eol.stations.attention import Attention, Need

from .i18n import english

PIN_ENV = "COMPASS_EOL_TECHNICIAN_PIN"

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
            pin = f.read_text(encoding="utf-8").splitlines()[0].strip()
        except (OSError, UnicodeDecodeError, IndexError) as e:
            raise PinError(f"{f}: technician PIN file unreadable or empty "
                           f"({getattr(e, 'strerror', None) or type(e).__name__})") from None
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


class Technician:
    """The technician's sign-in: the PIN against the configured one, a session key for the screen."""

    def __init__(self, pin: str | None):
        self.pin = pin
        self.keys: set[str] = set()

    @property
    def available(self) -> bool:
        return self.pin is not None

    def sign_in(self, pin: str) -> str:
        if self.pin is None or not hmac.compare_digest(pin.encode(), self.pin.encode()):
            raise PermissionError("wrong technician PIN" if self.pin else "this panel has no technician PIN "
                                  "(panel.technician_pin_file or $COMPASS_EOL_TECHNICIAN_PIN)")
        key = secrets.token_urlsafe(24)
        self.keys.add(key)
        return key

    def ok(self, key: str) -> bool:
        return any(hmac.compare_digest(key.encode(), k.encode()) for k in self.keys)

    def sign_out(self, key: str) -> None:
        self.keys.discard(key)
