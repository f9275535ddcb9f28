"""The fixture's truth between cycles: what the panel shows is what the fixture is, not what the last cycle
left it as.

- While the panel is idle (ready, the steps, armed, a verdict) the drives are read every POLL_S, off the
  loop, through the desk's one owner of the ports (a cycle holds them from its start to its end, so a read
  never meets the run's own): an e-stop or a drive alarm a person must see to puts the station down
  within a poll (panel/down.py), and a release of the e-stop is seen the same way.
- At the panel's start, and whenever the station comes back from down, the stage is read, and the run
  marker: a tilt stage off level, or a run begun and never finished, is put right only by a person's
  held start, through the station's own safe state (stations/service.py put_safe).

- While units are armed, the fixture's start button ([safety.inputs.start]) is read with the drives: a
  press begun after the start screen came up and seen held HOLD_S is the start act (StartButton).

Nothing here publishes a reading that changed nothing: the poll does not load the loop or the viewers.
"""

from __future__ import annotations

import asyncio

from compass_eol.results.record import utc_now
from compass_eol.stations.attention import Attention, Need
from compass_eol.stations.runstore import CutShort
from compass_eol.stations.service import FixtureReading, read_fixture

from .i18n import english

#: Seconds between reads of the fixture while idle: an e-stop is on screen within this and one read.
POLL_S = 0.5
#: Wall seconds one read of every drive may take (each request is bounded by its driver as well).
READ_S = 10.0


class FixtureWatch:
    """The reads of the fixture's safety state between cycles, through ``ports`` (the desk's FixturePorts)."""

    def __init__(self, ports, fixture, safety):
        self.ports, self.fixture, self.safety = ports, fixture, safety
        #: Reads completed since the panel started; the last one, when, and why the last read failed.
        self.polls = 0
        self.last: FixtureReading | None = None
        self.read_utc = ""
        self.error = ""

    async def read(self) -> FixtureReading:
        """One read of every drive (raises what the read raised, once recorded in ``error``)."""
        try:
            r = await self.ports.run("reading the fixture's safety state", READ_S, read_fixture, self.fixture,
                                     self.safety)
        except Exception as e:
            self.error = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise
        self.polls, self.last, self.read_utc, self.error = self.polls + 1, r, utc_now(), ""
        return r

    async def run(self, wanted, on_reading) -> None:
        """For ever: while ``wanted()``, a read every POLL_S and ``on_reading(reading)`` if still wanted."""
        while True:
            if wanted():
                try:
                    r = await self.read()
                except Exception:
                    r = None            # said in the snapshot (error); the next poll asks again
                if r is not None and wanted():
                    await on_reading(r)
            await asyncio.sleep(POLL_S)

    def public(self, watching: bool) -> dict:
        doc = {"poll_s": POLL_S, "polls": self.polls, "read_utc": self.read_utc, "watching": watching,
               "error": self.error}
        return {**doc, **(self.last.to_json() if self.last is not None else {})}


class StartButton:
    """The fixture's start button as the idle reads see it: a whole press is one begun after the screen
    came up, with the button seen let go first (one stuck or taped down never starts a unit), and seen
    still pressed at a later read; ``held`` says how long, once, for each such press."""

    def __init__(self):
        self.screen = None                  # the armed screen's shown_at this press belongs to
        self.free = False                   # the button was seen let go on this screen
        self.since: float | None = None     # when the press in progress was first seen

    def held(self, pressed: bool | None, now: float, screen: float, need_s: float) -> float | None:
        """Seconds held at this read when it completes a press of at least ``need_s`` (None otherwise)."""
        if screen != self.screen:
            self.screen, self.free, self.since = screen, False, None
        if not pressed:
            self.free, self.since = pressed is False, None
            return None
        if not self.free:
            return None
        if self.since is None:
            self.since = now
        if now - self.since < need_s:
            return None
        held, self.free, self.since = now - self.since, False, None
        return held


def recovery(r: FixtureReading | None, cut: CutShort | None) -> tuple[Attention, dict]:
    """The station-down state that only the held recovery ends: the stage off level (``r``'s tilt axes),
    the run cut short, or both; its attention (for the record and the line) and the operator's words."""
    tilted = r.tilted() if r is not None else []
    tilt = ", ".join(f"{a.name} {a.position_deg:+.1f}°" + (" moving" if a.moving else "") for a in tilted)
    if cut and tilted:
        key, title = "down.cut_short_tilted", "down.title_cut_short"
    elif cut:
        key, title = "down.cut_short", "down.title_cut_short"
    else:
        key, title = "down.not_level", "down.title_not_level"
    params = {"serial": cut.serial if cut else "", "run": cut.run_id if cut else "", "tilt": tilt,
              "device": "device.tilt"}
    detail = "; ".join(x for x in (f"the last run was cut short (serial {cut.serial}, run {cut.run_id}, reached "
                                   f"{cut.phase or 'start'})" if cut else "",
                                   f"the tilt stage is not level ({tilt})" if tilted else "") if x)
    say = {"key": key, "title": title, **params, "text": english(key, **params)}
    return Attention(Need.SAFE_STATE, "tilt stage", detail), say
