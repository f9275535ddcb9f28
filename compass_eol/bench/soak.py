"""compass-eol bench soak: a shift of units through `run --loop`, one seeded fault per cycle.

The station is the real `compass-eol run --loop` process, fed an empty line per
unit (the serial is read from the unit), as an operator with a scanner would.
This process hosts the simulated fixture (stations/sim.toml at the fast clock):
before each cycle it puts the next unit in (its own serial, factory block) and
has a technician clear whatever the last fault left; during the cycle it
injects that cycle's fault when the station's progress reaches the fault's
phase. One cycle in three is clean. After each cycle it checks what a line
would: the verdict is one the fault allows, the axes are stopped (and level
unless an e-stop holds them), the unit holds one whole block, old or new, and
the record says which. At the end: the station process's memory, descriptors
and threads, every run stored once and none INCOMPLETE.
"""

from __future__ import annotations

import dataclasses
import os
import queue
import re
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from compass_eol.fixture.protocol import eol_commands
from compass_eol.sim.faults import FaultSpec
from compass_eol.sim.fixture import SimulatedFixture
from compass_eol.stations.config import load_station

from .streaming import STATION

CAL = r"\] calibration: pose 1/"
#: Font files matplotlib holds open in its bounded font cache: counted apart from the descriptors judged.
FONT_SUFFIXES = (".ttf", ".otf", ".afm")
WRITE = r"\] write-back$"


@dataclasses.dataclass(frozen=True)
class FaultPlan:
    """A fault, the progress line that triggers it, and the verdicts it may end in."""

    spec: FaultSpec | None
    trigger: str
    allowed: frozenset[str]

    @property
    def name(self) -> str:
        if self.spec is None:
            return "(clean)"
        return self.spec.kind + (f":{self.spec.target}" if self.spec.target else "")


def _plan(kind, target=None, value=None, trigger=CAL, allowed=("ERROR",)) -> FaultPlan:
    return FaultPlan(FaultSpec(kind, target, value), trigger, frozenset(allowed))


#: Every fault kind, where it bites, and what the station may make of it. A fault the station is built
#: to ride out (a late drive inside its timeout, a noisy line, a slow flash write) may PASS; the rest never.
PLANS = (
    _plan("no_response", "pitch"), _plan("exception", "roll", 4.0), _plan("alarm", "azimuth", 0x30),
    _plan("stuck", "roll"), _plan("latency", "pitch", 300.0, allowed=("PASS", "ERROR")),
    _plan("estop", allowed=("ABORTED",)),
    _plan("corrupt", "reference", 0.01, allowed=("PASS", "ERROR")),
    _plan("drop", "compass", 0.01, allowed=("PASS", "ERROR")),
    _plan("disconnect", "reference"), _plan("replug", "compass", 0.5), _plan("dropout", "reference", 2.0),
    _plan("sync_jump", "reference", 500.0),
    _plan("reset_during_write", "compass", trigger=WRITE), _plan("bad_crc", "compass", trigger=WRITE),
    _plan("readback_mismatch", "compass", trigger=WRITE), _plan("power_loss_commit", "compass", trigger=WRITE),
    _plan("slow_commit", "compass", 1.0, trigger=WRITE, allowed=("PASS",)),
)
CLEAN = FaultPlan(None, "", frozenset({"PASS"}))


@dataclasses.dataclass
class Cycle:
    index: int
    plan: FaultPlan
    verdict: str
    wall_s: float
    injected: bool
    safe: bool
    block: str                 # "old" | "new" | "HALF"
    record_agrees: bool
    reason: str = ""

    @property
    def right(self) -> bool:
        return self.verdict in self.plan.allowed and (self.injected or self.plan.spec is None
                                                      or self.verdict == "PASS")


@dataclasses.dataclass
class ProcStats:
    rss_mb: float
    fds: int
    threads: int
    #: What each descriptor is (readlink), to name a leak.
    targets: tuple[str, ...] = ()

    @classmethod
    def of(cls, pid: int) -> ProcStats:
        status = Path(f"/proc/{pid}/status").read_text()
        rss = int(re.search(r"VmRSS:\s+(\d+)", status).group(1)) / 1024
        threads = int(re.search(r"Threads:\s+(\d+)", status).group(1))
        targets = []
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                targets.append(re.sub(r"\d+", "N", os.readlink(f"/proc/{pid}/fd/{fd}")))
            except OSError:
                pass
        return cls(rss, len(targets), threads, tuple(sorted(targets)))


