"""The panel's state machine around one Station: ready -> prompts -> running -> done -> ready.

One start at a time: a start while a unit is in prompts or running is refused
(409). Abort takes the station's own path (Station.abort: the same as
Ctrl-C, safe state first). Every change is published to every viewer as a
whole snapshot; the live heading error and the progress bar go out as small
"live" events a few times a second. Nothing here blocks the event loop: the
store is read off the loop, the station's blocking calls are off the loop
already.
"""

from __future__ import annotations

import asyncio
import dataclasses
import os
import secrets
from pathlib import Path

from compass_eol.stations.controller import Station
from compass_eol.stations.live import LiveError
from compass_eol.stations.names import BadNameError, check_operator
from compass_eol.stations.production import Production
from compass_eol.stations.offloop import off_loop
from compass_eol.stations.progress import Progress

from .events import Hub
from .shift import ShiftBook, report_url

READY, PROMPTS, RUNNING, DONE = "ready", "prompts", "running", "done"
#: Live updates per second while a unit runs, and error points kept for a viewer that (re)connects.
LIVE_HZ = 4.0
LIVE_KEEP = 3000
LIVE_POINTS_PER_UPDATE = 40


class Refused(Exception):
    """A request the panel cannot take now or at all; ``status`` is the HTTP status to answer."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


class PanelProgress(Progress):
    """Progress that feeds the panel instead of a terminal."""

    def __init__(self, control: PanelControl):
        super().__init__(stream=open(os.devnull, "w"), live=False)
        self.control = control

    def say(self, phase: str, detail: str = "") -> None:
        super().say(phase, detail)
        self.control.on_step(phase, detail)

    def note(self, text: str) -> None:
        self.control.notes.append(text)

    def at_pose(self, phase: str, index: int, count: int, name: str) -> None:
        self.control.on_pose(phase, index, count, name)

    def recording(self, phase: str, recorder) -> None:
        self.control.on_recording(phase, recorder)


@dataclasses.dataclass
class Sim:
    """A simulated station's fixture: the next unit is placed when the operator asks for the next unit."""

    fixture: object                     # fixture.sim.process.SimProcess (or an in-process SimulatedFixture)
    next_seed: int

    def serial_on_fixture(self) -> str:
        return self.fixture.snapshot()["slots"][0]["serial"]

    def place_next(self) -> None:
        self.fixture.place_unit(self.next_seed)
        self.next_seed += 1


