"""``compass-eol recipe design``: the shortest calibration recipe for a stated use (bench/design.py)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from compass_eol.common.fileio import atomic_write_text, is_stdio, summary_stream

from .common import EXIT_ABORTED, EXIT_FAIL, EXIT_OK, number, output, program


def cmd_design(args) -> int:
    from compass_eol.bench import design
    from compass_eol.common.toml_table import read_toml
    from compass_eol.recipes.recipe import RecipeError, load_recipe
    from compass_eol.stations.config import load_station

    base = load_recipe(args.base)
    station = load_station(args.station)
    table, tilt = station.fixture.axes["azimuth"], station.fixture.axes["pitch"]
    static = args.target_static if args.target_static is not None else 0.5 * (base.high("static_heading_rmse") or 0.5)
    use = design.Use(args.max_turn_rate, args.target_dynamic, static)
    verify_dps = min(use.max_turn_rate_dps, table.max_speed_dps)
    progress = (lambda line: print(f"  {line}", file=sys.stderr)) if args.verbose else (lambda line: None)
    text_of = design.Writer(base, read_toml(base.path, "recipe", RecipeError)[0], use, station)
    stop = args.stop
    confirm = design.on_simulated_station(args.station, base, text_of, stop=stop) if station.sim is not None else (
        lambda t: None)
    best, tried = design.design(base, use, table.max_speed_dps, tilt, progress, confirm,
                                stopped=lambda: stop is not None and stop.requested)
    if stop is not None and stop.requested:
        print(f"compass-eol recipe design: stopped ({stop.reason}) after {tried} candidate(s); nothing written",
              file=sys.stderr)
        return EXIT_ABORTED
    if best is None:
        print(f"compass-eol recipe design: none of the {tried} candidates cut from {base.path} meets "
              f"{use.dynamic_deg:g} deg dynamic and {use.static_deg:g} deg static at {use.max_turn_rate_dps:g} deg/s "
              "on every unit", file=sys.stderr)
        return EXIT_FAIL
    recipe = design.with_verification_at(best.recipe, verify_dps)
    motion, cycle = best.motion_s, design.cycle_s(recipe, tilt)
    doc, text = text_of(best)
    if not is_stdio(args.output):
        design.copy_pictures(base, doc, args.output.parent)
    atomic_write_text(args.output, text)
    summary = {"recipe": str(args.output), "candidate": best.name, "calibration_motion_s": round(motion, 1),
               "cycle_motion_s": round(cycle, 1), "expected_uph": round(3600.0 / (cycle + design.HANDLING_S), 1),
               "worst_static_deg": round(best.worst[0], 4), "worst_dynamic_deg": round(best.worst[1], 4),
               "units": len(best.results), "candidates_tried": tried, "verification_turn_dps": verify_dps}
    out = summary_stream(args.output)
    if args.json:
        print(json.dumps(summary), file=out)
    else:
        print(f"{args.output}: {best.name}; calibration motion {motion:.0f} s, cycle motion {cycle:.0f} s, expected "
              f"{summary['expected_uph']:g} UPH; worst unit {best.worst[0]:.3f} deg static, {best.worst[1]:.3f} deg "
              f"dynamic at {use.max_turn_rate_dps:g} deg/s ({tried} candidates tried); run it with: {program()} run "
              f"--station {args.station} --recipe {args.output}", file=out)
    return EXIT_OK


def add_parser(sub) -> None:
    p = sub.add_parser("recipe", help="recipe tools: design the shortest calibration for a stated use")
    rs = p.add_subparsers(dest="recipe_command", required=True)
    d = rs.add_parser("design", help="search calibrations cut from a base recipe across simulated units, like and "
                      "unlike, and write the shortest whose worst unit meets the targets at the stated turn rate")
    d.add_argument("--max-turn-rate", type=number(1.0, 180.0), required=True, metavar="DPS",
                   help="the turn rate the product must hold its heading at, deg/s (1 to 180)")
    d.add_argument("--target-dynamic", type=number(0.0, 10.0, above=True), required=True, metavar="DEG",
                   help="the dynamic heading RMSE every unit may have at that rate, deg")
    d.add_argument("--target-static", type=number(0.0, 10.0, above=True), metavar="DEG",
                   help="the static heading RMSE every unit may have (default half the base recipe's limit)")
    d.add_argument("--base", default="five_pose", help="the recipe to cut from: a shipped name or a path "
                   "(default five_pose); its prompts, verification poses and limits are kept")
    d.add_argument("--station", default="sim", help="station config whose turntable and tilt stage bound the "
                   "turn rates and time the motion (default sim)")
    d.add_argument("-o", "--output", type=output, default=Path("-"),
                   help="where to write the recipe (default -: stdout; a file gets the base's pictures beside it)")
    d.add_argument("--json", action="store_true", help="the summary as one JSON object")
    d.add_argument("-v", "--verbose", action="store_true", help="each candidate tried, on stderr")
    d.set_defaults(func=cmd_design, takes_stop=True)
