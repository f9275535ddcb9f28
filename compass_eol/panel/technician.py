"""The technician's access to a station that is down: a PIN that cannot be guessed, a session that ends,
and a record of every act (issue 33; docs/panel.md, "Station down").

- A wrong PIN earns its client (its remote address) a delay that doubles with each wrong PIN in a row
  (1 s, 2 s, 4 s, ... never longer than the lockout); a sign-in inside it is refused (429) with the
  seconds left, never slept on. ``lockout_after`` wrong PINs in a row, from any clients together, lock the
  technician sign-in of the whole station for ``lockout_s``, the right PIN too (423): a brute force spread
  over many clients is stopped as well (the price: such a flood also keeps the technician out until the
  lockout ends, which the record shows).
- A session ends at sign-out, at the station's next ready, and after ``idle_s`` without an act.
- Every sign-in, wrong PIN, lockout, reset, check and sign-out goes to the log (info) and to the results
  store's ``station_events``, off the event loop; a store that fails is a warning, never a lost act.
  A sign-in refused inside a delay or a lockout is answered, not recorded (a flood would fill the store).

Times are on an injected monotonic clock (tests step it); the record's times are UTC.
"""

from __future__ import annotations

import asyncio
import dataclasses
import datetime as dt
import hmac
import json
import logging
import math
import secrets
from collections.abc import Callable

from compass_eol.results.station_events import EventKind, StationEvent, write_event
from compass_eol.stations.offloop import off_loop

from .seat import SeatRefused

log = logging.getLogger(__name__)
#: The delay after a client's first wrong PIN; it doubles with each further one.
FIRST_DELAY_S = 1.0
#: Wall seconds a station event's write may take (the station's store, then the line's).
RECORD_TIMEOUT_S = 20.0


@dataclasses.dataclass(frozen=True)
class AccessPolicy:
    """[panel] technician_lockout_after, technician_lockout_s, technician_idle_s."""

    lockout_after: int = 5
    lockout_s: float = 300.0
    idle_s: float = 600.0


@dataclasses.dataclass(frozen=True)
class Caller:
    """Who asks: the remote address, and the name the screen gives itself (X-Screen), if any."""

    address: str
    screen: str = ""

    def name(self) -> str:
        return f"{self.address} ({self.screen})" if self.screen else self.address


class TechnicianRefused(SeatRefused):
    """A technician's request refused; ``retry_after_s``: when a sign-in may be tried again (429, 423)."""

    def __init__(self, status: int, msg: str, retry_after_s: float | None = None):
        super().__init__(status, msg)
        self.retry_after_s = retry_after_s

    @property
    def doc(self) -> dict:
        return {} if self.retry_after_s is None else {"retry_after_s": self.retry_after_s}

    @property
    def headers(self) -> dict | None:
        return None if self.retry_after_s is None else {"Retry-After": str(math.ceil(self.retry_after_s))}


@dataclasses.dataclass
class _Session:
    caller: Caller
    last_act: float


@dataclasses.dataclass
class _Tries:
    """A client's wrong PINs in a row, and the instant its next sign-in may come."""

    wrong: int = 0
    not_before: float = 0.0


class EventLog:
    """Station events to the log at once and to the store in order, off the loop, one write at a time."""

    def __init__(self, station_id: str, store_path, line_url: str | None):
        self.station_id, self.store_path, self.line_url = station_id, store_path, line_url
        self._writing = asyncio.Lock()
        self.pending: set[asyncio.Task] = set()

    def __call__(self, kind: EventKind, outcome: str, caller: Caller, **detail) -> None:
        ev = StationEvent(self.station_id, kind, outcome, caller.name(), detail)
        log.info("technician %s: %s", kind, json.dumps(ev.row(), ensure_ascii=False, default=str))
        task = asyncio.get_running_loop().create_task(self._write(ev), name="station-event")
        self.pending.add(task)
        task.add_done_callback(self.pending.discard)

    async def _write(self, ev: StationEvent) -> None:
        async with self._writing:
            try:
                missed = await off_loop("recording a station event", RECORD_TIMEOUT_S, write_event,
                                        self.store_path, self.line_url, ev)
            except Exception as e:      # a hung store: the act stands, the record says why it is missing
                missed = [f"{type(e).__name__}: {e}"]
        for line in missed:
            log.warning("station event %s (%s) not recorded: %s", ev.kind, ev.outcome, line)

    async def drain(self) -> None:
        """Every event recorded (or warned about): before the panel stops."""
        while self.pending:
            await asyncio.gather(*list(self.pending), return_exceptions=True)


