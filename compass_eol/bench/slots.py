"""compass-eol bench station, part two: units per hour with 1, 4 and 8 units in one motion.

Each station is the simulated one (stations/sim.toml for one unit, and for N
slots the same fixture with N serial slots spread round the table and a good
unit in each), the simulator in its own process as on a line. One cycle per
case; per case the cycle's wall time, the motion and dwell the recipe
demands, homing, the software overhead (the rest), units per hour, every
slot's verdict and the wall seconds of each phase (of the fit phase the
slowest slot's: the N fits run side by side in worker processes).
"""

from __future__ import annotations

import asyncio
import dataclasses
import os
import re
import tempfile
import time
from pathlib import Path

from compass_eol.stations.compose import SimOptions, open_station
from compass_eol.stations.progress import Progress
from compass_eol.stations.sequence import planned_cycle_s

from .station_cycle import CycleResult
from .streaming import STATION


@dataclasses.dataclass
class SlotsCycle(CycleResult):
    """One cycle of N units (``verdict``: PASS only if every slot passed)."""

    recipe: str = ""
    slots: int = 1
    verdicts: list[str] = dataclasses.field(default_factory=list)

    @property
    def units_per_hour(self) -> float:
        """At this clock's wall time (meaningful at real time)."""
        return 3600.0 * self.slots / self.wall_s

    @property
    def all_pass(self) -> bool:
        return self.verdicts == ["PASS"] * self.slots


def station_toml(n: int) -> str:
    """stations/sim.toml with ``n`` serial slots spread round the table, a good unit in each."""
    text = STATION.read_text(encoding="utf-8")
    start, end = text.index("[compass]"), text.index("[field]")
    slots = "".join(f"[[slots]]\ntransport = \"serial\"\nmount_deg = [{360.0 * i / n:.1f}, 0.0, 0.0]\n"
                    "[slots.serial]\nport = \"sim\"\nbaudrate = 115200\n\n" for i in range(n))
    units = "".join(f"\n[[sim.units]]\nkind = \"good\"\nseed = {31 + i}\n" for i in range(n))
    text = re.sub(r'id = "SIM-01"', f'id = "SIM-{n:02d}"', text[:start] + slots + text[end:], count=1)
    return text + units


def one_cycle(recipe_path: Path, n: int, time_scale: float, progress=print) -> SlotsCycle:
    with tempfile.TemporaryDirectory(prefix="compass-eol-bench-slots-") as d:
        path = STATION if n == 1 else Path(d) / f"sim{n}.toml"
        if n > 1:
            path.write_text(station_toml(n), encoding="utf-8")
        sim = SimOptions(time_scale=time_scale)
        with open_station(path, recipe_path, data_dir=Path(d) / "data", sim=sim) as opened:
            recipe, tilt = opened.recipe, opened.config.fixture.axes["pitch"]
            planned = planned_cycle_s(tilt.max_speed_dps, tilt.accel_dps2, recipe.poses + recipe.verification)
            station = opened.station(Progress(open(os.devnull, "w"), live=False))
            try:
                t0 = time.perf_counter()
                results = asyncio.run(station.run_slots({i: None for i in range(1, n + 1)}))
                wall = time.perf_counter() - t0
            finally:
                station.close()
    recs = [r.result.record for r in results if r.result is not None]
    phases: dict[str, float] = {}
    for rec in recs:                    # the slowest slot's time per phase
        for p in rec.phases:
            phases[p["name"]] = max(phases.get(p["name"], 0.0), p["seconds"])
    verdicts = [r.verdict for r in recs]
    res = SlotsCycle(time_scale, "PASS" if verdicts == ["PASS"] * n else "FAIL", wall, planned / time_scale,
                     phases.get("home", 0.0), phases, recipe=Path(recipe_path).name, slots=n, verdicts=verdicts)
    progress(f"    {res.recipe}, {n} slot(s) at {time_scale:g}x: {', '.join(res.verdicts)} in {wall:.1f} s")
    for i, rec in enumerate(recs, 1):      # what an ERROR or an ABORTED was, not only that it was
        if rec.verdict not in ("PASS", "FAIL"):
            progress(f"      slot {i}: {rec.verdict} in {rec.phase}: {rec.reason}")
    return res


