"""compass-eol command line.

Exit status: 0 success; 1 a benchmark missed a requirement; 2 bad input,
insufficient data or an unusable result (one line on stderr says which file,
line, column or parameter and why); 3 a device of the fixture or a store
failed (the line names the device and what it was doing); 130 interrupted.
``run``: 0 PASS, 1 FAIL, 2 bad input or usage, 3 ERROR, 4 ABORTED, 130
interrupted at a prompt; with ``--loop`` the worst verdict of its units.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import sys
from pathlib import Path

from calibration.fileio import summary_stream

from .exits import EXIT_ABORTED, EXIT_BAD_INPUT, EXIT_DEVICE, EXIT_FAIL, EXIT_INTERRUPTED, EXIT_OK  # noqa: F401


class UsageError(ValueError):
    """A command-line value that is wrong for its flag."""


def _field_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("local field (overrides the dataset's sidecar)")
    g.add_argument("--field-intensity", type=float, metavar="UT", help="total intensity F, uT")
    g.add_argument("--field-inclination", type=float, metavar="DEG", help="inclination I, deg (down positive)")
    g.add_argument("--wmm", metavar="LAT,LON,ALT_KM[,YYYY-MM-DD]",
                   help="compute the field from WMM2025 for this place (and date; default today)")


def _resolve_field(args, ds):
    from calibration.field import LocalField

    if args.wmm:
        parts = args.wmm.split(",")
        try:
            lat, lon, alt = (float(x) for x in parts[:3])
            date = dt.date.fromisoformat(parts[3]) if len(parts) > 3 else dt.date.today()
        except ValueError:
            raise UsageError(f"--wmm {args.wmm!r}: expected LAT,LON,ALT_KM[,YYYY-MM-DD]") from None
        return LocalField.from_wmm(lat, lon, alt, date)
    side = ds.field
    f = args.field_intensity if args.field_intensity is not None else (side.intensity_uT if side else None)
    i = args.field_inclination if args.field_inclination is not None else (side.inclination_deg if side else None)
    if f is None or i is None:
        missing = "--field-intensity" if f is None else "--field-inclination"
        raise UsageError(f"{ds.source}: no local field: give {missing} (or --wmm), or put "
                         "field_intensity_uT and field_inclination_deg in the sidecar")
    return LocalField(f, i)


def cmd_fit(args) -> int:
    from calibration.dataset import read_csv
    from calibration.dynamic import DynamicOptions
    from calibration.fit import fit

    ds = read_csv(args.dataset)
    fld = _resolve_field(args, ds)
    opts = DynamicOptions(p=args.p, q=args.q, max_spectral_radius=args.max_spectral_radius)
    params = fit(ds, args.method, fld, opts, validate=not args.no_validate)
    params.save(args.output)
    d = params.diagnostics
    h = d["heading"]
    msg = (f"{args.method}: {params.n_parameters} parameters -> {args.output}; "
           f"fit data heading RMSE static {_f(h['static']['rmse_deg'])} deg, dynamic {_f(h['dynamic']['rmse_deg'])} deg")
    if "lopo" in d and "static_rmse_deg" in d["lopo"]:
        msg += (f"; leave-one-pose-out static {_f(d['lopo']['static_rmse_deg'])} deg, "
                f"dynamic {_f(d['lopo']['dynamic_rmse_deg'])} deg")
    if params.q:
        msg += f"; spectral radius {d['spectral_radius']:.3f}"
    print(msg, file=summary_stream(args.output))
    return EXIT_OK


def cmd_evaluate(args) -> int:
    from calibration.dataset import read_csv
    from calibration.metrics import evaluate
    from calibration.model import ArxParams

    ds = read_csv(args.dataset)
    params = ArxParams.load(args.params)
    if abs(params.sample_rate_hz - ds.sample_rate_hz) > 0.01 * ds.sample_rate_hz:
        raise UsageError(f"{args.params}: sample_rate_hz {params.sample_rate_hz:g} does not match "
                         f"{args.dataset} ({ds.sample_rate_hz:.4g} Hz)")
    sc = evaluate(ds, params)
    if args.json:
        print(json.dumps({"dataset": str(args.dataset), "params": str(args.params),
                          "method": params.method, **sc.to_json()}, indent=1))
        return EXIT_OK
    print(f"{args.dataset} with {params.method} parameters ({args.params})")
    print(f"{'pose':>6} {'static RMSE':>12} {'static max':>11} {'dynamic RMSE':>13} {'dynamic max':>12}")
    for p, d in sc.per_pose.items():
        print(f"{p:>6} {_f(d['static'].rmse_deg):>12} {_f(d['static'].max_abs_deg):>11} "
              f"{_f(d['dynamic'].rmse_deg):>13} {_f(d['dynamic'].max_abs_deg):>12}")
    print(f"{'all':>6} {_f(sc.static.rmse_deg):>12} {_f(sc.static.max_abs_deg):>11} "
          f"{_f(sc.dynamic.rmse_deg):>13} {_f(sc.dynamic.max_abs_deg):>12}   (deg)")
    return EXIT_OK


def cmd_simulate(args) -> int:
    from calibration.dataset import write_csv
    from calibration.field import LocalField
    from fixture.sim.trajectory import TurnPlan

    from benchmarks.simdata import BENCH_FIELD, simulated_dataset

    for flag, value, lo, hi in (("--sample-rate", args.sample_rate, 1.0, 2000.0),
                                ("--turn-rate", args.turn_rate, 0.1, 360.0),
                                ("--static-points", args.static_points, 1, 360),
                                ("--dwell", args.dwell, 0.0, 3600.0)):
        if not lo <= value <= hi:
            raise UsageError(f"{flag} {value:g} is outside [{lo:g}, {hi:g}]")
    fld = BENCH_FIELD
    if args.field_intensity is not None or args.field_inclination is not None:
        fld = LocalField(args.field_intensity if args.field_intensity is not None else BENCH_FIELD.intensity_uT,
                         args.field_inclination if args.field_inclination is not None else BENCH_FIELD.inclination_deg)
    plan = TurnPlan(turn_rate_dps=args.turn_rate, static_points=args.static_points, dwell_s=args.dwell)
    ds = simulated_dataset(args.unit, args.unit_seed, args.seed, plan, fld, args.sample_rate)
    write_csv(ds, args.output, {"simulated_unit": args.unit, "unit_seed": args.unit_seed, "run_seed": args.seed})
    print(f"{args.output}: {len(ds)} samples, {len(ds.poses)} poses, unit {args.unit} #{args.unit_seed}"
          + (f"; no sidecar on stdout: fit it with --field-intensity {ds.field.intensity_uT:g} --field-inclination "
             f"{ds.field.inclination_deg:g}" if str(args.output) == "-" and ds.field else ""),
          file=summary_stream(args.output))
    return EXIT_OK


def _emit(args, section: str, md: str, ok: bool, command: str) -> int:
    """A benchmark's markdown to stdout, and into its section of --update FILE."""
    from benchmarks import methods as bench
    if not md.startswith("Host:"):       # every bench says what it ran beside (load is the machine's, shared)
        md = f"Host: {os.cpu_count()} cores; load average {os.getloadavg()[0]:.1f} when the bench ended.\n\n" + md
    print(md)
    if args.update:
        bench.update_section(args.update, section, md, command)
    return EXIT_OK if ok else EXIT_FAIL