class Technician:
    """The technician's sign-in: the PIN against the configured one, slowly, and a session key per screen."""

    def __init__(self, pin: str | None, policy: AccessPolicy, clock: Callable[[], float],
                 record: Callable[..., None]):
        self.pin, self.policy, self.clock, self.record = pin, policy, clock, record
        self.sessions: dict[str, _Session] = {}
        self.tries: dict[str, _Tries] = {}
        #: Wrong PINs in a row from every client together (the lockout counts these), and its end.
        self.wrong = 0
        self.locked_until: float | None = None

    @property
    def available(self) -> bool:
        return self.pin is not None

    def resume(self, events: list[dict], now_utc: dt.datetime) -> None:
        """Where the PIN's count stood before this panel started (its events of the last lockout_s, oldest
        first): a lockout still running goes on to its end, wrong PINs in a row go on counting. A restart
        (a crash, systemd's) must not be a way round the lockout."""
        for ev in events:
            if ev.get("kind") == EventKind.SIGN_IN:
                self.wrong, self.locked_until = 0, None
            elif ev.get("kind") == EventKind.WRONG_PIN:
                self.wrong = int(ev.get("in_a_row") or self.wrong + 1)
            elif ev.get("kind") == EventKind.LOCKOUT:
                at = dt.datetime.fromisoformat(ev["recorded_utc"])
                left = float(ev.get("for_s") or self.policy.lockout_s) - (now_utc - at).total_seconds()
                self.wrong, self.locked_until = 0, self.clock() + left if left > 0 else None
        if self.wrong >= self.policy.lockout_after:          # the lockout's own event was lost: count afresh
            self.wrong = 0

    def sign_in(self, pin: str, caller: Caller) -> str:
        if self.pin is None:
            raise TechnicianRefused(403, "this panel has no technician PIN (panel.technician_pin_file or "
                                    "$COMPASS_EOL_TECHNICIAN_PIN)")
        now = self.clock()
        self._refuse_if_waiting(now, caller)
        if not hmac.compare_digest(pin.encode(), self.pin.encode()):
            self._wrong_pin(now, caller)
        self.tries.pop(caller.address, None)
        self.wrong = 0
        key = secrets.token_urlsafe(24)
        self.sessions[key] = _Session(caller, now)
        self.record(EventKind.SIGN_IN, "ok", caller)
        return key

    def _refuse_if_waiting(self, now: float, caller: Caller) -> None:
        if self.locked_until is not None and now < self.locked_until:
            left = round(self.locked_until - now, 1)
            raise TechnicianRefused(423, f"technician sign-in locked after {self.policy.lockout_after} wrong PINs: "
                                    f"try again in {left:g} s", left)
        self.locked_until = None
        tries = self.tries.get(caller.address)
        if tries is not None and now < tries.not_before:
            left = round(tries.not_before - now, 1)
            raise TechnicianRefused(429, f"too soon after a wrong PIN: try again in {left:g} s", left)

    def _wrong_pin(self, now: float, caller: Caller):
        """Recorded, then refused: the client's delay doubled, or the whole station locked out."""
        tries = self.tries.setdefault(caller.address, _Tries())
        tries.wrong += 1
        self.wrong += 1
        if self.wrong >= self.policy.lockout_after:
            self.record(EventKind.WRONG_PIN, "refused", caller, in_a_row=self.wrong)
            self.record(EventKind.LOCKOUT, "locked", caller, wrong_pins=self.wrong, for_s=self.policy.lockout_s)
            self.locked_until, self.wrong = now + self.policy.lockout_s, 0
            self.tries.clear()          # the lockout is the delay now; after it every client starts afresh
            raise TechnicianRefused(423, f"wrong technician PIN: sign-in locked for {self.policy.lockout_s:g} s",
                                    self.policy.lockout_s)
        delay = min(FIRST_DELAY_S * 2 ** (tries.wrong - 1), self.policy.lockout_s)
        tries.not_before = now + delay
        self.record(EventKind.WRONG_PIN, "refused", caller, in_a_row=self.wrong, delay_s=delay)
        raise TechnicianRefused(403, f"wrong technician PIN: try again in {delay:g} s", delay)

    def ok(self, key: str) -> bool:
        """Whether ``key`` is a live session (its idle time starts again); an idle one ends here."""
        return self._live(key) is not None

    def _live(self, key: str) -> str | None:
        found = next((k for k in self.sessions if hmac.compare_digest(key.encode(), k.encode())), None)
        if found is None:
            return None
        s, now = self.sessions[found], self.clock()
        if now - s.last_act > self.policy.idle_s:
            del self.sessions[found]
            self.record(EventKind.SIGN_OUT, "idle", s.caller, idle_s=self.policy.idle_s)
            return None
        s.last_act = now
        return found

    def sign_out(self, key: str, caller: Caller) -> None:
        """This screen's session ends (an unknown or ended key: nothing to end, and no answer tells which)."""
        found = self._live(key)
        if found is not None:
            del self.sessions[found]
            self.record(EventKind.SIGN_OUT, "signed out", caller)

    def end_all(self, why: str) -> None:
        """Every session ends (the station is ready again: the next station-down needs the PIN again)."""
        now = self.clock()
        for key, s in list(self.sessions.items()):
            del self.sessions[key]
            self.record(EventKind.SIGN_OUT, "idle" if now - s.last_act > self.policy.idle_s else why, s.caller)