def table(cycles: list[SlotsCycle]) -> list[str]:
    lines = ["| recipe | slots | clock | verdicts | cycle wall | motion + dwell | homing | overhead | share | "
             "fit phase | units/hour | cycle / 1-slot cycle |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    base = {(c.recipe, c.time_scale): c.wall_s for c in cycles if c.slots == 1}
    for c in cycles:
        ratio = c.wall_s / base[(c.recipe, c.time_scale)] if (c.recipe, c.time_scale) in base else float("nan")
        uph = f"{c.units_per_hour:.1f}" if c.time_scale == 1.0 else "-"
        n_pass = sum(v == "PASS" for v in c.verdicts)
        lines.append(f"| {c.recipe} | {c.slots} | {c.time_scale:g}x | {n_pass}/{c.slots} PASS | {c.wall_s:.1f} s | "
                     f"{c.planned_wall_s:.1f} s | {c.home_s:.1f} s | {c.overhead_s:.2f} s | {c.overhead_pct:.1f} % | "
                     f"{c.phases.get('fit', 0.0):.2f} s | {uph} | {ratio:.3f} |")
    return lines


def phase_table(cycles: list[SlotsCycle]) -> list[str]:
    names = list(dict.fromkeys(n for c in cycles for n in c.phases))
    head = "| phase | " + " | ".join(f"{c.recipe} {c.slots} @ {c.time_scale:g}x" for c in cycles) + " |"
    lines = [head, "|---|" + "---|" * len(cycles)]
    for n in names:
        lines.append(f"| {n} | " + " | ".join(f"{c.phases.get(n, 0.0):.2f}" for c in cycles) + " |")
    return lines


def run(recipes: list[Path], fast_scale: float, real_time: bool, slots=(1, 4, 8), progress=print):
    """The markdown section, and whether the figures are met (8 slots at most 1.15x the one-slot cycle at
    real time, software overhead under 5 % there, every slot PASS)."""
    cycles = [one_cycle(r, n, fast_scale, progress) for r in recipes for n in slots]
    if real_time:
        cycles += [one_cycle(r, n, 1.0, progress) for r in recipes for n in slots]
    ok, why = True, []
    for c in cycles:
        if not c.all_pass:
            ok = False
            why.append(f"{c.recipe} {c.slots} slot(s) at {c.time_scale:g}x: {', '.join(c.verdicts)}")
    for c in cycles:
        if c.time_scale != 1.0:
            continue
        base = next(b for b in cycles if b.recipe == c.recipe and b.time_scale == 1.0 and b.slots == 1)
        if c.slots > 1 and c.wall_s > 1.15 * base.wall_s:
            ok = False
            why.append(f"{c.recipe} {c.slots} slots: cycle {c.wall_s / base.wall_s:.3f} x the one-slot cycle")
        if c.overhead_pct >= 5.0:
            ok = False
            why.append(f"{c.recipe} {c.slots} slot(s): overhead {c.overhead_pct:.1f} %")
    lines = ["Units in one motion (the simulator in its own process; one cycle per row; serial slots; the "
             "fit phase is the slowest slot's, its N fits side by side in worker processes on "
             f"{os.cpu_count()} cores):", ""]
    lines += table(cycles) + ["", "Wall seconds per phase (the slowest slot's):", ""] + phase_table(cycles)
    lines += ["", "Requirements: every slot PASS; at real time 8 slots at most 1.15 x the one-slot cycle and software "
              "overhead under 5 % of every cycle" + ("" if real_time else " (not measured: --no-real-time)") + ": "
              + ("met." if ok else "NOT met: " + "; ".join(why) + ".")]
    return lines, ok
