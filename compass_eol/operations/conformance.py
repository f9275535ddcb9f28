"""``compass-eol conformance``: does a compass plugin keep the contract the station relies on (docs/plugins.md)?

Run against the plugin's simulated twin (``--sim``) or a real unit on the bench, the kit asks what a
station asks, in the order a station asks it: who the unit is; its stream at every rate the station may ask
for, counted on the unit's own sample counter (no gap, no sample lost, the rate it was asked for, silence
after STOP); its parameter block read whole with the identity it reports; a block written, read back and
committed, then the unit's own block put back. Against a twin, which can be told to misbehave, also: a
reply lost at each step of that path and the station's way of asking again after it (a read is asked again;
a write that lost its reply is started over once the unit answers; a COMMIT whose reply was lost is waited
for and then asked what the unit holds), and a power cycle in the middle of a COMMIT, after which the unit
must hold its old block whole and take a new one. Each check is one line; any failed check exits 1.

The unit is left holding the block it held when the kit began (written back and committed at the end).
"""

from __future__ import annotations

import dataclasses
import enum
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Protocol

from compass_eol.fixture.contract import CompassDriver, missing
from compass_eol.fixture.errors import DeviceNotAvailableError, DeviceTimeoutError, FixtureError

#: Fixture seconds each rate is streamed for.
STREAM_S = 2.0
#: A rate measured within this share of the one asked for keeps the contract (the host's clock, not the unit's,
#: measures it: a busy host's reader stamps a block late by some milliseconds).
RATE_TOLERANCE = 0.10
#: Wall seconds each rate is timed over at the least: at a fast simulated clock 2 s of fixture time are a tenth
#: of a second, and a busy host's reader stamps a block late by tens of milliseconds.
MIN_WINDOW_S = 1.5
#: Wall seconds a stopped stream must stay silent, after what was on its way has come.
SILENCE_S = 0.3
#: Fixture seconds the kit waits for a unit to finish a COMMIT whose reply was lost.
COMMIT_WAIT_S = 10.0


class Outcome(enum.Enum):
    PASS = "PASS"
    FAIL = "FAIL"
    #: Not asked: it needs the twin (a real unit cannot be told to lose a reply), or an earlier check failed.
    SKIP = "SKIP"


@dataclass(frozen=True)
class Check:
    name: str
    outcome: Outcome
    detail: str

    def line(self) -> str:
        return f"{self.outcome.value} {self.name}: {self.detail}"


class TwinHooks(Protocol):
    """What the kit may ask of a plugin's simulated twin (each call made safely on the simulator's own loop)."""

    #: The driver steps whose reply the twin can lose (a protocol whose write is one command has no
    #: param_begin or param_data): the others are SKIP lines.
    steps: tuple[str, ...]

    def lose_next_reply(self, step: str) -> None: ...

    def lose_power_in_next_commit(self) -> None: ...


@dataclass
class Bench:
    """What the kit works with: the unit's driver (opened), the rates the station may ask, the fixture clock's
    speed, and the twin's hooks when the unit is one."""

    driver: object
    rates_hz: tuple[int, ...]
    time_scale: float = 1.0
    twin: TwinHooks | None = None
    #: What the plugin says its unit can hold (fixture.plugins.UnitHolds), checked against the block it reports.
    holds: object = None
    #: Why the kit was asked to stop ("" while it is not): asked between checks.
    stopped: Callable[[], str] = lambda: ""
    #: The unit did not answer at all (set by the identity check).
    unreachable: bool = False


def check_one(name: str, fn: Callable[[], str]) -> Check:
    """One check: PASS with what ``fn`` says, FAIL with what it raised (a device error or a broken promise)."""
    try:
        return Check(name, Outcome.PASS, fn())
    except (FixtureError, Broken) as e:
        return Check(name, Outcome.FAIL, str(e))


class Broken(Exception):
    """The unit answered, but not as the contract says."""


def identity(bench: Bench) -> str:
    try:
        ident = bench.driver.identify()
    except (DeviceTimeoutError, DeviceNotAvailableError):
        bench.unreachable = True        # no answer at all: the unit, its port or its wiring, not its plugin
        raise
    empty = [f for f in ("serial", "model", "firmware") if not str(getattr(ident, f, "")).strip()]
    if empty:
        raise Broken(f"the unit reports no {' and no '.join(empty)}")
    return f"{ident.model} serial {ident.serial} firmware {ident.firmware}"


