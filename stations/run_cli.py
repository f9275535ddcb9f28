"""``compass-eol run``: unit after unit on a station, each behind its gates (docs/stations.md, docs/quality.md).

Before a unit: the serial checked, the production gates (quality/gates.py:
recipe approval, golden check due, drift block, attempts), the line's
before_start hook, the recipe's operator steps. Then the run, its verdict
printed, and after it the line's after_verdict hook and any drift warning.
"""

from __future__ import annotations

import os
import sys

from .exits import EXIT_ABORTED, EXIT_BAD_INPUT, EXIT_DEVICE, EXIT_FAIL, EXIT_INTERRUPTED, EXIT_OK

VERDICT_EXIT = {"PASS": EXIT_OK, "FAIL": EXIT_FAIL, "ERROR": EXIT_DEVICE, "ABORTED": EXIT_ABORTED,
                "GOLDEN-PASS": EXIT_OK, "GOLDEN-FAIL": EXIT_FAIL}
#: Which verdict is worst when a loop ends (its exit status): a station problem outranks an abort.
SEVERITY = ("PASS", "GOLDEN-PASS", "FAIL", "GOLDEN-FAIL", "ABORTED", "ERROR")
PROMPT = "waiting for the next unit: scan or type its serial (empty: read it from the unit, q: quit): "


def _ask_serial(st) -> str | None:
    """The next serial from the operator; None: read it from the unit. Raises EOFError to end the loop."""
    from .names import BadNameError
    while True:
        text = input(PROMPT).strip()
        if text in ("q", "quit"):
            raise EOFError
        if not text:
            return None
        try:
            return st.check_serial(text, "serial entered")
        except BadNameError as e:
            print(f"compass-eol: {e}; scan again", flush=True)


def _confirm_prompts(recipe, wait: bool = True) -> None:
    """The recipe's operator steps before motion: confirmed with Enter at a terminal, printed otherwise
    (and by the demo, whose simulated fixture needs no hands)."""
    interactive = wait and sys.stdin.isatty()
    for i, p in enumerate(recipe.prompts):
        line = f"step {i + 1} of {len(recipe.prompts)}: {p.text}"
        if interactive:
            input(line + " [Enter when done] ")
        else:
            print(line, flush=True)


class _Refused(Exception):
    """A unit that may not run (gate, route, hook): one line printed; a loop asks for the next."""

    def __init__(self, message: str, code: int):
        super().__init__(message)
        self.code = code


def _mode(args) -> str:
    return "golden" if getattr(args, "golden", False) else ("engineering" if getattr(args, "engineering", False)
                                                             else "production")


def _before_unit(st, recipe, serial: str | None, args):
    """The gates and the before_start hook (blocking; nothing is connected or moved yet)."""
    from quality import gates, hooks
    try:
        gate = gates.check(st, recipe, serial, _mode(args))
    except gates.GateRefused as e:
        raise _Refused(f"compass-eol: refused: {e}", EXIT_BAD_INPUT) from None
    for w in gate.warnings:
        print(f"compass-eol: warning: {w}", flush=True)
    try:
        gates.before_start(st, recipe, serial, gate.mode, args.operator)
    except hooks.HookRefused as e:
        raise _Refused(f"compass-eol: {e}", EXIT_BAD_INPUT) from None
    except hooks.HookDown as e:
        raise _Refused(f"compass-eol: ERROR before motion: {e}", EXIT_DEVICE) from None
    return gate


def _after_unit(st, res) -> None:
    """The after_verdict hook and the drift charts, after the record is written (a failure is a warning)."""
    from quality.gates import after_run
    if res.run_dir is None:
        return                          # no unit answered: no unit run, nothing to chart or report
    for w in after_run(st, res.record, res.run_dir):
        print(f"compass-eol: warning: {w}", flush=True)


def _serials(args, st):
    """The serials to run, one after another (None: read from the unit); --repeat runs each N times."""
    first = True
    while True:
        if args.loop and not (first and args.serial):
            try:
                serial = _ask_serial(st)
            except EOFError:
                return
        else:
            serial = args.serial
        first = False
        for _ in range(max(1, getattr(args, "repeat", 1) or 1)):
            yield serial
        if not args.loop:
            return


