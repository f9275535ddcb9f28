"""One controlling screen: the operator's, claimed at the bench; every other screen is a view.

A screen claims control with the operator's id and gets a key (kept in that browser tab only, or by a
line controller's client) that every control action must carry in ``X-Control-Key``. A second screen
cannot take control while a unit is being placed or running, and only takes it over between units by
an explicit takeover, which is recorded like every claim and release, with the operator's id and the
time, in ``<data_dir>/panel/control-<station>.jsonl`` and in the log. The key is compared in constant
time and never logged; the journal holds who and when, never the key.
"""

from __future__ import annotations

import dataclasses
import hmac
import json
import logging
import secrets
from pathlib import Path

from compass_eol.results.record import utc_now

log = logging.getLogger(__name__)


class SeatRefused(Exception):
    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


@dataclasses.dataclass
class Holder:
    key: str
    operator: str
    since_utc: str
    #: What the screen called itself ("bench", "line controller"): shown to the views.
    screen: str
    #: A public name for this claim: a screen knows it holds control when the state names its claim.
    claim: str = dataclasses.field(default_factory=lambda: secrets.token_hex(6))


class ControlSeat:
    def __init__(self, journal: Path):
        self.journal = journal
        self.holder: Holder | None = None

    def public(self) -> dict:
        """Who holds control, as every screen may see it (never the key)."""
        h = self.holder
        return {"held": h is not None, "operator": h.operator if h else "", "since_utc": h.since_utc if h else "",
                "screen": h.screen if h else "", "claim": h.claim if h else ""}

    def claim(self, operator: str, screen: str, takeover: bool, busy: bool) -> Holder:
        """A new key for this screen; refused while another screen holds control, unless ``takeover``
        between units (``busy``: a unit is being placed or running)."""
        h = self.holder
        if h is not None and not takeover:
            raise SeatRefused(409, f"control is held by {h.operator or 'an operator'} ({h.screen}) since "
                              f"{h.since_utc}: they release it, or take it over between units")
        if h is not None and busy:
            raise SeatRefused(409, f"a unit is in progress on {h.operator or 'the operator'}'s screen: take over "
                              "once it is done")
        if h is not None:
            self._record("taken over", h.operator, h.screen, by=operator)
        self.holder = Holder(secrets.token_urlsafe(24), operator, utc_now(), screen)
        self._record("claimed", operator, screen)
        return self.holder

    def release(self, key: str) -> None:
        self.check(key)
        h, self.holder = self.holder, None
        self._record("released", h.operator, h.screen)

    def check(self, key: str) -> Holder:
        """The holder, if ``key`` is its key; else 403 naming who holds control."""
        h = self.holder
        if h is None:
            raise SeatRefused(403, "no screen holds control of this station: claim it first")
        if not key or not hmac.compare_digest(key.encode(), h.key.encode()):
            raise SeatRefused(403, f"this screen is a view: control is held by {h.operator or 'an operator'} "
                              f"({h.screen}) since {h.since_utc}")
        return h

    def set_operator(self, key: str, operator: str) -> None:
        h = self.check(key)
        if operator != h.operator:
            self._record("operator changed", operator, h.screen, was=h.operator)
            h.operator = operator

    def _record(self, event: str, operator: str, screen: str, **extra) -> None:
        # one line appended to a local file, as the log handler writes its line on the same loop
        entry = {"utc": utc_now(), "event": event, "operator": operator, "screen": screen, **extra}
        log.info("panel control %s: %s", event, json.dumps(entry, ensure_ascii=False))
        try:
            self.journal.parent.mkdir(parents=True, exist_ok=True)
            with open(self.journal, "a", encoding="utf-8") as f:
                f.write(json.dumps(entry, ensure_ascii=False) + "\n")
        except OSError as e:             # the seat works without its journal; the log has the entry
            log.warning("panel control journal %s not written: %s", self.journal, e)
