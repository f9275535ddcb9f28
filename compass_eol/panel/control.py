"""The panel's state machine around one Station: ready -> prompts -> armed -> running -> done -> ready, and down.

A one-unit station is a fixture of one slot here too: a cycle's units are a map from slot to serial
(None: read from the unit), the lifecycle is the command line's (stations/production.py) and each slot
ends with its own verdict tile. Only the screen that holds control (panel/seat.py) may act; every other
screen is a view. A fault of the fixture that needs a person puts the panel in the station-down state
(panel/down.py) until the fixture checks out again. Every change is published to every viewer as a
whole snapshot; the live heading error and the bar go out as small "live" events a few times a second.
Nothing here blocks the event loop: the store and the fixture are read off the loop, with bounds.

Motion starts only on the station's start act (:class:`StartAct`, all in :meth:`PanelControl._start_act`):
a scan admits the units and arms the start, the recipe's steps are confirmed before it, and the verdict
screen takes the next unit only by a held act too, into ready, never into motion (docs/panel.md).
"""

from __future__ import annotations

import asyncio
import dataclasses
import enum
import logging
import secrets
import time
from typing import TYPE_CHECKING

from compass_eol.stations.controller import Station
from compass_eol.operations.heartbeat import StationState
from compass_eol.stations.names import BadNameError, check_operator
from compass_eol.stations.offloop import off_loop
from compass_eol.stations.production import Production, Refusal, RunRequest

from .down import DOWN, Desk
from .events import Hub
from .runview import PanelProgress, Sim, refused_tile, unit_tile
from .seat import ControlSeat, SeatRefused
from .shift import ShiftBook

if TYPE_CHECKING:
    from compass_eol.stations.compose import OpenStation

log = logging.getLogger(__name__)

READY, PROMPTS, ARMED, RUNNING, DONE = "ready", "prompts", "armed", "running", "done"
#: Seconds a screen that asks for a held act (a step, the start, the next unit) is on screen before the
#: hold may begin (a scan or a key already on its way when it came up never counts), and how long the
#: key or button is held.
SETTLE_S = 1.0
HOLD_S = 1.0
#: Seconds between looks at the control lease (a lapse reaches the views this late at most).
LEASE_LOOK_S = 0.25
#: The states with a unit in progress: placed (its steps, armed) or running.
BUSY = (PROMPTS, ARMED, RUNNING)


class StartAct(enum.Enum):
    """The forms of the one act that starts motion; nothing else (a scan, Enter, a step) ever does."""

    #: F2 or the on-screen start button held HOLD_S on the controlling screen (the page sends held_s).
    HELD = "held"
    #: A line controller's POST /api/start without held_s: only where [panel] remote_start names it.
    REMOTE = "remote"
    #: The fixture's start button, held HOLD_S: the call its input reader makes (start_button).
    BUTTON = "button"


class Refused(SeatRefused):
    """A request the panel cannot take now or at all; ``status`` is the HTTP status to answer, ``say`` the
    refusal as a catalogue key and its parameters where the page can say it in the operator's language."""

    def __init__(self, status: int, message: str, say: dict | None = None):
        super().__init__(status, message)
        if say:
            self.doc = {"say": say}


