"""compass-eol bench station: units in a row, cycle time and software overhead of the station's main job.

The simulator runs as its own process (stations/sim.toml), and one Station
runs unit after unit against it, as `run --loop` does: the turntable winds
up over each cycle and the next unit's homing unwinds it. Optionally one
cycle runs at real time too. Overhead per cycle is its wall time (the whole
Station.run: store, devices, phases, safe state, report, record) minus the
motion and dwell the recipe demands (moves at the recipe's rates and
accelerations, dwell, settling, tilting, and the safe state's tilt back to
level from the last pose: sequence.planned_cycle_s) and minus homing (motion
too, and it grows with the wind-up).
"""

from __future__ import annotations

import asyncio
import dataclasses
import os
import statistics
import tempfile
import time
from pathlib import Path

from compass_eol.stations.compose import SimOptions, open_station
from compass_eol.stations.progress import Progress
from compass_eol.stations.sequence import planned_cycle_s

from .streaming import STATION


@dataclasses.dataclass
class CycleResult:
    time_scale: float
    verdict: str
    wall_s: float
    planned_wall_s: float
    home_s: float
    phases: dict

    @property
    def overhead_s(self) -> float:
        return self.wall_s - self.planned_wall_s - self.home_s

    @property
    def overhead_pct(self) -> float:
        return 100.0 * self.overhead_s / self.wall_s


def units_in_a_row(recipe_path: Path, time_scale: float, units: int, progress=print) -> list[CycleResult]:
    out = []
    with tempfile.TemporaryDirectory(prefix="compass-eol-bench-") as d, \
            open_station(STATION, recipe_path, data_dir=Path(d), sim=SimOptions(time_scale=time_scale)) as opened:
        recipe, tilt = opened.recipe, opened.config.fixture.axes["pitch"]
        planned = planned_cycle_s(tilt.max_speed_dps, tilt.accel_dps2, recipe.poses + recipe.verification)
        station = opened.station(Progress(open(os.devnull, "w"), live=False))
        progress(f"  {units} unit(s) of {recipe.name} in a row at time scale {time_scale:g} "
                 f"(about {planned / time_scale:.0f} s of motion and dwell each)")
        for i in range(units):
            t0 = time.perf_counter()
            res = asyncio.run(station.run())
            wall = time.perf_counter() - t0
            ph: dict[str, float] = {}
            for p in res.record.phases:
                ph[p["name"]] = ph.get(p["name"], 0.0) + p["seconds"]
            out.append(CycleResult(time_scale, res.record.verdict, wall, planned / time_scale, ph.get("home", 0.0), ph))
            progress(f"    unit {i + 1}: {res.record.verdict} in {wall:.1f} s"
                     + (f": {res.record.reason}" if res.record.verdict not in ("PASS", "FAIL") else ""))
        station.close()
    return out


def _loop_table(loop: list[CycleResult]) -> list[str]:
    lines = ["| unit | verdict | cycle wall | motion + dwell demanded | homing | software overhead | share |",
             "|---|---|---|---|---|---|---|"]
    for i, r in enumerate(loop, 1):
        lines.append(f"| {i} | {r.verdict} | {r.wall_s:.1f} s | {r.planned_wall_s:.1f} s | {r.home_s:.2f} s | "
                     f"{r.overhead_s:.2f} s | {r.overhead_pct:.1f} % |")
    return lines


def run_loop(recipe_path: Path, fast_scale: float = 15.0, real_time: bool = True, progress=print,
             units: int = 10) -> tuple[str, bool]:
    loop = units_in_a_row(recipe_path, fast_scale, units, progress)
    rt = units_in_a_row(recipe_path, 1.0, 1, progress)[0] if real_time else None
    n_pass = sum(r.verdict == "PASS" for r in loop)
    over = [r.overhead_s for r in loop]
    lines = [f"Recipe `{Path(recipe_path).name}`, simulated station (its own process), good unit; {units} units "
             f"in a row at the {fast_scale:g}x clock, as `run --loop` runs them (one Station, one simulator).", ""]
    lines += _loop_table(loop)
    lines += ["", f"{n_pass} of {units} PASS; software overhead per cycle median {statistics.median(over):.2f} s, "
              f"max {max(over):.2f} s."]
    if rt is not None:
        lines += ["", "One cycle at real time:", ""] + _loop_table([rt])
    names = list(loop[-1].phases)
    lines += ["", "Wall seconds per phase (last unit of the loop" + (", and the real-time cycle" if rt else "") + "):",
              "", "| phase | " + f"{fast_scale:g}x |" + (" 1x |" if rt else ""), "|---|---|" + ("---|" if rt else "")]
    for n in names:
        lines.append(f"| {n} | {loop[-1].phases.get(n, 0.0):.2f} |" + (f" {rt.phases.get(n, 0.0):.2f} |" if rt else ""))
    ok = n_pass == units and max(r.wall_s for r in loop) < 40.0 and (
        rt is None or (rt.overhead_pct < 5.0 and rt.verdict == "PASS"))
    lines += ["", f"Requirements: every unit of the loop PASS ({n_pass}/{units}); a fast-clock cycle under 40 s wall "
              f"(the longest {max(r.wall_s for r in loop):.1f} s, homing included); software overhead under 5 % "
              "of a real-time cycle" + (f" ({rt.overhead_pct:.1f} %)" if rt else " (not measured: --no-real-time)")
              + f": {'met' if ok else 'NOT met'}."]
    return "\n".join(lines), ok
