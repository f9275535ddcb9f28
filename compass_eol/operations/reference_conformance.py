"""``compass-eol conformance --reference``: does a reference plugin keep the contract the station relies on?

The station pairs the reference with the compass by the SyncIn count alone (streams/aligned.py), so the kit
checks that count as a station uses it: the compass (the shipped unit on the simulated fixture, or the sync
slot's unit of a station on the bench) streams, its SYNC OUT drives the reference's SYNC IN, and every edge
must give one sample with the next count, from 1; every second edge when asked; from 1 again after the sync
is configured again. Also its identity and output rate, and, on the simulated fixture (its stage level), an
attitude that is level. Each check is one line; a failed one exits 1.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from compass_eol.fixture.errors import DeviceNotAvailableError, DeviceTimeoutError

from .conformance import Broken, Check, Outcome, check_one

#: Fixture seconds the compass streams for each SyncIn check, and the rate.
STREAM_S, RATE_HZ = 2.0, 100
#: Degrees off level a reference on the level simulated stage may report.
LEVEL_DEG = 1.0


@dataclass
class RefBench:
    reference: object
    compass: object
    time_scale: float = 1.0
    #: The stage is known to be level (the simulated fixture at rest).
    level: bool = False
    stopped: Callable[[], str] = lambda: ""
    unreachable: bool = False


def identity(bench: RefBench) -> str:
    try:
        who = bench.reference.identify()
    except (DeviceTimeoutError, DeviceNotAvailableError):
        bench.unreachable = True
        raise
    empty = [k for k in ("model", "serial", "firmware") if not str(who.get(k, "")).strip()]
    if empty:
        raise Broken(f"the reference reports no {' and no '.join(empty)}")
    return f"{who['model']} serial {who['serial']} firmware {who['firmware']}"


def rate(bench: RefBench) -> str:
    hz = bench.reference.output_rate_hz()
    if not hz > 0:
        raise Broken(f"an output rate of {hz!r} Hz")
    return f"output {hz:g} Hz"


def _synced(bench: RefBench, every: int) -> tuple[int, list]:
    """Configure the sync, stream the compass, stop: (compass samples streamed, reference samples)."""
    ref, comp = bench.reference, bench.compass
    ref.configure_sync(None, every)
    comp.start_stream(RATE_HZ)
    n = 0
    try:
        import time
        end = time.monotonic() + max(STREAM_S / bench.time_scale, 1.0)
        while time.monotonic() < end:
            n += len(comp.read_samples(0.05))
    finally:
        comp.stop_stream()
    n += sum(len(comp.read_samples(0.1)) for _ in range(3))       # what was on its way
    got = ref.read_samples(0.3)
    while True:
        more = ref.read_samples(0.2)
        if not more:
            return n, got
        got += more


def sync(bench: RefBench, every: int = 1) -> str:
    n, got = _synced(bench, every)
    counts = [s.sync_count for s in got]
    if not got or any(c is None for c in counts):
        raise Broken(f"{len(got)} samples for {n} SYNC OUT edges, {sum(c is None for c in counts)} without a count")
    want = list(range(every, every * len(counts) + 1, every))
    if counts != want:
        first = next((i for i, (c, w) in enumerate(zip(counts, want, strict=False)) if c != w), len(counts))
        raise Broken(f"counts {counts[max(first - 1, 0):first + 2]} where {want[max(first - 1, 0):first + 2]} "
                     f"were due (sample {first + 1} of {len(counts)})")
    if abs(len(counts) - n // every) > 1:
        raise Broken(f"{len(counts)} samples for {n} SYNC OUT edges, every {every}")
    return f"{len(counts)} samples counted {counts[0]}..{counts[-1]} for {n} edges" + (f", every {every}"
                                                                                         if every > 1 else "")


def level(bench: RefBench) -> str:
    _, got = _synced(bench, 1)
    if not got:
        raise Broken("no sample to read the attitude from")
    worst = max(max(abs(s.pitch), abs(s.roll)) for s in got)
    if worst > LEVEL_DEG:
        raise Broken(f"pitch or roll {worst:.2f} deg on the level stage (at most {LEVEL_DEG:g})")
    return f"pitch and roll within {worst:.2f} deg of level over {len(got)} samples"


def run(bench: RefBench, say: Callable[[Check], None] = lambda c: None) -> list[Check]:
    """Every check in turn, each said as it is done; a stop request ends the kit between checks."""
    out: list[Check] = []
    steps = [("identity", lambda: identity(bench)), ("output rate", lambda: rate(bench)),
             ("SyncIn count, every edge", lambda: sync(bench)),
             ("SyncIn count, every second edge", lambda: sync(bench, 2)),
             ("SyncIn count from 1 again", lambda: sync(bench))]
    if bench.level:
        steps.append(("attitude on the level stage", lambda: level(bench)))
    for name, fn in steps:
        if bench.stopped():
            out.append(Check("the rest", Outcome.SKIP, f"not asked: {bench.stopped()}"))
            say(out[-1])
            break
        out.append(check_one(name, fn))
        say(out[-1])
        if name == "identity" and out[-1].outcome is Outcome.FAIL:
            out.append(Check("the rest", Outcome.SKIP, "not asked: the reference did not say who it is"))
            say(out[-1])
            break
    return out

