"""``compass-eol run`` on a multi-slot station: the units present, one cycle for all, a verdict line each.

The operator names the slots holding a unit with ``--slot N`` (the serial
read from the unit) or ``--slot N=SERIAL`` (scanned, checked against the
unit); without ``--slot`` every slot holds one. With ``--loop`` the station
asks for each slot's serial before every cycle (Enter: read it from the
unit, ``-``: the slot is empty). Each unit passes its own gates; a refused
unit is left out of the cycle and said so. The exit status is the worst of
the cycle's slots, as a loop's is of its units (ERROR > ABORTED > wrong unit
> FAIL > PASS).
"""

from __future__ import annotations

from .exits import EXIT_BAD_INPUT, EXIT_INTERRUPTED

#: Worst last; "WRONG UNIT" is a slot whose unit was not the one scanned (nothing stored).
SEVERITY = ("PASS", "GOLDEN-PASS", "FAIL", "GOLDEN-FAIL", "WRONG UNIT", "ABORTED", "ERROR")


class SlotArgError(ValueError):
    """--slot or --serial given wrong for this station."""


def parse_slots(args, st) -> dict[int, str | None]:
    """The slots holding a unit this cycle, from --slot N[=SERIAL] (all slots without it)."""
    n = len(st.fixture.slots)
    if args.serial is not None:
        raise SlotArgError(f"--serial: {st.path} has {n} slots: name each unit with --slot N=SERIAL")
    if not args.slot:
        return {sl.number: None for sl in st.fixture.slots}
    out: dict[int, str | None] = {}
    for text in args.slot:
        num, eq, serial = text.partition("=")
        if not num.strip().isdigit() or not 1 <= int(num) <= n:
            raise SlotArgError(f"--slot {text!r}: expected N or N=SERIAL with N from 1 to {n}")
        if int(num) in out:
            raise SlotArgError(f"--slot {text!r}: slot {int(num)} is named twice")
        out[int(num)] = st.check_serial(serial.strip(), f"--slot {num}") if eq else None
    if st.fixture.sync_slot not in out:
        raise SlotArgError(_no_sync(st))
    return out


def _no_sync(st) -> str:
    return (f"slot {st.fixture.sync_slot} holds no unit: its unit's SYNC OUT clocks the reference "
            f"(station.sync_slot in {st.path}); put a unit there")


def ask_slots(st) -> dict[int, str | None]:
    """Each slot's serial from the operator before a cycle; raises EOFError to end the loop."""
    out: dict[int, str | None] = {}
    from .names import BadNameError
    for sl in st.fixture.slots:
        while True:
            text = input(f"slot {sl.number}: scan its serial (Enter: read it from the unit, -: empty, "
                         "q: quit): ").strip()
            if text in ("q", "quit"):
                raise EOFError
            if text == "-":
                break
            try:
                out[sl.number] = st.check_serial(text, f"slot {sl.number} serial") if text else None
                break
            except BadNameError as e:
                print(f"compass-eol: {e}; scan again", flush=True)
    return out


def run_slots(args, st, recipe, station) -> int:
    """Cycle after cycle (one without --loop); the exit status of the worst slot of all."""
    from collections import Counter
    tally: Counter = Counter()
    first = True
    try:
        while True:
            if args.loop and not (first and args.slot):
                try:
                    units = ask_slots(st)
                except EOFError:
                    break
            else:
                units = parse_slots(args, st)
            first = False
            _cycle(args, st, recipe, station, units, tally)
            if not args.loop:
                break
    except KeyboardInterrupt:
        if not args.loop:
            raise
        _tally(tally)
        return EXIT_INTERRUPTED
    if args.loop:
        _tally(tally)
    from .run_cli import VERDICT_EXIT
    worst = max(tally, key=SEVERITY.index, default="PASS")
    return EXIT_BAD_INPUT if worst == "WRONG UNIT" else VERDICT_EXIT[worst]


def _cycle(args, st, recipe, station, units: dict, tally) -> None:
    """One cycle: each unit's gates, the operator's steps, the run, a verdict per slot."""
    import asyncio

    from . import run_cli as R
    gates, mode = {}, None
    for num, serial in list(units.items()):
        try:
            gates[num] = R._before_unit(st, recipe, serial, args)
            mode = gates[num].mode
        except R._Refused as e:
            print(f"slot {num}: {e}", flush=True)
            tally["ERROR" if e.code == 3 else "WRONG UNIT"] += 1
            del units[num]
    sync = st.fixture.sync_slot
    if units and sync not in units:
        print(f"compass-eol: {_no_sync(st)}", flush=True)
        tally["WRONG UNIT"] += 1
        return
    if not units:
        return
    R._confirm_prompts(recipe, not getattr(args, "demo", False))
    warnings = sorted({w for g in gates.values() for w in g.warnings})
    approved = next((g.approved_by for g in gates.values() if g.approved_by), "")
    results = asyncio.run(station.run_slots(units, mode, approved, warnings))
    for r in results:
        if r.result is None:
            print(f"slot {r.slot}: wrong unit: {r.wrong_unit}; nothing stored", flush=True)
            tally["WRONG UNIT"] += 1
            continue
        R._print_verdict(r.result, args, st)
        R._after_unit(st, r.result)
        tally[r.result.record.verdict] += 1
    _tally_cycle(results)


def _tally_cycle(results) -> None:
    shown = [f"slot {r.slot} {r.result.record.serial}: {r.result.record.verdict}" if r.result else
             f"slot {r.slot}: WRONG UNIT" for r in results]
    print("cycle: " + "; ".join(shown), flush=True)


def _tally(tally) -> None:
    n = sum(tally.values())
    print(f"{n} unit(s): " + ", ".join(f"{v} {tally.get(v, 0)}" for v in SEVERITY
                                     if not v.startswith("GOLDEN") or v in tally), flush=True)