class PanelControl:
    #: How long a held act is held (the fixture's start button is judged by it too).
    hold_s = HOLD_S

    def __init__(self, opened: OpenStation, hub: Hub, sim: Sim | None = None, operator: str = "",
                 mode: str = "production"):
        self.hub, self.sim = hub, sim
        self.cfg, self.recipe = opened.config, opened.recipe
        self.view = PanelProgress(self)
        #: The station on ``opened``, built complete around the panel's progress; the server owns the signals
        #: and calls abort().
        self.station: Station = opened.station(self.view, operator=operator, signals=False)
        #: production or engineering (a recipe the station does not accept in production: never in yield).
        self.mode = mode
        #: The unit's lifecycle (gates, hook, run, after-run): the same as the command line's.
        self.production = Production(self.station)
        self.slots = [s.number for s in self.station.fixture.all_slots]
        #: The lease is counted on ``clock`` below (one test clock steps the settle time and the lease).
        self.seat = ControlSeat(self.cfg.data_dir / "panel" / f"control-{self.cfg.station_id}.jsonl",
                                self.cfg.panel.control_lease_s, lambda: self.clock(), lambda: self.state)
        #: The station-down state and the technician's actions (panel/down.py).
        self.desk = Desk(self)
        self.shift = ShiftBook(self.cfg.station_id, self.cfg.data_dir, self.cfg.store_path)
        self.csrf = secrets.token_urlsafe(24)
        self.state, self.operator, self.message = READY, operator, ""
        self.admission = None
        self.warnings: list[str] = []
        self.units: dict[int, str | None] = {}
        self.tiles: dict[int, dict] = {}
        #: Serials scanned while the screen could not take them (prompts, running, the verdict): the next
        #: cycle's, in the order scanned, one per slot at most.
        self.queued: list[str] = []
        #: The step on screen, and when the screen that asks for a held act came up (on ``clock``).
        self.step, self.shown_at = 0, 0.0
        #: The clock the settle time is counted on (a test steps its own).
        self.clock = time.monotonic
        self.notes: list[str] = []
        self.counters: dict = {}
        self.task: asyncio.Task | None = None
        self.version = 0
        self.exit_requested = ""

    # -- what viewers see ----------------------------------------------------------------
    def header(self) -> dict:
        r, p = self.recipe, self.cfg.panel
        return {"station": self.cfg.station_id, "line": self.cfg.line_id, "operator": self.operator,
                "recipe": {"name": r.name, "version": r.version, "sha256": r.sha256},
                "software": self.station.revision, "simulated": self.sim is not None, "mode": self.mode,
                "require_operator": p.require_operator, "serial_from_unit": p.serial_from_unit,
                "slots": self.slots, "multi": self.station.fixture.multi,
                "sync_slot": self.station.fixture.sync_slot if self.station.fixture.multi else None,
                "language": p.language, "sound": p.sound, "technician": self.desk.technician.available,
                "settle_s": SETTLE_S, "hold_s": HOLD_S, "serial_max": 64, "control_lease_s": p.control_lease_s}

    def snapshot(self, live: bool = True) -> dict:
        doc = {"version": self.version, "state": self.state, "header": self.header(),
               "control": self.seat.public(), "message": self.message, "notes": self.notes[-5:],
               "step": self.step, "warnings": self.warnings, "queued": self.queued,
               "prompts": [{"text": p.text, "texts": dict(p.texts),
                            "picture": f"/recipe/picture/{i}" if p.picture else ""}
                           for i, p in enumerate(self.recipe.prompts)],
               "units": [self.tiles[s] for s in self.slots if s in self.tiles],
               "run": self.view.run, "shift": self.counters, "limits": self.view.limits(),
               "down": self.desk.down.public() if self.desk.down else None,
               "fixture": self.desk.truth.public(self.desk.watching()),
               "unit_on_fixture": self.sim.on_fixture() if self.sim and self.state == READY else {}}
        if live:
            doc["live"] = self.view.live_doc()
        return doc

    def publish(self) -> None:
        self.version += 1
        self.hub.publish("state", self.snapshot(live=False))

    async def refresh_counters(self) -> None:
        try:
            self.counters = await off_loop("reading the shift's counters", 15.0, self.shift.read)
        except Exception as e:          # the panel keeps working; the operator sees why counters are stale
            self.counters = {**self.counters, "error": f"counters not read: {str(e).splitlines()[0]}"}

    # -- control of the station --------------------------------------------------------------
    def claim(self, operator: str, screen: str, takeover: bool = False) -> dict:
        """This screen's key (kept by the screen, sent with each action) and its claim's public name."""
        operator = self._checked_operator(operator)
        h = self.seat.claim(operator, screen[:40] or "a screen", takeover, self.state in BUSY)
        self.operator = operator or self.operator
        self.publish()
        return {"key": h.key, "claim": h.claim}

    def renew(self, key: str) -> dict:
        """The controlling screen is still there (its page calls this a few times a lease; a lapsed lease
        comes back, which watch_lease tells the views)."""
        self.seat.check(key)
        return {"lease_s": self.seat.lease_s}

    async def watch_lease(self) -> None:
        """Tell the views when the holder's lease lapses (they may then take over) or comes back: the state
        changes with the clock alone, so it is looked at a few times a second and published on a change."""
        shown = self.seat.lapsed()
        while True:
            await asyncio.sleep(LEASE_LOOK_S)
            if self.seat.lapsed() != shown:
                shown = not shown
                self.publish()

    def release(self, key: str) -> None:
        if self.state in BUSY:
            raise Refused(409, "a unit is in progress: release control once it is done")
        self.seat.release(key)
        self.publish()

    def _checked_operator(self, operator: str | None) -> str:
        try:
            return check_operator((operator or "").strip())
        except BadNameError as e:
            raise Refused(400, str(e)) from None

    # -- operator actions (each needs the controlling screen's key) ----------------------------
    async def arm(self, key: str, units: dict[int, str | None], operator: str | None = None) -> dict:
        """The cycle's units (slot -> serial typed or scanned; None: read from the unit); the gates and the
        line's hook, then the recipe's prompts, then armed: nothing moves before the start act."""
        self.seat.check(key)
        if self.state in BUSY:
            raise Refused(409, f"a unit is already {'running' if self.state == RUNNING else 'being placed'}")
        if self.state == DOWN:
            raise Refused(409, "the station is down: " + self.desk.down.say["text"])
        if operator is not None:
            self.operator = self._checked_operator(operator)
            self.seat.set_operator(key, self.operator)
        if self.cfg.panel.require_operator and not self.operator:
            raise Refused(400, "enter your operator id first (this station requires one)")
        scanned = self._checked_units(units)
        self.message, self.tiles, self.step = "", {}, 0
        self.admission = await self._admit(scanned)
        self.units = dict(self.admission.request.units)          # the cycle's: its refused units left out
        self.queued = [q for q in self.queued if q not in scanned.values()]
        self.tiles = {s: unit_tile(s, serial) for s, serial in self.units.items()}
        self.tiles.update({r.slot: refused_tile(r) for r in self.admission.refused})
        self._show(PROMPTS if self.recipe.prompts else ARMED)
        return {"version": self.version}        # the page waits for this state before its next scan

    def _show(self, state: str) -> None:
        """A screen that asks for a held act comes up: its settle time counts from now."""
        self.state, self.shown_at = state, self.clock()
        self.publish()

    def _check_held(self, held_s: float, act: str, what: str) -> None:
        """A key or button held HOLD_S, its hold begun once the screen had been up SETTLE_S: a scan's
        Enter, a tap, or a key still held from the screen before never counts."""
        if held_s < HOLD_S:
            raise Refused(409, f"hold the {act} key (F2) or button for {HOLD_S:g} s to {what}")
        if self.clock() - held_s - self.shown_at < SETTLE_S:
            raise Refused(409, f"the {'step' if act == 'confirm' else 'screen'} has only just come up: read it, "
                          f"then hold F2 to {what}")

    def _checked_units(self, units: dict[int, str | None]) -> dict[int, str | None]:
        if not units:
            raise Refused(400, "no unit to start: scan a unit's serial")
        unknown = sorted(set(units) - set(self.slots))
        if unknown:
            raise Refused(400, f"slot {unknown[0]}: this station has slots {', '.join(map(str, self.slots))}")
        out = {}
        for slot, serial in sorted(units.items()):
            if serial is None and not self.cfg.panel.serial_from_unit:
                raise Refused(400, "scan the unit's serial (this station does not read serials from the unit: "
                              "panel.serial_from_unit)")
            out[slot] = serial          # as typed: a space is refused by the serial's check, as on the command line
        return out

    async def _admit(self, units: dict[int, str | None]):
        """The unit's lifecycle up to the prompts: serials, the production gates and the line's hook, before
        anything moves, and the lifecycle's cycle policy applied (stations/production.py): a refused unit
        is left out, named in the warnings and on its tile, and the others are armed; a cycle that does not
        start (no unit admitted, or none in the sync slot) is refused, naming the unit that is why."""
        adm = await self.production.admit(RunRequest(units, self.mode, self.operator))
        multi = self.station.fixture.multi
        if not adm.runnable:
            r = adm.cause
            if r is None:
                raise Refused(409, adm.no_sync)
            status = {Refusal.BAD_SERIAL: 400}.get(r.kind, 503 if r.kind.station_fault else 409)
            where = f"slot {r.slot}: " if multi else ""
            others = [f"slot {o.slot}: {o.message}" for o in adm.refused if o is not r]
            raise Refused(status, "; ".join([where + r.message, *others] + ([adm.no_sync] if adm.no_sync else [])),
                          {**r.say, "slot": r.slot} if r.say and where else r.say)
        self.warnings = list(adm.warnings) + [f"slot {r.slot} left out of the cycle: {r.message}" for r in adm.refused]
        return adm

    def confirm(self, key: str, step: int, held_s: float) -> None:
        """The operator confirms prompt ``step`` by a held act (a stale confirmation from a second screen,
        or a scanner's Enter, never counts). The last step arms the start; it never starts motion."""
        self.seat.check(key)
        if self.state != PROMPTS or step != self.step:
            raise Refused(409, "that step is not the one on screen")
        self._check_held(held_s, "confirm", "confirm a step")
        self.step += 1
        self._show(ARMED if self.step >= len(self.recipe.prompts) else PROMPTS)

    def start(self, key: str, held_s: float | None) -> None:
        """The start act from the controlling screen: F2 or the start button held (``held_s``), or, without
        ``held_s``, a line controller's remote start where the station names it."""
        h = self.seat.check(key)
        self._start_act(StartAct.HELD if held_s is not None else StartAct.REMOTE, held_s, h.operator, h.screen)

    def start_button(self, held_s: float) -> None:
        """The fixture's start button, held ``held_s``: the one call its input reader makes."""
        self._start_act(StartAct.BUTTON, held_s, self.operator, "fixture start button")

    def _start_act(self, kind: StartAct, held_s: float | None, by: str, screen: str) -> None:
        """The only way into motion: the armed units, started by the station's start act."""
        if self.state != ARMED:
            raise Refused(409, "nothing is armed: scan the unit's serial (POST /api/arm) and confirm its steps "
                          "first" if self.state == READY else f"nothing to start: the station is {self.state}")
        if kind is StartAct.REMOTE:
            if not self.cfg.panel.remote_start:
                raise Refused(409, "this station takes no remote start ([panel] remote_start): hold F2 or the "
                              "start button on the panel (held_s)")
            serials = {str(s): v for s, v in self.units.items()}
            self.seat._record("remote start", by or self.operator, screen, units=serials)
        else:
            self._check_held(held_s, "start", "start")
        log.info("panel start by %s (%s): %s", kind.value, by or "-", self.units)
        if by and kind is not StartAct.BUTTON:      # the record names who started it (after a takeover, the taker)
            self.operator = by
            self.admission = dataclasses.replace(
                self.admission, request=dataclasses.replace(self.admission.request, operator=by))
        self._begin()

    def cancel(self, key: str) -> None:
        """Back to ready from the prompts or armed (nothing has moved yet)."""
        self.seat.check(key)
        if self.state not in (PROMPTS, ARMED):
            raise Refused(409, "nothing to cancel: no unit is being placed")
        self.state, self.message, self.tiles = READY, "cancelled before motion: nothing was run", {}
        self.publish()

    def abort(self, key: str) -> None:
        h = self.seat.check(key)
        if self.state in (PROMPTS, ARMED):
            return self.cancel(key)
        if self.state != RUNNING:
            raise Refused(409, "no unit is running")
        by = h.operator or self.operator
        if self.station.abort(f"Abort pressed on the panel{' by ' + by if by else ''}"):
            self.view.run["aborting"] = True            # False above: the run is already finishing
            self.publish()

    def queue(self, key: str, serial: str) -> None:
        """A scan that arrived while the screen could not take it: kept as a next unit's serial."""
        self.seat.check(key)
        try:
            serial = self.cfg.check_serial(serial, "scanned serial")
        except BadNameError as e:
            raise Refused(400, f"{e} (refused whole; scan again)", {"key": e.key, **e.params} if e.key else None) \
                from None
        if serial not in self.queued:
            self.queued = (self.queued + [serial])[-len(self.slots):]
        self.publish()

    async def next_unit(self, key: str, held_s: float | None) -> None:
        """From the verdict to ready, by a held act (a line controller's call where it may start remotely):
        the next units are placed and wait for their scan and their own start act."""
        self.seat.check(key)
        if self.state == DOWN:
            raise Refused(409, "the station is down: it takes no unit until the fixture is put right")
        if self.state != DONE:
            raise Refused(409, "the unit is not done yet")
        if held_s is not None or not self.cfg.panel.remote_start:
            self._check_held(held_s if held_s is not None else 0.0, "next", "take the next unit")
        await self.ready()

    async def ready(self, place_next: bool = True) -> None:
        """Ready for the next units (after a verdict, or once the fixture checks out after it was down);
        ``place_next`` False: the station went down before its cycle, the units on the fixture are still
        the ones to run."""
        if self.sim is not None and place_next:
            await off_loop("placing the next simulated units", 15.0, self.sim.place_next, list(self.units))
        self.state, self.tiles, self.message, self.desk.down = READY, {}, "", None
        self.desk.station_ready()
        self.station.heartbeat.set(StationState.IDLE)
        self.publish()

    async def recover(self, key: str, held_s: float) -> None:
        """The held start that levels and homes the stage after it was found off level or a run was cut
        short (panel/down.py): the controlling screen's, by the hold rule of every start."""
        self.seat.check(key)
        await self.desk.recover(held_s)

    async def reset_shift(self, key: str) -> None:
        self.seat.check(key)
        if self.state == RUNNING:
            raise Refused(409, "reset the shift between units, not during a run")
        await off_loop("resetting the shift", 15.0, self.shift.reset)
        await self.refresh_counters()
        self.publish()

    # -- the run -------------------------------------------------------------------------
    def _begin(self) -> None:
        self.state, self.notes = RUNNING, []
        self.view.begin()
        self.task = asyncio.create_task(self._run(self.admission), name="panel-run")
        self.publish()

    async def _run(self, admission) -> None:
        """The cycle and its after-run; the screen changes once, when every verdict, the after-run checks
        and the counters are all in (a viewer never sees a verdict beside stale counters)."""
        attention = None
        try:
            async with self.desk.ports.holding():       # one owner of the fixture: no idle read meanwhile
                units = await self.production.run(admission)
            for unit in units:
                self.tiles[unit.slot] = unit_tile(unit.slot, self.units.get(unit.slot), unit, self.cfg.data_dir)
                if unit.result is not None and unit.result.attention is not None and attention is None:
                    attention = unit.result.attention
        except Exception as e:          # the station could not even start (store, config): the station's fault
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            for slot, serial in self.units.items():
                self.tiles[slot] = {**unit_tile(slot, serial), "verdict": "ERROR", "reason": msg, "phase": "start"}
        finally:
            self.view.end()
        await self.refresh_counters()
        self.state, self.shown_at = DONE, self.clock()
        if attention is not None:
            self.desk.go_down(attention)
        self.publish()

    # -- shutdown ------------------------------------------------------------------------
    async def shutdown(self, reason: str) -> None:
        """The server is stopping: a running unit is aborted (safe state, record), then the streams end."""
        self.exit_requested = reason
        self.desk.close()
        if self.state == RUNNING and self.task is not None:
            self.station.abort(reason)
            await asyncio.shield(self.task)
        self.hub.close()
        await self.desk.events.drain()          # the technician's acts are in the store before it stops
        # the fit workers and the heartbeat's last word (stopped, and why): bounded, off the loop
        await off_loop("stopping the station", 20.0, self.station.close, f"the panel stopped ({reason})")

