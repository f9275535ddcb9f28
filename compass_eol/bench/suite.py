"""``compass-eol bench suite``: how long the test suite's lanes take, beside a busy host.

Run in a checkout (its Makefile and tests/): each lane is its own make target (``make check``, ``make
test``), run ``repeats`` times in a row with ``busy_per_core`` CPU-bound busy loops per core beside it
(started and killed by the bench, as ``bench load`` does), each timed on the wall clock and its pytest
summary line kept. The targets are issue 35's: ``make check`` under 3 min, ``make test`` under 10 min, on
2 cores beside one busy loop per core, every run green.
"""

from __future__ import annotations

import os
import re
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from compass_eol.common.errors import InputError

from .load import busy_host

#: Each lane's make target and its wall-time target (s).
LANES = {"check": 180.0, "test": 600.0}

#: pytest's last line: "12 passed, 1 skipped in 3.21s" (with -q, xdist or not).
SUMMARY = re.compile(r"^=*\s*(?P<counts>\d+ \w+(?:, \d+ \w+)*) in [0-9.]+s")


@dataclass(frozen=True)
class LaneRun:
    lane: str
    wall_s: float
    status: int
    summary: str
    load: float

    @property
    def green(self) -> bool:
        return self.status == 0 and "failed" not in self.summary and "error" not in self.summary


def checkout(folder: Path) -> Path:
    """The checkout to run in: its Makefile and tests/ must be there (the suite is not in the wheel)."""
    if not (folder / "Makefile").is_file() or not (folder / "tests").is_dir():
        raise InputError(f"{folder}: not a compass-eol checkout (bench suite runs its Makefile and tests/)")
    return folder


def run_lane(folder: Path, lane: str, progress) -> LaneRun:
    """One ``make LANE``, timed; its output kept only for the summary line (pytest's own stays quiet)."""
    t0 = time.monotonic()
    p = subprocess.run(["make", "-s", lane], cwd=folder, capture_output=True, text=True)
    wall = time.monotonic() - t0
    lines = [m.group("counts") for line in p.stdout.splitlines() if (m := SUMMARY.match(line.strip()))]
    run = LaneRun(lane, wall, p.returncode, lines[-1] if lines else "no summary line", os.getloadavg()[0])
    progress(f"  make {lane}: {wall:.0f} s, {run.summary}, exit {p.returncode}")
    for line in p.stdout.splitlines():          # what failed, on stderr with the progress
        if line.startswith(("FAILED ", "ERROR ")):
            progress(f"    {line}")
    return run


def run(folder: Path, lanes: tuple[str, ...], repeats: int, busy_per_core: int, progress) -> tuple[str, bool]:
    """Every lane ``repeats`` times beside the busy loops; markdown and whether every target was met."""
    runs: list[LaneRun] = []
    with busy_host(busy_per_core) as n:
        progress(f"bench suite: {n} busy loops beside the suite")
        for lane in lanes:
            runs += [run_lane(folder, lane, progress) for _ in range(repeats)]
    rows = ["| lane | run | wall | target | pytest | load average |", "|---|---|---|---|---|---|"]
    for i, r in enumerate(runs):
        target = f"under {LANES[r.lane] / 60:.0f} min"
        rows.append(f"| make {r.lane} | {i % repeats + 1} | {r.wall_s / 60:.1f} min | {target} | {r.summary} "
                    f"| {r.load:.1f} |")
    ok = all(r.green and r.wall_s < LANES[r.lane] for r in runs)
    head = (f"Host: {os.cpu_count()} cores, {n} CPU-bound busy loops beside the suite ({busy_per_core} per core); "
            f"each lane {repeats} times in a row.\n\n")
    return head + "\n".join(rows) + ("\n\nEvery run green and under its target." if ok else
                                     "\n\nA run failed or missed its target."), ok

