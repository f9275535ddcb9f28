"""Station events: what a technician did at a station that was down (issue 33), kept in the results store.

One row per act in ``station_events`` (docs/results.md): when, which station, the kind of act, its outcome,
the screen it came from (the caller's address, and the name the screen gave) and the act's particulars.
Never a PIN or a session key. The station's own store always takes the event, the line's database too when
the station has one (a line that is down misses it: the station's store still has it).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import enum
import uuid
from pathlib import Path

from .secrets import display_url


class EventKind(enum.StrEnum):
    SIGN_IN = "sign-in"
    WRONG_PIN = "wrong-pin"
    LOCKOUT = "lockout"
    RESET = "reset"
    CHECK = "check"
    SIGN_OUT = "sign-out"


@dataclasses.dataclass(frozen=True)
class StationEvent:
    station_id: str
    kind: EventKind
    outcome: str
    screen: str
    #: The act's particulars (the delay a wrong PIN earned, what a reset did, the failed check's line).
    detail: dict = dataclasses.field(default_factory=dict)
    recorded_utc: str = dataclasses.field(
        default_factory=lambda: dt.datetime.now(dt.UTC).isoformat(timespec="microseconds"))
    event_id: str = dataclasses.field(default_factory=lambda: str(uuid.uuid4()))

    def row(self) -> dict:
        """The store's columns and the doc's fields (SqlStore.add_station_event)."""
        return {"event_id": self.event_id, "station_id": self.station_id, "kind": str(self.kind),
                "outcome": self.outcome, "screen": self.screen, "recorded_utc": self.recorded_utc, **self.detail}


def recent_events(local_path, station_id: str, window_s: float) -> list[dict]:
    """The station's events of the last ``window_s`` seconds from its own store, oldest first (blocking); none
    where the store does not exist yet."""
    from .store import open_store
    if not Path(local_path).exists():
        return []
    since = (dt.datetime.now(dt.UTC) - dt.timedelta(seconds=window_s)).isoformat(timespec="microseconds")
    store = open_store(local_path, create=False)
    try:
        return store.station_events(station_id, since=since)
    finally:
        store.close()


def write_event(local_path, line_url: str | None, event: StationEvent) -> list[str]:
    """The event into the station's store and the line's (blocking: call it off the loop); one line per store
    that missed it (the caller warns: a store that fails must not undo the act it records)."""
    from .store import open_store
    missed = []
    for where, name in ((local_path, str(local_path)), (line_url, display_url(line_url) if line_url else "")):
        if where is None:
            continue
        try:
            store = open_store(where)
            try:
                store.add_station_event(event.row())
            finally:
                store.close()
        except Exception as e:          # any store failure: named, never raised into the panel
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            missed.append(msg if msg.startswith(name) else f"{name}: {msg}")    # a StoreError names its store
    return missed
