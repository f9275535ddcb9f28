"""``compass-eol sim``: a station config's simulated fixture, in this process, until Ctrl-C."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .common import (EXIT_OK, SEED_MAX, UNIT_KINDS, UsageError, apart, log_args, named, output, positive, seed,
                     sim_options, time_scale)


def cmd_sim(args) -> int:
    import signal
    import time

    from compass_eol.common.fileio import InputError, check_output, remove_written
    from compass_eol.common.stop import SIGNALS
    from compass_eol.fixture.errors import DeviceIOError
    from compass_eol.sim.fixture import SimulatedFixture

    sim_options(args)                   # the flags' ranges, before anything starts
    from compass_eol.common.shipped import resolve
    apart([("--endpoints", args.endpoints), ("--log-file", args.log_file)],
          [("--station", resolve(args.station, "compass_eol.stations"), "the station config this command reads")])
    try:
        check_output(args.endpoints, "endpoints file")     # never a device, FIFO or folder: it is replaced
    except InputError as e:
        raise UsageError(f"--endpoints {e}") from None
    st, sim = _sim_config(args)
    fx = SimulatedFixture(st.fixture, sim)
    for s in SIGNALS:                   # SIGTERM and SIGHUP (the terminal closed) stop it as Ctrl-C does: cleaned up
        if s != signal.SIGINT:
            signal.signal(s, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    ep = fx.start()
    written = None
    try:
        written = fx.write_endpoints(args.endpoints)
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
                written = fx.write_endpoints(args.endpoints)
            if fx.errors:
                raise DeviceIOError("simulated fixture", f"physics tick failed: {fx.errors[0]!r}")
    except KeyboardInterrupt:
        pass
    finally:
        fx.stop()
        remove_written(args.endpoints, written)        # only while it is still the file written here
    return EXIT_OK


def _sim_config(args):
    """The station config and its [sim] table with the command line's overrides."""
    import dataclasses

    from compass_eol.sim.faults import parse_fault
    from compass_eol.sim.process import can_for
    from compass_eol.stations.config import load_station
    st = load_station(args.station)
    if st.sim is None:
        raise UsageError(f"{args.station}: has no [sim] table: it describes a real station")
    over = {k: v for k, v in (("time_scale", args.time_scale), ("unit_kind", args.unit_kind),
                              ("unit_seed", args.unit_seed), ("seed", args.seed), ("serial", args.serial))
            if v is not None}
    if args.fault:
        over["faults"] = st.sim.faults + tuple(parse_fault(f) for f in args.fault)
    return st, dataclasses.replace(st.sim, **can_for(st.fixture), **over)


def _can_offer(sim) -> str:
    if sim.can_channel is None:
        return "no CAN bus (a virtual bus exists inside one process only: use udp_multicast in the config)"
    return f"CAN on {sim.can_interface} {sim.can_channel}"


def add_parser(sub) -> None:
    p = sub.add_parser("sim", help="run the simulated fixture of a station config until Ctrl-C")
    p.add_argument(
        "--station", type=named, required=True,
        help="station config with a [sim] table: a shipped name (sim, sim4) or a path"
    )
    p.add_argument("--endpoints", type=output, default=Path("sim-endpoints.json"),
                   help="where to write the ports opened (default sim-endpoints.json)")
    p.add_argument("--time-scale", type=time_scale, help="fixture seconds per wall second")
    p.add_argument("--unit-kind", choices=UNIT_KINDS)
    p.add_argument("--unit-seed", type=seed, help=f"which unit of that kind (0 to {SEED_MAX})")
    p.add_argument("--seed", type=seed, help=f"noise and start positions (0 to {SEED_MAX})")
    p.add_argument("--serial", help="serial number the unit reports")
    p.add_argument("--fault", action="append", metavar="SPEC",
                   help="inject a fault, kind[:target][:value][@time] (see docs/protocols.md); repeatable")
    p.add_argument("--duration", type=positive(366 * 86400.0),
                   help="stop after this many wall seconds (more than 0, at most a year)")
    log_args(p)
    p.set_defaults(func=cmd_sim)
