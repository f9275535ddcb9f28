"""compass-eol bench recipe: how much calibration motion the dynamic model needs.

Candidate calibration sequences (static points per pose, dwell time, turn
rate, which poses) are cut from recipes/five_pose.toml. For each, the five
benchmark units are calibrated on a simulated run of it and checked on
independent simulated five-pose runs at 30 and 60 deg/s (the accuracy
benchmark's verification), and the calibration motion is what the station
would spend on it (stations/sequence.py planned_fixture_s, tilt moves
included). A candidate qualifies when every unit keeps at least a factor of
two margin to both limits on both verification runs; the shortest one that
qualifies is the fast recipe. The shipped recipes are scored the same way.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

from compass_eol.calibration.dynamic import DynamicOptions
from compass_eol.calibration.fit import fit
from compass_eol.calibration.metrics import evaluate
from compass_eol.sim.trajectory import TurnPlan
from compass_eol.recipes.recipe import Recipe, load_recipe
from compass_eol.common.shipped import resolve
from compass_eol.stations.config import load_station
from compass_eol.stations.sequence import planned_fixture_s

from compass_eol.sim.datasets import simulated_dataset

FIVE_POSE = resolve("five_pose", "compass_eol.recipes")
FAST = resolve("fast", "compass_eol.recipes")
UNITS = 5
#: Margin asked of every unit on both limits: its RMSE at most limit / MARGIN.
MARGIN = 2.0
POSE_SETS = {"five": ("level", "pitched forward", "pitched back", "rolled left", "rolled right"),
             "four (no level)": ("pitched forward", "pitched back", "rolled left", "rolled right"),
             "three": ("level", "pitched forward", "rolled right")}


@dataclasses.dataclass
class Scored:
    name: str
    recipe: Recipe
    motion_s: float
    static: list[float]
    dynamic: list[float]

    def margin(self, limits: dict) -> float:
        """The smallest limit / RMSE over every unit and both figures."""
        return min(min(limits["static_heading_rmse"] / max(s, 1e-9) for s in self.static),
                   min(limits["dynamic_heading_rmse"] / max(d, 1e-9) for d in self.dynamic))


def candidate(base: Recipe, poses: str, points: int, dwell_s: float, rate_dps: float) -> Recipe:
    """five_pose's calibration cut to these poses, static points, dwell and turn rate."""
    keep = [p for p in base.poses if p.name in POSE_SETS[poses]]
    cut = tuple(dataclasses.replace(p, headings_deg=tuple(360.0 * k / points for k in range(points)),
                                    dwell_s=dwell_s, turn_rate_dps=rate_dps) for p in keep)
    return dataclasses.replace(base, poses=cut)


def plan_of(recipe: Recipe) -> TurnPlan:
    """The offline simulator's plan of a recipe whose calibration poses share rate, dwell and points."""
    p0 = recipe.poses[0]
    return TurnPlan(poses=tuple((p.pitch_deg, p.roll_deg) for p in recipe.poses), turn_rate_dps=p0.turn_rate_dps,
                    accel_dps2=p0.accel_dps2, static_points=len(p0.headings_deg), dwell_s=p0.dwell_s,
                    settle_s=p0.settle_s)


def score(name: str, recipe: Recipe, verify: dict, tilt) -> Scored:
    plan = plan_of(recipe)
    static, dynamic = [], []
    for u in range(1, UNITS + 1):
        cal = simulated_dataset("good", u, 400 + u, plan)
        prm = fit(cal, recipe.method, None, DynamicOptions(p=recipe.p, q=recipe.q,
                                                           max_spectral_radius=recipe.max_spectral_radius), False)
        for vds in verify[u]:
            s = evaluate(vds, prm)
            static.append(s.static.rmse_deg)
            dynamic.append(s.dynamic.rmse_deg)
    return Scored(name, recipe, planned_fixture_s(tilt.max_speed_dps, tilt.accel_dps2, recipe.poses), static, dynamic)


def run(progress=print, grid=None) -> tuple[str, bool]:
    base = load_recipe(FIVE_POSE)
    limits = {lm.name: lm.high for lm in base.limits}
    tilt = load_station("sim").fixture.axes["pitch"]
    verify = {u: [simulated_dataset("good", u, 200 + u, TurnPlan(turn_rate_dps=30.0)),
                  simulated_dataset("good", u, 300 + u, TurnPlan(turn_rate_dps=60.0))] for u in range(1, UNITS + 1)}
    grid = grid or list(itertools.product(POSE_SETS, (8, 6, 4, 3), (2.0, 1.0), (30.0, 45.0, 60.0)))
    scored = []
    for i, (poses, points, dwell, rate) in enumerate(grid, 1):
        name = f"{poses} poses, {points} points, {dwell:g} s dwell, {rate:g} deg/s"
        scored.append(score(name, candidate(base, poses, points, dwell, rate), verify, tilt))
        progress(f"  {i}/{len(grid)} {name}: {scored[-1].motion_s:.0f} s, margin {scored[-1].margin(limits):.2f}")
    shipped = [score(f"shipped {p.name}", load_recipe(p), verify, tilt) for p in (FIVE_POSE, FAST) if p.exists()]
    text, ok = _markdown(scored, shipped, limits)
    designed, met = designed_against_fast(base, progress)
    return text + "\n\n" + designed, ok and met