class PanelControl:
    def __init__(self, station: Station, hub: Hub, sim: Sim | None = None, operator: str = "",
                 mode: str = "production"):
        self.station = station
        #: production or engineering (a recipe the station does not accept in production: never in yield).
        self.mode = mode
        #: The unit's lifecycle (gates, hook, run, after-run): the same as the command line's.
        self.production = Production(station)
        self.slot = station.fixture.all_slots[0].number
        self.admission = None
        self.warnings: list[str] = []
        self.hub = hub
        self.sim = sim
        self.cfg = station.cfg
        self.recipe = station.recipe
        self.shift = ShiftBook(self.cfg.station_id, self.cfg.data_dir, self.cfg.store_path)
        station.progress = PanelProgress(self)
        station.signals = False         # the server owns the signals and calls abort()
        self.csrf = secrets.token_urlsafe(24)
        self.state = READY
        self.operator = operator
        self.serial: str | None = None
        self.step = 0
        self.message = ""
        self.notes: list[str] = []
        self.run: dict = {}
        self.result: dict | None = None
        self.counters: dict = {}
        self.live: LiveError | None = None
        self.live_phase = ""
        self.live_points: list[list] = []
        self.task: asyncio.Task | None = None
        self.ticker: asyncio.Task | None = None
        self.version = 0
        self.exit_requested = ""

    # -- what viewers see ----------------------------------------------------------------
    def header(self) -> dict:
        r = self.recipe
        return {"station": self.cfg.station_id, "line": self.cfg.line_id, "operator": self.operator,
                "recipe": {"name": r.name, "version": r.version, "sha256": r.sha256},
                "software": self.station.revision, "simulated": self.sim is not None, "mode": self.mode,
                "require_operator": self.cfg.panel.require_operator}

    def snapshot(self, live: bool = True) -> dict:
        doc = {"version": self.version, "state": self.state, "header": self.header(), "serial": self.serial,
               "message": self.message, "notes": self.notes[-5:], "step": self.step, "warnings": self.warnings,
               "prompts": [{"text": p.text, "picture": f"/recipe/picture/{i}" if p.picture else ""}
                           for i, p in enumerate(self.recipe.prompts)],
               "run": self.run, "result": self.result, "shift": self.counters, "limits": self._limits(),
               "unit_on_fixture": self.sim.serial_on_fixture() if self.sim and self.state == READY else ""}
        if live:
            doc["live"] = {"phase": self.live_phase, "points": self.live_points,
                           "rms": self.live.summary() if self.live else {}}
        return doc

    def _limits(self) -> dict:
        """The heading-error limits the live plot draws (deg)."""
        out = {}
        for name in ("static_heading_rmse", "dynamic_heading_rmse", "static_heading_max_error",
                     "dynamic_heading_max_error"):
            lim = self.recipe.limit(name)
            if lim is not None and lim.high is not None:
                out[name] = lim.high
        return out

    def publish(self) -> None:
        self.version += 1
        self.hub.publish("state", self.snapshot(live=False))

    async def refresh_counters(self) -> None:
        try:
            self.counters = await off_loop("reading the shift's counters", 15.0, self.shift.read)
        except Exception as e:          # the panel keeps working; the operator sees why counters are stale
            self.counters = {**self.counters, "error": f"counters not read: {str(e).splitlines()[0]}"}

    # -- operator actions ----------------------------------------------------------------
    async def start(self, serial: str, operator: str | None = None) -> None:
        """Serial typed or scanned ("" reads it from the unit); the recipe's prompts, then the run."""
        if self.state in (PROMPTS, RUNNING):
            raise Refused(409, f"a unit is already {'running' if self.state == RUNNING else 'being placed'}")
        if operator is not None:
            self._set_operator(operator)
        if self.cfg.panel.require_operator and not self.operator:
            raise Refused(400, "enter your operator id first (this station requires one)")
        serial = serial.strip() or None
        self.message, self.result, self.step = "", None, 0
        self.admission = await self._admit(serial)
        self.serial = serial
        if self.recipe.prompts:
            self.state = PROMPTS
            self.publish()
        else:
            self._begin()

    async def _admit(self, serial: str | None):
        """The unit's lifecycle up to the prompts (stations/production.py): its serial, the production gates
        and the line's before_start hook, before anything moves; a refusal is an HTTP status."""
        from compass_eol.stations.production import Refusal, RunRequest
        adm = await self.production.admit(RunRequest({self.slot: serial}, self.mode, self.operator))
        if adm.refused:
            r = adm.refused[0]
            status = {Refusal.BAD_SERIAL: 400}.get(r.kind, 503 if r.kind.station_fault else 409)
            raise Refused(status, r.message)
        self.warnings = list(adm.warnings)
        return adm

    def _set_operator(self, operator: str) -> None:
        try:
            self.operator = check_operator(operator.strip())
        except BadNameError as e:
            raise Refused(400, str(e)) from None

    def confirm(self, step: int) -> None:
        """The operator confirms prompt ``step`` (a stale confirmation from a second screen is refused)."""
        if self.state != PROMPTS or step != self.step:
            raise Refused(409, "that step is not the one on screen")
        self.step += 1
        if self.step >= len(self.recipe.prompts):
            self._begin()
        else:
            self.publish()

    def cancel(self) -> None:
        """Back to ready from the prompts (nothing has moved yet)."""
        if self.state != PROMPTS:
            raise Refused(409, "nothing to cancel: no unit is being placed")
        self.state, self.message = READY, "cancelled before motion: nothing was run"
        self.publish()

    def abort(self, who: str = "") -> None:
        if self.state == PROMPTS:
            return self.cancel()
        if self.state != RUNNING:
            raise Refused(409, "no unit is running")
        by = f" by {who}" if who else (f" by {self.operator}" if self.operator else "")
        if self.station.abort(f"Abort pressed on the panel{by}"):    # False: the run is already finishing
            self.run["aborting"] = True
            self.publish()

    async def next_unit(self) -> None:
        if self.state != DONE:
            raise Refused(409, "the unit is not done yet")
        if self.sim is not None:
            await off_loop("placing the next simulated unit", 15.0, self.sim.place_next)
        self.state, self.serial, self.result, self.message = READY, None, None, ""
        self.publish()

    async def reset_shift(self) -> None:
        if self.state == RUNNING:
            raise Refused(409, "reset the shift between units, not during a run")
        await off_loop("resetting the shift", 15.0, self.shift.reset)
        await self.refresh_counters()
        self.publish()

    # -- the run -------------------------------------------------------------------------
    def _begin(self) -> None:
        self.state = RUNNING
        self.run = {"phase": "starting", "detail": "", "pose": None, "poses": None, "pose_name": "",
                    "fraction": 0.0, "elapsed_s": 0.0, "left_s": None, "aborting": False}
        self.live, self.live_phase, self.live_points, self.notes = None, "", [], []
        self.task = asyncio.create_task(self._run(self.admission), name="panel-run")
        self.ticker = asyncio.create_task(self._tick(), name="panel-live")
        self.publish()

    async def _run(self, admission) -> None:
        """The unit's run and its after-run; the screen changes once, when the verdict, the after-run checks
        and the counters are all in (a viewer never sees a verdict beside stale counters)."""
        state, message, result = DONE, "", None
        try:
            (unit,) = await self.production.run(admission)
            if unit.result is None:
                state, message = READY, f"wrong unit: {unit.wrong_unit}; nothing stored. Scan the unit on the fixture."
            else:
                result = _result(unit.result, self.cfg.data_dir)
                result["problems"] += unit.warnings
                if unit.result.run_dir is None:
                    result["problems"].append("no unit answered: nothing was stored (the station's log has this "
                                              "event)")
        except Exception as e:          # the station could not even start (store, config): the station's fault
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            serial = admission.request.units.get(self.slot)
            result = {"verdict": "ERROR", "reason": msg, "phase": "start", "serial": serial or "",
                      "mode": admission.request.mode, "measurements": [], "report": "", "problems": [],
                      "safe_state_problems": []}
        finally:
            if self.ticker is not None:
                self.ticker.cancel()
            self.live = None
        await self.refresh_counters()
        self.state, self.message, self.result = state, message, result
        self.publish()

    def on_step(self, phase: str, detail: str) -> None:
        if self.state != RUNNING:
            return
        self.run.update(phase=phase, detail=detail, **self._progress())
        if phase not in ("calibration", "verification"):
            self.run.update(pose=None, poses=None, pose_name="")
        self.publish()

    def on_pose(self, phase: str, index: int, count: int, name: str) -> None:
        self.run.update(pose=index + 1, poses=count, pose_name=name)

    def on_recording(self, phase: str, recorder) -> None:
        if recorder is None:
            self._take_live()           # the last points of the phase
            self.live = None
            return
        self.live = LiveError(recorder, self.recipe.sample_rate_hz)
        self.live_phase, self.live_points = phase, []

    def _progress(self) -> dict:
        p = self.station.progress
        return {"fraction": round(p.fraction, 4), "elapsed_s": round(p.elapsed_s, 1), "left_s": round(p.left_s, 1)}

    def _take_live(self) -> list[list]:
        if self.live is None:
            return []
        pts = self.live.take(LIVE_POINTS_PER_UPDATE)
        self.live_points = (self.live_points + pts)[-LIVE_KEEP:]
        return pts

    async def _tick(self) -> None:
        """A few times a second: new error points and the bar (viewers interpolate nothing)."""
        while True:
            await asyncio.sleep(1.0 / LIVE_HZ)
            pts = self._take_live()
            self.run.update(self._progress())
            self.hub.publish("live", {"phase": self.live_phase, "points": pts, "progress": self._progress(),
                                      "rms": self.live.summary() if self.live else None})

    # -- shutdown ------------------------------------------------------------------------
    async def shutdown(self, reason: str) -> None:
        """The server is stopping: a running unit is aborted (safe state, record), then the streams end."""
        self.exit_requested = reason
        if self.state == RUNNING and self.task is not None:
            self.station.abort(reason)
            await asyncio.shield(self.task)
        self.hub.close()


def _result(res, data_dir: Path) -> dict:
    r = res.record
    report = ""
    if res.report is not None:
        try:
            rel = Path(res.report).resolve().relative_to(Path(data_dir).resolve())
            report = report_url(rel.parts[0], rel.parts[1]) if len(rel.parts) == 3 else ""
        except ValueError:
            report = ""
    return {"verdict": r.verdict, "reason": r.reason, "phase": r.phase, "serial": r.serial, "mode": r.mode,
            "run_dir": str(res.run_dir) if res.run_dir is not None else None,
            "measurements": r.measurements, "report": report, "problems": list(res.problems),
            "safe_state_problems": list(r.safe_state_problems)}