def stream(bench: Bench, rate_hz: int) -> str:
    """The stream at ``rate_hz``: counted on the unit's counter, timed on the host between its first and last block."""
    drv = bench.driver
    gaps0, lost0 = drv.counter_gaps, drv.lost_samples
    drv.start_stream(rate_hz)
    try:
        first = drv.read_samples(1.0 + 2.0 / bench.time_scale)
        if not len(first):
            raise Broken(f"no sample within {1.0 + 2.0 / bench.time_scale:.1f} s of STREAM START at {rate_hz} Hz")
        t0, c0 = drv.last_arrival, int(first.counter[-1])
        end, c1, t1 = time.monotonic() + max(STREAM_S / bench.time_scale, MIN_WINDOW_S), c0, t0
        while time.monotonic() < end:
            got = drv.read_samples(0.05)
            if len(got):
                c1, t1 = int(got.counter[-1]), drv.last_arrival
    finally:
        drv.stop_stream()
    rate = (c1 - c0) / max(t1 - t0, 1e-9) / bench.time_scale
    gaps, lost = drv.counter_gaps - gaps0, drv.lost_samples - lost0
    if gaps or lost:
        raise Broken(f"{gaps} gap(s) in the unit's sample counter, {lost} sample(s) lost at {rate_hz} Hz")
    if abs(rate / rate_hz - 1.0) > RATE_TOLERANCE:
        raise Broken(f"{rate:.1f} samples/s of fixture time, asked {rate_hz} Hz")
    return f"{c1 - c0} samples, {rate:.1f}/s of fixture time (asked {rate_hz}), no counter gap"


def silence(bench: Bench, rate_hz: int | None = None) -> str:
    """No sample once STOP is answered (streamed at ``rate_hz``: the rate a dynamic block was fitted at)."""
    drv = bench.driver
    drv.start_stream(rate_hz or bench.rates_hz[0])
    drv.read_samples(1.0)
    drv.stop_stream()
    drv.read_samples(0.2)
    while len(drv.read_samples(0.05)):         # what was on its way when STOP went
        pass
    late = len(drv.read_samples(SILENCE_S))
    if late:
        raise Broken(f"{late} sample(s) {SILENCE_S:g} s after the stream's stop was answered")
    return f"no sample for {SILENCE_S:g} s after the stream's stop was answered"


def block_read(bench: Bench) -> str:
    info = bench.driver.param_info()
    blk = bench.driver.read_params()
    limit = getattr(bench.holds, "block_bytes", 0)
    if limit and info.length > limit:
        raise Broken(f"a block of length {info.length}, more than the {limit} bytes its plugin says the unit holds")
    return (f"length {info.length}, {_ident(bench, info.crc32)}, {info.source}, orders {blk.p} and {blk.q}; sample "
            f"rate {blk.sample_rate_hz:g} Hz")


def _ident(bench: Bench, value: int) -> str:
    """A block's identity as the unit's plugin names it: "CRC32 0x1234abcd", or "version 7"."""
    kind = getattr(bench.holds, "identity", "crc32")
    return f"CRC32 {value:#010x}" if kind == "crc32" else f"{kind} {value}"


def trial_block(held, step: int, holds=None):
    """A block the unit does not hold, of the model its plugin says it holds: its own with the hard-iron offset
    moved by a quarter microtesla a step (a change the read-back must show) and, for a dynamic model, terms of
    orders up to 2 and 1 (as far as the unit holds them), small and stable."""
    import numpy as np
    c = np.asarray(held.c, float) + [0.25 * step, 0.0, 0.0]
    model = getattr(getattr(holds, "model", None), "value", "static")
    p, q = (min(2, holds.max_p), min(1, holds.max_q)) if model == "dynamic" else (0, 0)
    if not (p or q):
        return dataclasses.replace(held, c=c)
    a0 = np.asarray(held.a[0], float)
    a = (a0 * (1.0 - 0.02 * p),) + tuple(0.01 * a0 for _ in range(p))
    return dataclasses.replace(held, a=a, b=tuple(0.1 * np.eye(3) for _ in range(q)), c=c)


def _committed(bench: Bench, crc: int, how: str) -> str:
    info = bench.driver.param_info()
    if info.crc32 != crc or info.source != "committed":
        raise Broken(f"{how}, the unit reports {info.source} with {_ident(bench, info.crc32)}, not committed "
                     f"{_ident(bench, crc)}")
    return f"{how}; it holds it committed, {_ident(bench, crc)}"


