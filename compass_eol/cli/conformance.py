"""``compass-eol conformance``: a compass plugin against the contract the station relies on (operations/conformance.py).

``--sim`` runs it against the plugin's simulated twin, on the shipped simulated fixture, and puts the twin
through the lost replies and the power cycle a real unit cannot be told to have; ``--station FILE`` against
the real unit of that config's compass (or ``--slot N``'s).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import sys

from .common import EXIT_ABORTED, EXIT_DEVICE, EXIT_FAIL, EXIT_OK, UsageError, log_args, named, time_scale


class _TwinHooks:
    """The kit's hooks into a twin in this process's simulated fixture, each run on the simulator's loop."""

    def __init__(self, sim):
        self.sim = sim
        self.steps = tuple(sim.firmware.steps)

    def lose_next_reply(self, step: str) -> None:
        self.sim.call(self.sim.firmware.lose_next_reply, step)

    def lose_power_in_next_commit(self) -> None:
        self.sim.call(self.sim.firmware.lose_power_in_next_commit)


def _compass(st, slot: int | None):
    if slot is None:
        return st.fixture.compass
    slots = st.fixture.all_slots
    if not 1 <= slot <= len(slots):
        raise UsageError(f"--slot {slot}: {st.path} has {len(slots)} slot(s)")
    return slots[slot - 1].compass


@contextlib.contextmanager
def _sim_unit(args):
    """The compass of the shipped one-unit station, spoken to by the plugin named, on its twin in this process."""
    from compass_eol.common.shipped import resolve
    from compass_eol.sim.endpoints import with_endpoints
    from compass_eol.sim.faults import parse_fault
    from compass_eol.sim.fixture import SimulatedFixture, check_twins
    from compass_eol.stations.config import load_station

    st = load_station(resolve("sim", "compass_eol.stations"))
    compass = dataclasses.replace(st.fixture.compass, protocol=args.compass)
    fixture = dataclasses.replace(st.fixture, compass=compass, slots=())
    check_twins(fixture)
    sim_cfg = dataclasses.replace(st.sim, time_scale=1.0 if args.time_scale is None else args.time_scale,
                                  faults=tuple(parse_fault(f) for f in args.fault or ()))
    with SimulatedFixture(fixture, sim_cfg) as sim:
        yield with_endpoints(fixture, sim.endpoints).compass, st.compass_rates_hz, sim_cfg.time_scale, _TwinHooks(sim)


@contextlib.contextmanager
def _bench_unit(args):
    from compass_eol.stations.config import load_station
    st = load_station(args.station)
    if args.fault or args.time_scale is not None:
        raise UsageError(f"{'--fault' if args.fault else '--time-scale'}: a real unit cannot be given a fault or "
                         "another clock; use --sim")
    compass = dataclasses.replace(_compass(st, args.slot), protocol=args.compass)
    port = compass.serial.port if compass.serial is not None else ""
    if st.sim is not None and port in ("sim", "0"):
        raise UsageError(f"{args.station}: a simulated station (its compass port is {port!r}): use --sim for the "
                         "plugin's twin, or a config with the unit's real port")
    yield compass, st.compass_rates_hz, 1.0, None


def _check_flags(args) -> None:
    if args.sim and args.slot is not None:
        raise UsageError("--slot: with --sim the kit runs on the one-unit simulated fixture; --slot is for --station")
    if args.time_scale is not None:
        from compass_eol.stations.compose import check_time_scale
        try:
            check_time_scale(args.time_scale)
        except ValueError as e:
            raise UsageError(f"--time-scale {e}") from None


def cmd_conformance(args) -> int:
    from compass_eol.fixture import plugins
    from compass_eol.fixture.compass.can import CanBuses
    from compass_eol.operations import conformance

    _check_flags(args)
    plugins.find("compass", args.compass)          # not installed, or broken: one line, exit 2
    unit = _sim_unit(args) if args.sim else _bench_unit(args)
    stop = args.stop
    with unit as (compass, rates, scale, twin):
        driver = plugins.open_compass(compass, "compass", CanBuses())
        driver.open()
        try:
            say = (lambda c: None) if args.json else (lambda c: print(c.line(), flush=True))
            bench = conformance.Bench(driver, rates, scale, twin, plugins.find("compass", args.compass).holds,
                                      stopped=lambda: stop.reason if stop is not None else "")
            checks = conformance.run(bench, say)
        finally:
            driver.close()
    if args.json:
        print(json.dumps([{"check": c.name, "outcome": c.outcome.value, "detail": c.detail} for c in checks],
                         indent=1))
    return _verdict(args.compass, checks, bench, stop)


def _verdict(name: str, checks, bench, stop) -> int:
    """The verdict line on stderr and the exit status: 4 stopped, 3 a unit that did not answer, 1 a check failed."""
    from compass_eol.operations.conformance import Outcome
    failed = [c for c in checks if c.outcome is Outcome.FAIL]
    skipped = sum(c.outcome is Outcome.SKIP for c in checks)
    if stop is not None and stop.requested:
        said, status = f"stopped ({stop.reason}) after {len(checks) - skipped} check(s); its own block put back" + (
            "" if checks[-1].outcome is Outcome.PASS else ": FAILED, see above"), EXIT_ABORTED
    elif bench.unreachable:
        said, status = "the unit did not answer: nothing was checked", EXIT_DEVICE
    elif failed:
        said, status = f"{len(failed)} of {len(checks)} checks failed", EXIT_FAIL
    else:
        said = f"conforms ({len(checks) - skipped} checks passed" + (f", {skipped} not asked" if skipped else "") + ")"
        status = EXIT_OK
    print(f"compass-eol conformance: {name}: {said}", file=sys.stderr)
    return status


def add_parser(sub) -> None:
    p = sub.add_parser("conformance", help="run the compass plugin contract (docs/plugins.md) against a plugin's "
                       "simulated twin or a real unit: one line a check, exit 0 if it conforms, 1 if not")
    p.add_argument("--compass", type=named, required=True, help="the compass plugin, by its entry point's name")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--sim", action="store_true", help="its simulated twin, with the lost replies and power "
                       "cycle only a twin can be given")
    where.add_argument("--station", type=named, help="a station config whose compass (or --slot's) is the unit on "
                       "the bench: its port, transport and rates")
    p.add_argument("--slot", type=int, help="with --station: the slot whose unit is asked (default: the compass)")
    p.add_argument("--time-scale", type=time_scale, help="with --sim: the simulated fixture's clock (default 1)")
    p.add_argument("--fault", action="append", metavar="SPEC", help="with --sim: a fault of the twin, "
                   "kind[:target][:value][@time] (docs/protocols.md); repeatable")
    p.add_argument("--json", action="store_true", help="the checks as JSON on stdout")
    log_args(p)
    p.set_defaults(func=cmd_conformance, takes_stop=True)
