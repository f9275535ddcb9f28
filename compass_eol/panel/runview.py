"""What the screens see of a cycle while it runs and after it: the phase and pose, the bar, each slot's
status, the live heading error, and each slot's verdict tile."""

from __future__ import annotations

import asyncio
import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING

from compass_eol.recipes.recipe import PhaseName
from compass_eol.results.record import Unfiled
from compass_eol.streams.live import LiveError, PairedLiveError
from compass_eol.stations.progress import Progress, Step

from .shift import report_url

if TYPE_CHECKING:
    from compass_eol.sim.fixture import SimulatedFixture
    from compass_eol.sim.process import SimProcess

#: Live updates per second while a unit runs, and error points kept for a viewer that (re)connects.
LIVE_HZ = 4.0
LIVE_KEEP = 3000
LIVE_POINTS_PER_UPDATE = 40
#: The recipe's heading limits the live plot draws (deg).
PLOT_LIMITS = ("static_heading_rmse", "dynamic_heading_rmse", "static_heading_max_error",
               "dynamic_heading_max_error")


@dataclasses.dataclass
class Sim:
    """A simulated station's fixture: the next units are placed when the operator asks for the next unit."""

    fixture: SimProcess | SimulatedFixture
    next_seed: int

    def on_fixture(self) -> dict[str, str]:
        """Each slot's simulated unit's serial, by slot number (as text: a JSON object's keys)."""
        return {str(s["number"]): s["serial"] for s in self.fixture.snapshot()["slots"]}

    def place_next(self, slots: list[int]) -> None:
        for slot in slots or [1]:
            self.fixture.place_unit(self.next_seed, slot=slot)
            self.next_seed += 1


def unit_tile(slot: int, serial: str | None, unit=None, data_dir: Path | None = None) -> dict:
    """A slot's tile: its serial and status while in the cycle; its verdict, reason, measurements and
    report once the cycle is done (``unit`` a production.UnitOutcome)."""
    tile = {"slot": slot, "serial": serial or "", "from_unit": serial is None, "status": "waiting", "phase": "",
            "verdict": "", "reason": "", "measurements": [], "report": "", "problems": [],
            "safe_state_problems": []}
    if unit is None:
        return tile
    tile["status"] = "done"
    if unit.result is None:
        return {**tile, "verdict": str(Unfiled.WRONG_UNIT), "reason": f"wrong unit: {unit.wrong_unit}; nothing stored"}
    r = unit.result.record
    problems = list(unit.result.problems) + list(unit.warnings)
    if unit.result.run_dir is None:
        problems.append("no unit answered: nothing was stored (the station's log has this event)")
    return {**tile, "serial": r.serial or tile["serial"], "verdict": str(r.verdict), "reason": r.reason,
            "phase": r.phase, "mode": str(r.mode), "measurements": r.measurements,
            "report": _report(unit.result.report, data_dir), "problems": problems,
            "safe_state_problems": list(r.safe_state_problems)}


def refused_tile(refused) -> dict:
    """The tile of a unit the lifecycle left out of the cycle (``refused`` a production.Refused): REFUSED and
    why, from the arm on (nothing of it is run or stored)."""
    return {**unit_tile(refused.slot, refused.serial), "status": "done", "verdict": str(Unfiled.REFUSED),
            "reason": refused.message}


def _report(report, data_dir: Path | None) -> str:
    if report is None or data_dir is None:
        return ""
    try:
        rel = Path(report).resolve().relative_to(Path(data_dir).resolve())
    except ValueError:
        return ""
    return report_url(rel.parts[0], rel.parts[1]) if len(rel.parts) == 3 else ""


class PanelProgress(Progress):
    """Progress that feeds the panel instead of a terminal: the run's phase, pose and bar, each slot's
    status, and the live heading error of the sync slot's unit (its recorder pairs with the reference)."""

    def __init__(self, control):
        super().__init__(stream=open(os.devnull, "w"), live=False)
        self.control = control
        self.run: dict = {}
        self.live: LiveError | None = None
        self.live_phase = ""
        self.live_points: list[list] = []
        #: The other slots' units on a multi-slot fixture: their live error, for their tiles' RMS.
        self.slot_live: dict[int, PairedLiveError] = {}
        self.ticker: asyncio.Task | None = None

    def limits(self) -> dict:
        highs = {name: self.control.recipe.high(name) for name in PLOT_LIMITS}
        return {name: high for name, high in highs.items() if high is not None}

    def begin(self) -> None:
        self.run = {"phase": "starting", "detail": "", "step": None, "pose": None, "poses": None, "pose_name": "",
                    "fraction": 0.0, "elapsed_s": 0.0, "left_s": None, "aborting": False}
        self.live, self.live_phase, self.live_points = None, "", []
        self.ticker = asyncio.create_task(self._tick(), name="panel-live")

    def end(self) -> None:
        if self.ticker is not None:
            self.ticker.cancel()
        self.live = None

    def live_doc(self) -> dict:
        return {"phase": self.live_phase, "points": self.live_points,
                "rms": self.live.summary() if self.live else {}}

    # -- what the station reports ----------------------------------------------------------
    def say(self, phase: str, detail: str = "") -> None:
        super().say(phase, detail)
        if not self.run:
            return
        self.run.update(phase=phase, detail=detail, step=detail.to_json() if isinstance(detail, Step) else None,
                        **self._progress())
        if phase not in (PhaseName.CALIBRATION, PhaseName.VERIFICATION):      # the phases with poses
            self.run.update(pose=None, poses=None, pose_name="")
        self.control.publish()

    def enter(self, phase: str, slots_in: list[int]) -> None:
        for slot, tile in self.control.tiles.items():
            if slot in slots_in:
                tile.update(status="in", phase=phase)
            elif tile["status"] == "in":
                tile.update(status="out")       # its verdict comes after the fixture's safe state

    def note(self, text: str) -> None:
        self.control.notes.append(text)

    def at_pose(self, phase: str, index: int, count: int, name: str) -> None:
        self.run.update(pose=index + 1, poses=count, pose_name=name)

    def recording(self, phase: str, recorder) -> None:
        if recorder is None:
            self._take_live()           # the last points of the phase
            self.live, self.slot_live = None, {}
            return
        self.live = LiveError(recorder, self.control.recipe.sample_rate_hz)
        self.live_phase, self.live_points = phase, []

    def slot_recording(self, phase: str, slot, recorder, clock) -> None:
        self.slot_live[slot.number] = PairedLiveError(recorder, self.control.recipe.sample_rate_hz, clock=clock,
                                                      mount_deg=tuple(slot.mount_deg))

    # -- the live view ---------------------------------------------------------------------
    def _slots_rms(self) -> dict:
        """Each slot's running RMS per segment (the sync slot's from the plotted error)."""
        out = {}
        for n, live in self.slot_live.items():
            live.take(1)                # counts the new samples into its RMS (a tile draws no points)
            out[str(n)] = live.summary()
        if self.live is not None and self.control.station.fixture.multi:
            out[str(self.control.station.fixture.sync_slot)] = self.live.summary()
        return out

    def _progress(self) -> dict:
        return {"fraction": round(self.fraction, 4), "elapsed_s": round(self.elapsed_s, 1),
                "left_s": round(self.left_s, 1)}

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
            self.control.hub.publish("live", {"phase": self.live_phase, "points": pts,
                                              "progress": self._progress(),
                                              "rms": self.live.summary() if self.live else None,
                                              "slots": self._slots_rms()})