def write_commit(bench: Bench, block) -> str:
    crc = bench.driver.write_params(block)
    bench.driver.commit(crc)
    return _committed(bench, crc, "written, read back byte for byte, committed")


#: Tries of putting the unit's own block back (a lossy link must not leave it holding a trial block).
PUT_BACK_TRIES = 3


def put_back(bench: Bench, held, original) -> str:
    """The unit's own block again, tried up to PUT_BACK_TRIES times; if it cannot be, what the unit then holds."""
    for attempt in range(1, PUT_BACK_TRIES + 1):
        try:
            return _put_back_once(bench, held, original)
        except (FixtureError, Broken) as e:
            if attempt == PUT_BACK_TRIES:
                raise Broken(f"{e}; the unit now holds {_holding(bench)}, not its own block "
                             f"({original.source}, {_ident(bench, original.crc32)})") from None
    raise AssertionError("unreachable")


def _holding(bench: Bench) -> str:
    try:
        info = bench.driver.param_info()
    except FixtureError:
        return "a block it did not say (it did not answer)"
    return f"{info.source} {_ident(bench, info.crc32)}"


def _put_back_once(bench: Bench, held, original) -> str:
    """Restored from its factory copy if it held that (so it says "factory" again), else written and committed."""
    if original.source != "factory":
        return write_commit(bench, held)
    bench.driver.factory_restore()
    info = bench.driver.param_info()
    if (info.crc32, info.source) != (original.crc32, original.source):
        raise Broken(f"after FACTORY RESTORE the unit reports {info.source} {_ident(bench, info.crc32)}, not its "
                     f"factory block {_ident(bench, original.crc32)}")
    return f"restored from its factory copy: factory, {_ident(bench, info.crc32)}"


def lost_read(bench: Bench, step: str, block) -> str:
    """A read whose reply is lost is asked again, and answered."""
    bench.twin.lose_next_reply(step)
    if step == "identify":
        return "asked again: " + identity(bench)
    if step == "stream_stop":
        return "asked again: " + silence(bench, int(block.sample_rate_hz) if block.p or block.q else None)
    if step == "param_info":
        info = bench.driver.param_info()
        return f"asked again: length {info.length}, {info.source}"
    if step == "param_read":
        bench.driver.read_params()
        return "asked again: the block read whole"
    return "asked again: " + write_commit(bench, block)          # param_data: a chunk sent again at its offset


def lost_write(bench: Bench, step: str, block, again) -> str:
    """A write step whose reply is lost ends the write with an error; once the unit answers, the write is
    started over and holds."""
    bench.twin.lose_next_reply(step)
    try:
        write_commit(bench, block)
    except FixtureError:
        pass
    else:
        raise Broken(f"the write went on although the reply to {step} was lost (no reply was waited for?)")
    return "started over: " + write_commit(bench, again)


def lost_commit(bench: Bench, block) -> str:
    """A COMMIT whose reply is lost: the unit is waited for while it writes its flash, then asked what it holds."""
    drv = bench.driver
    crc = drv.write_params(block)
    bench.twin.lose_next_reply("commit")
    try:
        drv.commit(crc)
    except FixtureError:
        pass
    settled = drv.settled_info(COMMIT_WAIT_S / bench.time_scale, drv.commit_sent)
    if settled.busy:
        raise Broken(f"still writing its flash {COMMIT_WAIT_S:g} s after the COMMIT")
    return _committed(bench, crc, "waited for, then asked")


def power_cycle(bench: Bench, block, again) -> str:
    """Power lost in a COMMIT: the unit comes back holding its old block whole, and takes a new one."""
    drv = bench.driver
    before = drv.param_info()
    bench.twin.lose_power_in_next_commit()
    crc = drv.write_params(block)
    try:
        drv.commit(crc)
    except FixtureError:
        pass
    after = drv.param_info()
    if (after.crc32, after.source) != (before.crc32, before.source):
        raise Broken(f"after the power cycle the unit reports {after.source} {_ident(bench, after.crc32)}, not its "
                     f"old block ({before.source} {_ident(bench, before.crc32)})")
    drv.read_params()                   # whole, and its identity as reported
    return f"the old block whole ({before.source}, {_ident(bench, before.crc32)}); then " + write_commit(bench, again)


