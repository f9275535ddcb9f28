"""One controlling screen: the operator's, claimed at the bench; every other screen is a view.

A screen claims control with the operator's id and gets a key (kept in that browser tab only, or by a
line controller's client) that every control action must carry in ``X-Control-Key``. The claim is a
lease: the holder renews it (``renew``; every action it takes renews it too), and a holder silent for
longer than the lease (a closed tab, a tablet out of battery) has lost it: any screen may then take
over, whatever the phase. A live holder is taken over only between units. Every takeover names the
operator who takes over (a unit in progress, or someone else's screen: who did it is on record);
taking over never starts or stops anything. Claims, takeovers and releases are recorded with the
operator's id, the screens and the time in ``<data_dir>/panel/control-<station>.jsonl`` and in the
log. The key is compared in constant time and never logged; the journal holds who and when, never the
key. The lease is counted on the monotonic ``clock`` the seat is given (a test steps its own).
"""

from __future__ import annotations

import dataclasses
import hmac
import json
import logging
import secrets
import time
from collections.abc import Callable
from pathlib import Path

from compass_eol.common.errors import BadInputError
from compass_eol.results.record import utc_now

log = logging.getLogger(__name__)


class SeatRefused(BadInputError):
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
    #: When the holder was last heard from (the seat's monotonic clock): a claim, a renewal, an action.
    renewed: float = 0.0


class ControlSeat:
    def __init__(self, journal: Path, lease_s: float = 15.0, clock: Callable[[], float] = time.monotonic,
                 phase: Callable[[], str] = lambda: ""):
        self.journal, self.lease_s, self.clock = journal, lease_s, clock
        #: The panel's state, named in a takeover's record (a unit in its steps, running, or none).
        self.phase = phase
        self.holder: Holder | None = None

    def lapsed(self) -> bool:
        """The holder has been silent longer than its lease: any screen may take over."""
        h = self.holder
        return h is not None and self.clock() - h.renewed > self.lease_s

    def public(self) -> dict:
        """Who holds control, as every screen may see it (never the key)."""
        h = self.holder
        return {"held": h is not None, "operator": h.operator if h else "", "since_utc": h.since_utc if h else "",
                "screen": h.screen if h else "", "claim": h.claim if h else "", "lapsed": self.lapsed()}

    def claim(self, operator: str, screen: str, takeover: bool, busy: bool) -> Holder:
        """A new key for this screen; refused while another screen holds control, unless ``takeover``: of a
        lapsed lease in any phase, of a live one between units (``busy``: a unit is placed or running)."""
        h = self.holder
        if h is not None:
            self._take_over(h, operator, screen, takeover, busy)
        self.holder = Holder(secrets.token_urlsafe(24), operator, utc_now(), screen, renewed=self.clock())
        self._record("claimed", operator, screen)
        return self.holder

    def _take_over(self, h: Holder, operator: str, screen: str, takeover: bool, busy: bool) -> None:
        lapsed, who = self.lapsed(), f"{h.operator or 'an operator'} ({h.screen})"
        if not takeover:
            raise SeatRefused(409, f"control is held by {who} since {h.since_utc}: they release it, or take it "
                              "over")
        if busy and not lapsed:
            raise SeatRefused(409, f"a unit is in progress on {who}, whose screen is live: take over once it is "
                              f"done, or once that screen has been silent for {self.lease_s:g} s")
        if not operator:
            raise SeatRefused(400, "enter your operator id to take over control (the takeover is recorded)")
        silent_s = round(self.clock() - h.renewed, 1)
        self._record("taken over", h.operator, h.screen, by=operator, by_screen=screen, phase=self.phase(),
                     lapsed=lapsed, silent_s=silent_s)

    def release(self, key: str) -> None:
        self.check(key)
        h, self.holder = self.holder, None
        self._record("released", h.operator, h.screen)

    def check(self, key: str) -> Holder:
        """The holder, if ``key`` is its key (its lease then runs again from now: a lapsed one too, until
        another screen has taken over; the page's renewal is this check); else 403 naming who holds control."""
        h = self.holder
        if h is None:
            raise SeatRefused(403, "no screen holds control of this station: claim it first")
        if not key or not hmac.compare_digest(key.encode(), h.key.encode()):
            raise SeatRefused(403, f"this screen is a view: control is held by {h.operator or 'an operator'} "
                              f"({h.screen}) since {h.since_utc}")
        h.renewed = self.clock()            # every action of the holder shows it is there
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