def cmd_run(args) -> int:
    import asyncio
    import signal
    from collections import Counter

    from .config import load_station
    from .controller import Station, WrongUnit
    from .names import check_operator
    from .progress import Progress
    from .run_slots_cli import SlotArgError, parse_slots, run_slots

    multi = load_station(args.station).fixture.multi
    if args.serial is not None and not multi:
        load_station(args.station).check_serial(args.serial, "--serial")
    if getattr(args, "slot", None) and not multi:
        raise SlotArgError(f"--slot: {args.station} is a one-unit station: give --serial")
    check_operator(args.operator)
    if multi:
        parse_slots(args, load_station(args.station))      # before anything is started
    from .cli import _station_and_fixture
    st, recipe, fixture, scale, sim = _station_and_fixture(args)
    if not _fixture_answers(fixture):       # before any prompt, any motion, anything stored
        if sim is not None:
            sim.stop()
        return EXIT_DEVICE
    if multi:
        station = Station(st, recipe, fixture, scale, Progress(sys.stderr), operator=args.operator)
        station.fixture_slipped = sim.slipped_s if sim is not None else None
        try:
            return run_slots(args, st, recipe, station)
        finally:
            station.close()
            if sim is not None:
                sim.stop()
    tally: Counter = Counter()
    if args.loop:                       # at the prompt (the station idle and safe) these end the loop with its tally
        for sig in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, _interrupt)
    try:
        station = Station(st, recipe, fixture, scale, Progress(sys.stderr), operator=args.operator)
        station.fixture_slipped = sim.slipped_s if sim is not None else None
        for serial in _serials(args, st):
            try:
                gate = _before_unit(st, recipe, serial, args)
            except _Refused as e:
                print(e, flush=True)
                if not args.loop:
                    return e.code
                continue
            _confirm_prompts(recipe, not getattr(args, "demo", False))
            try:
                res = asyncio.run(station.run(serial, gate.mode, gate.approved_by, gate.warnings))
            except WrongUnit as e:
                print(f"compass-eol: wrong unit: {e}; nothing stored", flush=True)
                if not args.loop:
                    return EXIT_BAD_INPUT
                continue
            _print_verdict(res, args, st)
            _after_unit(st, res)
            tally[res.record.verdict] += 1
    except KeyboardInterrupt:
        if not args.loop:
            raise
        _print_tally(tally)
        return EXIT_INTERRUPTED
    finally:
        if sim is not None:
            sim.stop()
    if args.loop:
        _print_tally(tally)
    worst = max(tally, key=SEVERITY.index, default="PASS")
    return VERDICT_EXIT[worst]


def _fixture_answers(fixture) -> bool:
    """Every line, port and bus of the station opens: else one line per device on stderr, and False
    (nothing is stored: no unit was identified, and the station event is this output)."""
    from fixture.probe import reachable
    bad = [c for c in reachable(fixture) if not c.ok]
    for c in bad:
        print(f"compass-eol: device error: {c.device}: {c.detail}", file=sys.stderr)
    if bad:
        print(f"compass-eol: the station cannot start: {len(bad)} device(s) not ready "
              "(`compass-eol doctor --station FILE` checks each one)", file=sys.stderr)
    return not bad


def _interrupt(signum, _frame):
    raise KeyboardInterrupt


def _print_tally(tally) -> None:
    n = sum(tally.values())
    shown = [v for v in SEVERITY if not v.startswith("GOLDEN") or v in tally]
    print(f"{n} unit(s): " + ", ".join(f"{v} {tally.get(v, 0)}" for v in shown), flush=True)


def _print_verdict(res, args, st) -> None:

    r = res.record
    mark = " ENGINEERING" if r.mode == "engineering" else ""
    print(f"{r.serial or '(unidentified)'}: {r.verdict}{mark}" + (f" ({r.phase}: {r.reason})" if r.phase else
                                                                  f" ({r.reason})" if r.reason else ""))
    for name, f in r.golden.items():
        v = "missing" if f["value"] is None else f"{f['value']:.4g}"
        d = "" if f["drift"] is None else f"drift {f['drift']:+.3g}"
        print(f"  {name:<26} {v:>9} baseline {f['expected']:g} +-{f['tolerance']:g}  {d:<16} {f['outcome']}")
    for m in r.measurements:
        if m["outcome"]:
            v = "missing" if m["value"] is None else f"{m['value']:.3f}"
            print(f"  {m['name']:<26} {v:>9} {m['units']:<4} limit {m['limit']:<16} {m['outcome']}")
    for p in r.safe_state_problems:
        print(f"  SAFE STATE: {p}")
    for p in res.problems:
        print(f"  warning: {p}")
    if res.run_dir is None:
        print("nothing stored: no unit answered, so there is no unit run (the station's log has this event)",
              flush=True)
        return
    print(f"report: {res.report}" if res.report else f"record: {res.run_dir / 'record.json'}")
    hint = (f"  (compass-eol results --station {os.path.relpath(args.station)} show {r.serial})"
            if r.serial else "")
    print(_stored_line(res, st) + hint, flush=True)


def _stored_line(res, st) -> str:
    """Only the stores that took the run; a line database that did not has it spooled for later."""
    from results.secrets import display_url
    local = str(st.store_path) if str(st.store_path) in res.stored else None
    line = st.line_store if st.line_store and st.line_store in res.stored else None
    parts = [p for p in (local, line and display_url(line)) if p]
    text = "stored: " + " and ".join(parts) if parts else "NOT STORED: the record is on disk; the store will take it " \
                                                               "at the next start"
    if st.line_store and not line and local:
        text += "; spooled for the line database (compass-eol results sync)"
    return text