def cmd_bench(args) -> int:
    from benchmarks import methods as bench

    def say(m):
        print(m, file=sys.stderr, flush=True)
    recipes = Path(__file__).resolve().parents[1] / "recipes"
    scale = args.time_scale or 15.0             # the station and soak benches' clock; the fixture bench's is 20
    if args.what == "accuracy":
        res = bench.accuracy(progress=say)
        return _emit(args, "accuracy", res.markdown, res.ok, "compass-eol bench accuracy")
    if args.what == "results":
        from benchmarks import stores
        return _emit(args, "results", *stores.run(progress=say), "compass-eol bench results")
    if args.what == "station":
        from benchmarks import station_cycle as bench_station
        recipe = args.recipe or recipes / "five_pose.toml"
        md, ok = bench_station.run(recipe, scale, not args.no_real_time, progress=say, units=args.units,
                                   slot_recipes=[recipe] if args.recipe else [recipes / "five_pose.toml",
                                                                             recipes / "fast.toml"])
        return _emit(args, "station", md, ok, "compass-eol bench station" + (f" --units {args.units}" if
                     args.units != 10 else "") + (" --no-real-time" if args.no_real_time else ""))
    if args.what == "recipe":
        from benchmarks import recipes as bench_recipes
        return _emit(args, "recipe", *bench_recipes.run(progress=say), "compass-eol bench recipe")
    if args.what == "charts":
        from benchmarks import charts
        return _emit(args, "charts", *charts.run(progress=say), "compass-eol bench charts")
    if args.what == "large":
        from benchmarks import large
        return _emit(args, "large", *large.run(progress=say), "compass-eol bench large")
    if args.what == "soak":
        from benchmarks import soak
        cycles = args.cycles or 200
        md, ok = soak.run(args.recipe or recipes / "quick.toml", cycles, scale, args.seed, progress=say)
        return _emit(args, "soak", md, ok, f"compass-eol bench soak --cycles {cycles} --seed {args.seed}")
    if args.what == "fixture":
        from benchmarks import streaming
        fx_scale = args.time_scale or 20.0
        md, ok = streaming.run(args.fixture_seconds, fx_scale, progress=say)
        return _emit(args, "fixture", md, ok, f"compass-eol bench fixture --fixture-seconds {args.fixture_seconds:g} "
                     f"--time-scale {fx_scale:g}")
    if args.what == "load":
        from benchmarks import load
        n = args.cycles or 5            # demos and --loop units; the four-slot cycles are 3 at the default
        return _emit(args, "load", *load.run(progress=say, demos=n, loop_units=n, cycles=max(1, (3 * n) // 5)),
                     "compass-eol bench load" + (f" --cycles {n}" if args.cycles else ""))
    return _emit(args, "fit", *bench.fit_speed(args.repeats), "compass-eol bench fit")


def cmd_sim(args) -> int:
    import dataclasses
    import signal
    import time

    from fixture.errors import DeviceIOError
    from fixture.sim.faults import parse_fault
    from fixture.sim.fixture import SimulatedFixture
    from fixture.sim.process import can_for

    from .config import load_station

    st = load_station(args.station)
    if st.sim is None:
        raise UsageError(f"{args.station}: has no [sim] table: it describes a real station")
    over = {k: v for k, v in (("time_scale", args.time_scale), ("unit_kind", args.unit_kind),
                              ("unit_seed", args.unit_seed), ("seed", args.seed), ("serial", args.serial)) if v is not None}
    if args.fault:
        over["faults"] = st.sim.faults + tuple(parse_fault(f) for f in args.fault)
    sim = dataclasses.replace(st.sim, **can_for(st.fixture), **over)
    fx = SimulatedFixture(st.fixture, sim)
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    ep = fx.start()
    try:
        fx.write_endpoints(args.endpoints)
        print(json.dumps(ep, indent=1))
        units = (", ".join(f"slot {s.number} " + (f"{s.unit.serial} ({s.unit.kind})" if s.present else "empty")
                           for s in fx.slots) if len(fx.slots) > 1 else f"unit {sim.unit_kind} #{sim.unit_seed}")
        print(f"compass-eol sim: endpoints in {args.endpoints}; {units}, "
              f"time scale {sim.time_scale:g}; {_can_offer(sim)}; Ctrl-C stops", file=sys.stderr, flush=True)
        end = time.monotonic() + args.duration if args.duration else None
        said = fx.endpoints.get("clock")
        while end is None or time.monotonic() < end:
            time.sleep(0.2)
            if fx.endpoints.get("clock") != said:       # the clock slipped: the endpoints file says so too
                said = fx.endpoints["clock"]
                fx.write_endpoints(args.endpoints)
            if fx.errors:
                raise DeviceIOError("simulated fixture", f"physics tick failed: {fx.errors[0]!r}")
    except KeyboardInterrupt:
        pass
    finally:
        fx.stop()
        Path(args.endpoints).unlink(missing_ok=True)
    return EXIT_OK


def _can_offer(sim) -> str:
    if sim.can_channel is None:
        return "no CAN bus (a virtual bus exists inside one process only: use udp_multicast in the config)"
    return f"CAN on {sim.can_interface} {sim.can_channel}"


def _station_and_fixture(args):
    """Station config, recipe, and the fixture to run on: given endpoints, or a simulator it starts."""
    import dataclasses

    from recipes.recipe import load_recipe

    from .config import load_station
    from .preflight import check

    st = load_station(args.station)
    recipe = load_recipe(args.recipe)
    check(recipe, st)                   # before anything is started, connected or moved
    if args.data_dir:
        st = dataclasses.replace(st, data_dir=args.data_dir)
    return (st, recipe, *_fixture_of(st, args))


def _fixture_of(st, args):
    """(fixture config, time scale, simulator or None): a running simulator's endpoints, the station's own
    simulator started in its own process ([sim] table), or the real devices the config names."""

    from fixture.sim.endpoints import load_endpoints, with_endpoints

    scale = getattr(args, "time_scale", None)
    if scale is not None and not 0 < scale <= MAX_TIME_SCALE:
        raise UsageError(f"--time-scale {scale:g} is outside (0, {MAX_TIME_SCALE:g}]: the simulator's clock "
                         "runs at most that many times the wall clock")
    if getattr(args, "endpoints", None):
        ep = load_endpoints(args.endpoints)
        return with_endpoints(st.fixture, ep), float(ep["time_scale"]), None
    if st.sim is None:
        return st.fixture, 1.0, None
    from fixture.sim.process import for_station
    over = {k: v for k, v in (("time_scale", getattr(args, "time_scale", None)),
                              ("unit_kind", getattr(args, "unit_kind", None)),
                              ("unit_seed", getattr(args, "unit_seed", None))) if v is not None}
    sim = for_station(st.fixture, st.sim, **over)    # in its own process, as a real fixture is
    ep = sim.start()
    return with_endpoints(st.fixture, ep), sim.sim.time_scale, sim


#: The fastest simulator clock a command takes (the benches run at 15-20x; the streams' blocks and the
#: drives' watchdogs are sized for that).
MAX_TIME_SCALE = 100.0


def cmd_doctor(args) -> int:
    """Is the station ready: one line per line, device, store and clock (stations/doctor.py)."""
    from .config import load_station
    from .doctor import as_json, diagnose

    st = load_station(args.station)
    fixture, scale, sim = _fixture_of(st, args)
    try:
        checks = diagnose(st, fixture, scale)
    finally:
        if sim is not None:
            sim.stop()
    if args.json:
        print(json.dumps(as_json(checks), indent=1))
    else:
        for c in checks:
            print(c.line())
    bad = [c for c in checks if not c.ok]
    print(f"compass-eol doctor: {'ready' if not bad else f'NOT READY: {len(bad)} of {len(checks)} checks failed'}",
          file=sys.stderr)
    return EXIT_OK if not bad else EXIT_DEVICE


from .run_cli import cmd_run  # noqa: E402  (the operator's command: stations/run_cli.py)


def cmd_demo(args) -> int:
    """One full cycle of the main job on the simulated station: the operator's view."""
    root = Path(__file__).resolve().parents[1]
    args.station = args.station or root / "stations" / "sim.toml"
    args.recipe = args.recipe or root / "recipes" / "five_pose.toml"
    print(f"compass-eol demo: simulated fixture ({args.station}), recipe {args.recipe}, one simulated compass; "
          "calibration, write-back and verification.", flush=True)
    for k in ("serial", "endpoints", "time_scale", "unit_kind", "unit_seed", "operator"):
        setattr(args, k, getattr(args, k, None))
    args.loop, args.demo = False, True
    code = cmd_run(args)
    print(f"operator panel (a shift of units from the browser): compass-eol panel --station "
          f"{os.path.relpath(args.station)} --recipe {os.path.relpath(args.recipe)}, then open "
          "http://127.0.0.1:8080/", flush=True)
    return code


def _f(x) -> str:
    return "-" if x is None else f"{x:.3f}"


class _VersionAction(argparse.Action):
    """--version, looked up only when asked (importlib.metadata costs every other command ~10 ms)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, **kw):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        from .version import software_version
        parser.exit(message=f"compass-eol {software_version()}\n")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="compass-eol", description="End-of-line electronic compass calibration.",
                                 epilog="Exit status: 0 success (run: PASS), 1 FAIL or a benchmark missed, 2 bad "
                                 "input or usage, 3 a device or store failed (run: ERROR), 4 run ABORTED, "
                                 "130 interrupted.")
    ap.add_argument("--version", action=_VersionAction, help="show the installed version and exit")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("fit", help="fit calibration parameters to a dataset")
    p.add_argument("dataset", type=Path)
    p.add_argument("--method", required=True, choices=("dynamic", "multiposition", "ellipsoid"))
    p.add_argument("-o", "--output", required=True, type=Path, help="parameters JSON to write")
    p.add_argument("--p", type=int, default=2, help="dynamic model: past raw samples a_0..a_p (default 2)")
    p.add_argument("--q", type=int, default=1, help="dynamic model: past outputs b_1..b_q (default 1)")
    p.add_argument("--max-spectral-radius", type=float, default=0.95, help="stability limit (default 0.95)")
    p.add_argument("--no-validate", action="store_true", help="skip leave-one-pose-out validation")
    _field_args(p)
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser("evaluate", help="heading accuracy of parameters on a dataset")
    p.add_argument("dataset", type=Path)
    p.add_argument("--params", required=True, type=Path)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("simulate", help="write a simulated five-pose calibration dataset")
    p.add_argument("-o", "--output", required=True, type=Path)
    p.add_argument("--unit", default="good", choices=("good", "strong_hard_iron", "slow_sensor", "noisy", "dead_axis"))
    p.add_argument("--unit-seed", type=int, default=1)
    p.add_argument("--seed", type=int, default=0, help="run seed: start headings and noise")
    p.add_argument("--turn-rate", type=float, default=30.0, help="deg/s")
    p.add_argument("--static-points", type=int, default=8)
    p.add_argument("--dwell", type=float, default=2.0, help="s")
    p.add_argument("--sample-rate", type=float, default=100.0, help="Hz")
    p.add_argument("--field-intensity", type=float, metavar="UT")
    p.add_argument("--field-inclination", type=float, metavar="DEG")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("bench", help="benchmarks (figures for docs/benchmarks.md)")
    p.add_argument("what", choices=("accuracy", "fit", "fixture", "station", "recipe", "results", "soak", "large",
                                    "charts", "load"))
    p.add_argument("--update", type=Path, metavar="FILE", help="replace this benchmark's section in FILE")
    p.add_argument("--repeats", type=int, default=7, help="fit: runs to take the median of")
    p.add_argument("--fixture-seconds", type=float, default=600.0, help="fixture: fixture time per rate (s)")
    p.add_argument("--time-scale", type=float, default=None,
                   help="fixture, station, soak: simulator clock speed-up (default 20 for fixture; 15 for station "
                   "and soak)")
    p.add_argument("--recipe", type=Path,
                   help="station, soak: recipe (default recipes/five_pose.toml; soak recipes/quick.toml)")
    p.add_argument("--no-real-time", action="store_true", help="station: skip the real-time cycle (about 5 min)")
    p.add_argument("--units", type=int, default=10, help="station: units in a row at the fast clock (default 10)")
    p.add_argument("--cycles", type=int, default=None,
                   help="soak: cycles through run --loop (default 200); load: demos and --loop units (default 5; "
                   "the four-slot cycles are 3/5 of it)")
    p.add_argument("--seed", type=int, default=1, help="soak: seed of the fault drawn for each cycle")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("sim", help="run the simulated fixture of a station config until Ctrl-C")
    p.add_argument("--station", required=True, type=Path, help="station config with a [sim] table")
    p.add_argument("--endpoints", type=Path, default=Path("sim-endpoints.json"),
                   help="where to write the ports opened (default sim-endpoints.json)")
    p.add_argument("--time-scale", type=float, help="fixture seconds per wall second")
    p.add_argument("--unit-kind", choices=("good", "strong_hard_iron", "slow_sensor", "noisy", "dead_axis"))
    p.add_argument("--unit-seed", type=int)
    p.add_argument("--seed", type=int, help="noise and start positions")
    p.add_argument("--serial", help="serial number the unit reports")
    p.add_argument("--fault", action="append", metavar="SPEC",
                   help="inject a fault, kind[:target][:value][@time] (see docs/protocols.md); repeatable")
    p.add_argument("--duration", type=float, help="stop after this many wall seconds")
    _log_args(p)
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser("run", help="calibrate and verify units on a station (the operator's command)",
                       epilog="Exit status: 0 PASS, 1 FAIL, 2 bad input or usage (a recipe the station cannot run, "
                       "a malformed serial, the wrong unit), 3 ERROR (the station), 4 ABORTED (operator or "
                       "e-stop), 130 interrupted at a prompt; --loop and a multi-slot cycle: the worst verdict "
                       "of its units (ERROR > ABORTED > wrong unit > FAIL > PASS).")
    p.add_argument("--station", required=True, type=Path, help="station config (stations/sim.toml: simulated)")
    p.add_argument("--recipe", required=True, type=Path, help="recipe file, e.g. recipes/five_pose.toml")
    p.add_argument("--serial", help="serial number of the unit (default: read from the unit)")
    p.add_argument("--slot", action="append", metavar="N[=SERIAL]",
                   help="multi-slot station: slot N holds a unit (its serial scanned, or read from the unit); "
                   "repeat for each unit present (default: every slot)")
    p.add_argument("--loop", action="store_true",
                   help="unit after unit, asking for each serial number, until q or end of input; prints the tally")
    p.add_argument("--endpoints", type=Path, help="a running `compass-eol sim`'s endpoints file")
    p.add_argument("--data-dir", type=Path, help="override the station's data directory")
    p.add_argument("--time-scale", type=float, help="simulated station: fixture clock speed-up")
    p.add_argument("--unit-kind", choices=("good", "strong_hard_iron", "slow_sensor", "noisy", "dead_axis"),
                   help="simulated station: kind of unit")
    p.add_argument("--unit-seed", type=int, help="simulated station: which unit of that kind")
    p.add_argument("--operator", default=os.environ.get("COMPASS_EOL_OPERATOR", ""),
                   help="operator id for the record (default $COMPASS_EOL_OPERATOR)")
    m = p.add_mutually_exclusive_group()
    m.add_argument("--golden", action="store_true",
                   help="a golden-unit check (--serial of one of the station's golden.units): no write-back; "
                   "GOLDEN-PASS/GOLDEN-FAIL against its baseline (exit 0/1); never in yield")
    m.add_argument("--engineering", action="store_true",
                   help="run a recipe the station does not accept in production: marked ENGINEERING, never in yield")
    p.add_argument("--repeat", type=int, default=1, metavar="N",
                   help="run each unit N times in a row, the unit left on the fixture (gauge studies)")
    _log_args(p)
    p.set_defaults(func=cmd_run)

    from . import results_cli
    results_cli.add_parser(sub)

    from panel import cli as panel_cli
    panel_cli.add_parser(sub)
    panel_cli.add_screenshots_parser(sub)

    p = sub.add_parser("doctor", help="is the station ready: every line, drive, reference, compass slot, store "
                       "and the clock, one line each (bring-up, and after a fault); exit 0 ready, 3 not")
    p.add_argument("--station", required=True, type=Path, help="station config (a [sim] table: its simulator)")
    p.add_argument("--endpoints", type=Path, help="a running `compass-eol sim`'s endpoints file")
    p.add_argument("--json", action="store_true", help="the checks as JSON on stdout")
    _log_args(p)
    p.set_defaults(func=cmd_doctor)

    p = sub.add_parser("demo", help="one full station cycle on the simulated fixture (what `make demo` runs)")
    p.add_argument("--station", type=Path, help="default: stations/sim.toml")
    p.add_argument("--recipe", type=Path, help="default: recipes/five_pose.toml")
    p.add_argument("--data-dir", type=Path, help="default: the station's (data/)")
    p.add_argument("--unit-kind", choices=("good", "strong_hard_iron", "slow_sensor", "noisy", "dead_axis"))
    p.set_defaults(func=cmd_demo)
    return ap


def _log_args(p) -> None:
    from .logs import add_arguments
    add_arguments(p)


def _loaded(*names: tuple[str, str]) -> tuple[type, ...]:
    """The exception classes (module, name) of the modules that were imported: one never imported
    cannot have raised its error, and importing the store, the fixture and asyncio only to name their
    errors would cost every command (an offline fit above all) about 60 ms."""
    return tuple(getattr(sys.modules[m], n) for m, n in names if m in sys.modules)


def _exit_status(e: Exception) -> int | None:
    """The exit status for an error that reached the top, its one line printed; None: not ours."""
    if isinstance(e, _loaded(("stations.offloop", "OffLoopTimeout"), ("fixture.errors", "FixtureError"))):
        # a device or store that did not answer (an OffLoopTimeout is a TimeoutError, so an OSError)
        print(f"compass-eol: device error: {e}", file=sys.stderr)
        return EXIT_DEVICE
    if isinstance(e, BrokenPipeError):  # `... | head`: the reader has what it wanted; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    if isinstance(e, (ValueError, OSError)):
        # CalibrationError, UsageError and MissingStoreError are ValueErrors; their messages name the culprit.
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        if isinstance(e, OSError) and e.filename and str(e.filename) not in msg:
            msg = f"{e.filename}: {msg}"
        print(f"compass-eol: error: {msg}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if isinstance(e, _loaded(("results.store", "StoreError"))):   # the store is there but cannot be used
        print(f"compass-eol: error: {e}", file=sys.stderr)
        return EXIT_DEVICE
    return None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if hasattr(args, "log_level"):
        from .logs import setup
        setup(args.log_level, args.log_file)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("compass-eol: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:
        code = _exit_status(e)
        if code is None:
            raise
        return code


if __name__ == "__main__":
    sys.exit(main())
