"""compass-eol bench large: `compass-eol fit` of a 2,000,000-row dataset, its time and peak memory.

A five-pose dataset with 36 static points of 110 s each at 100 Hz (about 5.5
hours of logging, 212 MB of CSV) is simulated, then read alone and fitted by
`compass-eol fit` (leave-one-pose-out included), each in its own process, so
the peak resident memory is that process's own (wait4's ru_maxrss).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: Peak resident memory the fit must stay under, bytes.
LIMIT_BYTES = 10 ** 9


def _measured(cmd: list[str]) -> tuple[float, int, str]:
    """Wall seconds, peak resident bytes and output of one child process."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out = p.stdout.read()
    _, status, usage = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode:
        raise RuntimeError(f"{' '.join(cmd[:4])} ... exited {p.returncode}: {out.strip()[-400:]}")
    return time.perf_counter() - t0, usage.ru_maxrss * 1024, out.strip()


def run(progress=print) -> tuple[str, bool]:
    cli = [sys.executable, "-m", "compass_eol"]
    with tempfile.TemporaryDirectory(prefix="compass-eol-large-") as d:
        csv = Path(d) / "large.csv"
        progress("  simulating the dataset (about 20 s)")
        _measured(cli + ["simulate", "-o", str(csv), "--static-points", "36", "--dwell", "110"])
        rows = sum(1 for _ in csv.open()) - 1
        size = csv.stat().st_size
        progress(f"  {rows} rows, {size / 1e6:.0f} MB: reading")
        read_s, read_peak, _ = _measured([sys.executable, "-c", "from compass_eol.calibration.dataset import "
                                          f"read_csv; read_csv({str(csv)!r})"])
        progress("  fitting (a few minutes)")
        fit_s, fit_peak, out = _measured(cli + ["fit", "--method", "dynamic", str(csv), "-o",
                                                str(Path(d) / "p.json")])
    ok = fit_peak < LIMIT_BYTES
    lines = [
        f"`compass-eol fit --method dynamic` of a simulated five-pose dataset of {rows:,} rows "
        f"({size / 1e6:.0f} MB of CSV, {rows / 100 / 3600:.1f} h at 100 Hz), each step in its own process:",
        "",
        "| step | wall time | peak resident memory |",
        "|---|---|---|",
        f"| read and validate the CSV | {read_s:.1f} s | {read_peak / 1e6:.0f} MB |",
        f"| fit, baselines' checks and leave-one-pose-out (5 refits) | {fit_s:.1f} s | {fit_peak / 1e6:.0f} MB |",
        "",
        f"The fit says: `{out.splitlines()[-1].replace(str(Path(d) / 'p.json'), 'p.json')}`",
        "",
        f"Requirement: peak under {LIMIT_BYTES / 1e9:g} GB ({fit_peak / 1e6:.0f} MB): {'met' if ok else 'NOT met'}.",
    ]
    return "\n".join(lines), ok
