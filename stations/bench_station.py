"""compass-eol bench station: cycle time and software overhead of the station's main job.

The simulator runs as its own process (stations/sim.toml). One full cycle of
the recipe runs at real time and one at the simulator's fast clock. Overhead
is the wall time of the cycle (the whole Station.run: opening the devices to
the report written) minus the motion and dwell time the recipe
demands (moves at the recipe's rates and accelerations, dwell, settling,
tilting: sequence.planned_seconds) and minus homing (also motion).
"""

from __future__ import annotations

import asyncio
import dataclasses
import os
import tempfile
import time
from pathlib import Path

from fixture.sim.endpoints import with_endpoints
from recipes.recipe import load_recipe

from .bench_fixture import SimProcess
from .config import load_station
from .controller import Station
from .progress import Progress

STATION = Path(__file__).with_name("sim.toml")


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


def cycle(recipe_path: Path, time_scale: float, progress=print) -> CycleResult:
    st = load_station(STATION)
    recipe = load_recipe(recipe_path)
    with tempfile.TemporaryDirectory(prefix="compass-eol-bench-") as d, SimProcess(time_scale) as sp:
        st = dataclasses.replace(st, data_dir=Path(d))
        station = Station(st, recipe, with_endpoints(st.fixture, sp.endpoints), time_scale,
                          Progress(open(os.devnull, "w"), live=False))
        progress(f"  one cycle of {recipe.name} at time scale {time_scale:g} "
                 f"(about {station.planned_fixture_s() / time_scale:.0f} s of motion and dwell)")
        t0 = time.perf_counter()
        res = asyncio.run(station.run())
        wall = time.perf_counter() - t0
    ph: dict[str, float] = {}
    for p in res.record.phases:
        ph[p["name"]] = ph.get(p["name"], 0.0) + p["seconds"]
    return CycleResult(time_scale, res.record.verdict, wall, station.planned_fixture_s() / time_scale,
                       ph.get("home", 0.0), ph)


def run(recipe_path: Path, fast_scale: float = 15.0, real_time: bool = True, progress=print) -> tuple[str, bool]:
    results = [cycle(recipe_path, fast_scale, progress)]
    if real_time:
        results.insert(0, cycle(recipe_path, 1.0, progress))
    lines = [f"Recipe `{Path(recipe_path).name}`, simulated station (its own process), good unit.", "",
             "| time scale | verdict | cycle wall | motion + dwell demanded | homing | software overhead | share |",
             "|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r.time_scale:g}x | {r.verdict} | {r.wall_s:.1f} s | {r.planned_wall_s:.1f} s | "
                     f"{r.home_s:.2f} s | {r.overhead_s:.2f} s | {r.overhead_pct:.1f} % |")
    names = list(results[0].phases)
    lines += ["", "Wall seconds per phase:", "", "| phase | " + " | ".join(f"{r.time_scale:g}x" for r in results) + " |",
              "|---|" + "---|" * len(results)]
    for n in names:
        lines.append(f"| {n} | " + " | ".join(f"{r.phases.get(n, 0.0):.2f}" for r in results) + " |")
    fast = results[-1]
    rt = results[0] if real_time else None
    ok = fast.wall_s < 30.0 and fast.verdict == "PASS" and (rt is None or (rt.overhead_pct < 5.0 and rt.verdict == "PASS"))
    lines += ["", "Requirements: software overhead under 5 % of the cycle at real time"
              + (f" ({rt.overhead_pct:.1f} %)" if rt else " (not measured: --no-real-time)")
              + f"; a fast-clock cycle under 30 s wall ({fast.wall_s:.1f} s): {'met' if ok else 'NOT met'}."]
    return "\n".join(lines), ok