#: The reads whose lost reply is asked again, and the write steps whose lost reply starts the write over.
LOST_READS = ("identify", "param_info", "param_read", "param_data", "stream_stop")
LOST_WRITES = ("param_begin", "param_end")


def _twin_checks(bench: Bench, held) -> list[tuple[str, Callable[[], str]]]:
    """The checks only a twin can be put through: a reply lost at each step, a power cycle mid-commit. Each
    writes blocks of its own (trial_block's step), so no write can pass for an earlier one."""
    trial = [trial_block(held, k, bench.holds) for k in range(2, 2 + len(LOST_READS) + 2 * len(LOST_WRITES) + 3)]
    out = [(f"lost reply to {s}", partial(lost_read, bench, s, trial.pop())) for s in LOST_READS]
    out += [(f"lost reply to {s}", partial(lost_write, bench, s, trial.pop(), trial.pop())) for s in LOST_WRITES]
    out.append(("lost reply to commit", partial(lost_commit, bench, trial.pop())))
    out.append(("power cycle mid-commit", partial(power_cycle, bench, trial.pop(), trial.pop())))
    return out


class _Stopped(Exception):
    """A stop request (SIGINT, SIGTERM, SIGHUP) came: no further check is asked, the unit's block is put back."""


def run(bench: Bench, say: Callable[[Check], None] = lambda c: None) -> list[Check]:
    """Every check in the order a station asks, each said as it is done; the unit's own block put back last,
    also when a stop request ends the kit early (asked between checks, never in the middle of one)."""
    out: list[Check] = []

    def do(name: str, fn: Callable[[], str], stoppable: bool = True) -> Check:
        if stoppable and bench.stopped():
            raise _Stopped(bench.stopped())
        c = check_one(name, fn)
        out.append(c)
        say(c)
        return c
    try:
        held = _before_writing(bench, do)
    except _Stopped as e:
        return _skipped(out, say, str(e))
    if held is None:
        why = ("the unit did not answer (its port, power or wiring?)" if bench.unreachable
               else "its driver does not keep the contract" if out[-1].name == "driver contract"
               else "the unit did not say who it is" if out[-1].name == "identity"
               else "its parameter block could not be read")
        return _skipped(out, say, why)
    original = bench.driver.param_info()
    try:
        do("write, read back, commit", lambda: write_commit(bench, trial_block(held, 1, bench.holds)))
        for name, fn in _twin_checks(bench, held):
            why = _not_asked(bench, name)
            if why:
                out.append(Check(name, Outcome.SKIP, why))
                say(out[-1])
            else:
                do(name, fn)
    except _Stopped as e:
        _skipped(out, say, str(e))
    finally:
        do("its own block put back", lambda: put_back(bench, held, original), stoppable=False)
    return out


def shape(bench: Bench) -> str:
    """The driver has every member of the contract (fixture/contract.py) before any is called."""
    gone = missing(bench.driver, CompassDriver)
    if gone:
        raise Broken(f"its driver ({type(bench.driver).__name__}) has no {', '.join(gone)} (docs/plugins.md, the "
                     "compass driver's contract)")
    return f"{type(bench.driver).__module__}.{type(bench.driver).__qualname__} has every member of the contract"


def _before_writing(bench: Bench, do):
    """The driver's shape, identity, the streams and the block read: the unit's own block, or None."""
    if do("driver contract", lambda: shape(bench)).outcome is Outcome.FAIL:
        return None
    ident = do("identity", lambda: identity(bench))
    if ident.outcome is Outcome.FAIL:
        return None
    for rate in bench.rates_hz:
        do(f"stream at {rate} Hz", lambda rate=rate: stream(bench, rate))
    do("stream stop", lambda: silence(bench))
    if do("parameter block", lambda: block_read(bench)).outcome is not Outcome.PASS:
        return None
    return bench.driver.read_params()


def _not_asked(bench: Bench, check: str) -> str:
    """Why a twin-only check is not asked ("" when it is)."""
    if bench.twin is None:
        return "needs the plugin's simulated twin (--sim)"
    step = check.removeprefix("lost reply to ")
    if step != check and step not in bench.twin.steps:
        return f"the unit's protocol has no {step} step"
    return ""


def _skipped(out: list[Check], say, why: str) -> list[Check]:
    c = Check("the rest", Outcome.SKIP, f"not asked: {why}")
    out.append(c)
    say(c)
    return out