def designed_against_fast(base: Recipe, progress) -> tuple[str, bool]:
    """``recipe design`` for what fast.toml reaches at its own 60 deg/s on every unit of the envelope bench
    (like and unlike), each pick confirmed by a unit run through it on the simulated station, as the command
    does: the designed recipe must be shorter."""
    from compass_eol.common.toml_table import read_toml
    from compass_eol.recipes.recipe import RecipeError

    from .design import Use, Writer, design, on_simulated_station, score_all
    fast, station = load_recipe(FAST), load_station("sim")
    tilt = station.fixture.axes["pitch"]
    rate = fast.poses[0].turn_rate_dps
    reached = score_all(fast, Use(rate, 0.0, 0.0))
    use = Use(rate, _up(reached.worst[1]), _up(reached.worst[0]))
    confirm = on_simulated_station("sim", base, Writer(base, read_toml(base.path, "recipe", RecipeError)[0], use,
                                                       station))
    best, tried, _ = design(base, use, station.fixture.axes["azimuth"].max_speed_dps, tilt, confirm=confirm)
    fast_s = planned_fixture_s(tilt.max_speed_dps, tilt.accel_dps2, fast.poses)
    lines = [f"`recipe design --max-turn-rate {rate:g} --target-dynamic {use.dynamic_deg:g} --target-static "
             f"{use.static_deg:g}`: what fast.toml reaches at {rate:g} deg/s on the worst of the "
             f"{len(reached.results)} units of `bench envelope` (the project's own and the unlike ones), searched "
             "across the same units, the pick confirmed by a unit run through it on the simulated station.",
             "", "| recipe | calibration motion | worst static RMSE | worst dynamic RMSE |", "|---|---|---|---|",
             f"| shipped fast.toml | {fast_s:.0f} s | {reached.worst[0]:.3f} | {reached.worst[1]:.3f} |"]
    if best is None:
        return "\n".join(lines + ["", f"Requirement: a designed recipe shorter than fast.toml: NOT met (none of "
                                        f"{tried} candidates meets the target)."]), False
    lines.append(f"| designed: {best.name} | {best.motion_s:.0f} s | {best.worst[0]:.3f} | {best.worst[1]:.3f} |")
    met = best.motion_s < fast_s
    progress(f"  designed: {best.name}, {best.motion_s:.0f} s against fast.toml's {fast_s:.0f} s")
    return "\n".join(lines + ["", f"Requirement: the designed recipe's calibration motion under fast.toml's for the "
                                    f"same target: {'met' if met else 'NOT met'} ({best.motion_s:.0f} s of "
                                    f"{fast_s:.0f} s; {tried} candidates tried)."]), met


def _up(x: float) -> float:
    """A target a hair above what was reached, in the hundredths a person would write."""
    return math.ceil(x * 100.0 + 1e-9) / 100.0


def _row(s: Scored, limits: dict, ref_s: float) -> str:
    m = s.margin(limits)
    return (f"| {s.name} | {s.motion_s:.0f} s | {s.motion_s / ref_s:.2f} | {max(s.static):.3f} | {max(s.dynamic):.3f} "
            f"| {m:.2f} | {'yes' if m >= MARGIN else 'no'} |")


def _markdown(scored: list[Scored], shipped: list[Scored], limits: dict) -> tuple[str, bool]:
    ref = next(s for s in shipped if s.name.endswith("five_pose.toml")).motion_s
    head = ["| candidate | calibration motion | of five_pose's | worst static RMSE | worst dynamic RMSE | "
            "margin (limit / worst) | qualifies |", "|---|---|---|---|---|---|---|"]
    ok_ones = sorted((s for s in scored if s.margin(limits) >= MARGIN), key=lambda s: s.motion_s)
    robust = [
        p for p in POSE_SETS if all(s.margin(limits) >= MARGIN for s in scored if s.name.startswith(p + " poses"))
    ]
    pick = next((s for s in ok_ones if any(s.name.startswith(p + " poses") for p in robust)), None)
    lines = [f"{UNITS} benchmark units, each calibrated on the candidate and verified on independent five-pose runs "
             f"at 30 and 60 deg/s; limits {limits['static_heading_rmse']:g} deg static, "
             f"{limits['dynamic_heading_rmse']:g} deg dynamic; a candidate qualifies with a margin of at least "
             f"{MARGIN:g} on both, on every unit and run.", ""]
    lines += ["Shortest qualifying candidates:", ""] + head + [_row(s, limits, ref) for s in ok_ones[:8]]
    lines += ["", "Pose sets every one of whose candidates qualifies (robust to the sequence's details): "
              + (", ".join(robust) or "none") + ". The fast recipe is the shortest qualifying candidate of such a "
              "set" + (f": **{pick.name}** ({pick.motion_s:.0f} s, margin {pick.margin(limits):.2f})." if pick else
                       ": none.")
              + " A set whose candidates qualify here and fail there (a margin of 2.3 next to 1.4) qualified by the "
              "draw of the noise, not by what it measures."]
    lines += (
        ["", "Every candidate:", ""] + head + [_row(s, limits, ref) for s in sorted(scored, key=lambda s: s.motion_s)]
    )
    lines += ["", "Shipped recipes:", ""] + head + [_row(s, limits, ref) for s in shipped]
    fast = next((s for s in shipped if s.name.endswith("fast.toml")), None)
    ok = fast is not None and fast.margin(limits) >= MARGIN and fast.motion_s <= 0.5 * ref
    lines += ["", "Requirement: recipes/fast.toml at most half the calibration motion of five_pose.toml with a margin "
              f"of {MARGIN:g} on both limits on every unit: "
              + ("met" if ok else "NOT met") + (f" ({fast.motion_s:.0f} s of {ref:.0f} s, margin "
                                                 f"{fast.margin(limits):.2f})." if fast else " (no fast.toml).")]
    return "\n".join(lines), ok