class StationProcess:
    """`compass-eol run --loop` with its output read line by line on threads (never blocking on a pipe)."""

    def __init__(self, recipe: Path, ep: Path, data_dir: Path):
        cmd = [sys.executable, "-m", "compass_eol", "run", "--station", str(STATION), "--recipe", str(recipe),
               "--endpoints", str(ep), "--data-dir", str(data_dir), "--loop"]
        self.p = subprocess.Popen(cmd, stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
        self.lines: queue.Queue[tuple[str, str]] = queue.Queue()
        for name, stream in (("out", self.p.stdout), ("err", self.p.stderr)):
            threading.Thread(target=self._pump, args=(name, stream), daemon=True).start()

    def _pump(self, name, stream):
        for line in stream:
            self.lines.put((name, line.rstrip("\n")))
        self.lines.put((name, None))

    def next_unit(self) -> None:
        self.p.stdin.write("\n")
        self.p.stdin.flush()

    def quit(self, timeout_s: float = 60.0) -> int:
        self.p.stdin.write("q\n")
        self.p.stdin.flush()
        return self.p.wait(timeout_s)


def _run_cycle(sim: SimulatedFixture, station: StationProcess, plan: FaultPlan, timeout_s: float):
    """One unit: returns verdict, wall seconds, whether the fault was injected, the run dir."""
    t0 = time.monotonic()
    station.next_unit()
    verdict, injected, run_dir = None, False, None
    while True:
        try:
            name, line = station.lines.get(timeout=max(timeout_s - (time.monotonic() - t0), 0.1))
        except queue.Empty:
            raise RuntimeError(f"no verdict within {timeout_s:.0f} s: the cycle is stuck") from None
        if line is None:
            raise RuntimeError(f"the station process ended (exit {station.p.wait()})")
        if name == "err" and plan.spec is not None and not injected and re.search(plan.trigger, line):
            sim.inject(plan.spec)
            injected = True
        if name == "out":
            m = re.search(r"(?:SIM\d{6}|\(unidentified\)): (PASS|FAIL|ERROR|ABORTED)\b", line)
            if m and verdict is None:
                verdict, wall = m.group(1), time.monotonic() - t0
            m = re.match(r"(?:report|record): (.+)$", line)
            if m:
                run_dir = Path(m.group(1)).parent
            if line.startswith("stored: "):
                return verdict, wall, injected, run_dir


def _reason(run_dir: Path | None) -> str:
    import json
    try:
        rec = json.loads((run_dir / "record.json").read_text())
    except (OSError, ValueError, TypeError):
        return ""
    return f"{rec.get('phase') or ''}: {rec.get('reason') or ''}".strip(": ")


def _unit_state(sim: SimulatedFixture, run_dir: Path | None) -> tuple[bool, str, bool]:
    """Axes safe, the block the unit holds (old/new/HALF), and whether the record says the same."""
    import json
    now = sim.clock.now()
    moving = any(d.kin.moving(now) for d in sim.drives.values())
    estopped = any(d.estop_active for d in sim.drives.values())
    level = all(abs(float(sim.drives[a].kin.state(now)[0])) < 0.05 for a in ("pitch", "roll"))
    fw = sim.firmware
    try:
        eol_commands.ParamBlock.decode(fw.active)
        eol_commands.ParamBlock.decode(fw.nv)
        block = "new" if fw.nv_source == eol_commands.SOURCE_COMMITTED else "old"
    except ValueError:
        block = "HALF"
    agrees = False
    if run_dir is not None and (run_dir / "record.json").exists():
        rec = json.loads((run_dir / "record.json").read_text())
        held = (rec.get("params") or {}).get("held") or {}
        agrees = (held.get("source") == "committed") == (block == "new") if held else block == "old"
    return (not moving and (level or estopped)), block, agrees


def _stored(db: Path) -> dict[str, int]:
    with sqlite3.connect(db) as con:
        return dict(con.execute("SELECT verdict, count(*) FROM runs GROUP BY verdict").fetchall())


#: Memory is flat when it grows less than this over a window of cycles (warm_window).
FLAT_PCT = 1.0


def warm_window(cycles: int) -> int:
    """Cycles a flat stretch must last: a tenth of the run, at least 10."""
    return max(10, cycles // 10)


def warm_up(rss_mb: list[float]) -> int | None:
    """The cycle after which the station's memory was measured flat: from there on, the median of every
    window of warm_window cycles is within FLAT_PCT of the window's before it (caches that fill and stop, a
    heap that settles; the medians pass over the noise of one collection; a leak, which grows at the same
    rate for ever, is never flat). At least a quarter of the run must follow it, to judge. None: the
    memory never flattened (a leak, or a run too short to tell)."""
    n, w = len(rss_mb), warm_window(len(rss_mb))
    medians = [statistics.median(rss_mb[i:i + w]) for i in range(max(n - w + 1, 0))]
    flat = [100 * (medians[i + w] - medians[i]) / medians[i] < FLAT_PCT for i in range(len(medians) - w)]
    warm = None
    for i in range(len(flat) - 1, -1, -1):     # the start of the last unbroken flat stretch
        if not flat[i]:
            break
        warm = i + 1
    return warm if warm is not None and n - warm >= n // 4 else None


def soak(recipe: Path, cycles: int, time_scale: float, seed: int, progress=print,
         plans: list[FaultPlan] | None = None):
    """``plans``: the fault of each cycle (default: drawn with ``seed``, one cycle in three clean)."""
    rng = np.random.default_rng(seed)
    if plans is None:
        plans = [CLEAN if rng.random() < 1 / 3 else PLANS[int(rng.integers(len(PLANS)))] for _ in range(cycles)]
    cycles = len(plans)
    st = load_station(STATION)
    out, stats = [], {}
    with tempfile.TemporaryDirectory(prefix="compass-eol-soak-") as d:
        sim = SimulatedFixture(st.fixture, dataclasses.replace(st.sim, time_scale=time_scale, seed=seed))
        sim.start()
        ep = Path(d) / "endpoints.json"
        sim.write_endpoints(ep)
        station = StationProcess(recipe, ep, Path(d) / "data")
        try:
            time.sleep(2.0)
            stats["start"] = ProcStats.of(station.p.pid)
            after: list[ProcStats] = []         # the station process after each cycle: the warm-up is measured
            for i, plan in enumerate(plans):
                sim.service()
                sim.place_unit(1000 + i)
                verdict, wall, injected, run_dir = _run_cycle(sim, station, plan, 300.0)
                safe, block, agrees = _unit_state(sim, run_dir)
                out.append(Cycle(i + 1, plan, verdict, wall, injected, safe, block, agrees, _reason(run_dir)))
                now = ProcStats.of(station.p.pid)
                after.append(now)
                if (i + 1) % max(cycles // 8, 1) == 0:
                    stats.setdefault("along", []).append((i + 1, now.rss_mb, now.fds))
                progress(f"  cycle {i + 1}/{cycles}: {plan.name}: {verdict} in {wall:.1f} s"
                         + ("" if out[-1].right and safe and block != "HALF" else f"  <-- CHECK ({out[-1].reason})"))
            stats["end"] = ProcStats.of(station.p.pid)
            warm = warm_up([a.rss_mb for a in after])
            stats["warm_cycle"] = warm
            if warm is not None:
                stats["warm"] = after[warm - 1]
            rc = station.quit()
        finally:
            if station.p.poll() is None:
                station.p.kill()
            sim.stop()
        stored = _stored(Path(d) / "data" / "results.sqlite")
        spooled = len(list((Path(d) / "data").rglob(".unstored/*")))
    return out, stats, stored, spooled, rc, sim.errors


def run(recipe: Path, cycles: int = 200, time_scale: float = 15.0, seed: int = 1, progress=print,
        plans: list[FaultPlan] | None = None):
    out, stats, stored, spooled, rc, sim_errors = soak(recipe, cycles, time_scale, seed, progress, plans)
    return report(recipe, out, stats, stored, spooled, rc, sim_errors, time_scale, seed)


def _kind_table(out: list[Cycle]) -> list[str]:
    by = defaultdict(list)
    for c in out:
        by[c.plan.name].append(c)
    lines = ["| fault | cycles | verdicts | allowed | time to end (median, max) | axes safe after | unit holds | "
             "wrong verdicts |", "|---|---|---|---|---|---|---|---|"]
    for name in sorted(by, key=lambda n: (n != "(clean)", n)):
        cs = by[name]
        v = defaultdict(int)
        for c in cs:
            v[c.verdict] += 1
        held = defaultdict(int)
        for c in cs:
            held[c.block] += 1
        walls = [c.wall_s for c in cs]
        lines.append(f"| {name} | {len(cs)} | {', '.join(f'{k} {n}' for k, n in sorted(v.items()))} | "
                     f"{'/'.join(sorted(cs[0].plan.allowed))} | {statistics.median(walls):.1f} s, {max(walls):.1f} s | "
                     f"{sum(c.safe for c in cs)}/{len(cs)} | "
                     f"{', '.join(f'{k} {n}' for k, n in sorted(held.items()))} | {sum(not c.right for c in cs)} |")
    return lines


def _not_fonts(targets: tuple[str, ...]) -> int:
    return sum(not t.endswith(FONT_SUFFIXES) for t in targets)


def _added(before: tuple[str, ...], after: tuple[str, ...]) -> list[str]:
    from collections import Counter
    extra = Counter(after) - Counter(before)
    return [f"{n} x {t}" for t, n in sorted(extra.items())]


def report(recipe, out, stats, stored, spooled, rc, sim_errors, time_scale, seed) -> tuple[str, bool]:
    n = len(out)
    clean = [c.wall_s for c in out if c.plan.spec is None and c.verdict == "PASS"]
    slow_limit = 2 * statistics.median(clean) if clean else float("inf")
    slow = [c for c in out if c.wall_s > slow_limit]
    wrong = [c for c in out if not c.right]
    unsafe = [c for c in out if not c.safe]
    half = [c for c in out if c.block == "HALF"]
    disagree = [c for c in out if not c.record_agrees]
    s0, sw, s1 = stats["start"], stats.get("warm", stats["start"]), stats["end"]
    warm = stats.get("warm_cycle")
    judged = n >= 2 * warm_window(n)       # a shorter run cannot tell a warm-up from a leak
    growth = 100 * (s1.rss_mb - sw.rss_mb) / sw.rss_mb
    n_stored = sum(stored.values())
    lines = [f"{n} cycles of `{Path(recipe).name}` through one `compass-eol run --loop` process against one "
             f"simulated fixture at the {time_scale:g}x clock, seed {seed}: a random fault per cycle, one cycle in "
             "three clean; a technician clears the fixture and the next unit (new serial, factory block) goes in "
             "between cycles.", ""]
    lines += _kind_table(out)
    warm_text = (f"after warm-up (cycle {warm})" if warm is not None else "warm-up NEVER measured flat")
    lines += ["", f"The warm-up ended at cycle {warm}: from there on the median of the station's memory over any "
              f"{warm_window(n)} cycles grew less than {FLAT_PCT:g} % from the {warm_window(n)} before; memory, "
              "descriptors and threads are judged from it to the end."
              if warm is not None else f"The warm-up never ended: the median of the station's memory over "
              f"{warm_window(n)} cycles kept growing {FLAT_PCT:g} % or more up to the last quarter of the run"
              + ("." if judged else f" (too few cycles to tell: memory is judged from {2 * warm_window(n)} on)."),
              "", f"| station process | start | {warm_text} | end |", "|---|---|---|---|",
              f"| resident memory | {s0.rss_mb:.1f} MB | {sw.rss_mb:.1f} MB | {s1.rss_mb:.1f} MB |",
              f"| open file descriptors | {s0.fds} | {sw.fds} | {s1.fds} |",
              f"| threads | {s0.threads} | {sw.threads} | {s1.threads} |", "",
              "Along the run (cycle: resident memory, descriptors): "
              + ", ".join(f"{k}: {v:.0f} MB, {f}" for k, v, f in stats.get("along", [])) + ".", "",
              "Descriptors opened after warm-up and still open at the end: "
              + (", ".join(_added(sw.targets, s1.targets)) or "none") + ".", "",
              f"Runs stored: {n_stored} for {n} cycles ({', '.join(f'{k} {v}' for k, v in sorted(stored.items()))}); "
              f"INCOMPLETE {stored.get('INCOMPLETE', 0)}; left in the spool {spooled}. "
              f"Cycles longer than twice the median clean cycle ({slow_limit:.1f} s): {len(slow)}"
              + (f" ({', '.join(str(c.index) for c in slow)})" if slow else "") + ". "
              f"Wrong verdicts: {len(wrong)}; axes not safe after: {len(unsafe)}; half a block: {len(half)}; "
              f"record and unit disagree: {len(disagree)}; the loop's exit status {rc}; simulator errors "
              f"{len(sim_errors)}."]
    if wrong:
        lines += ["", "Wrong verdicts: " + "; ".join(f"cycle {c.index} ({c.plan.name}) {c.verdict}: {c.reason}"
                                                    for c in wrong) + "."]
    # Descriptors: matplotlib opens its font files lazily and holds them in a bounded cache (open at one
    # moment, closed at the next): those are told apart by name; every other descriptor must stay flat.
    fds_flat = _not_fonts(s1.targets) <= _not_fonts(sw.targets)
    ok = (not wrong and not unsafe and not half and not disagree and not slow and not sim_errors
          and n_stored == n and not stored.get("INCOMPLETE") and not spooled
          and (not judged or (warm is not None and abs(growth) <= 10.0 and s1.threads <= sw.threads)) and fds_flat)
    lines += ["", f"Requirements: no wrong verdict, safe axes and a whole block after every cycle, one stored run "
              f"per cycle and none INCOMPLETE, no cycle over twice the clean median, a warm-up measured flat and "
              f"memory within 10 % after it ({growth:+.1f} %), descriptors other than matplotlib's cached font "
              "files flat "
              f"({_not_fonts(sw.targets)} after warm-up, {_not_fonts(s1.targets)} at the end), threads flat"
              + ("" if judged else " (judged with memory: the station's thread pools grow to their working size "
                 "in the first cycles)") + f": {'met' if ok else 'NOT met'}."]
    return "\n".join(lines), ok
