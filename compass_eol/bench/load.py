"""``compass-eol bench load``: the station holds its timing on a busy host.

Two CPU-bound busy loops per core run beside everything here (started and killed by the bench, their
PIDs kept), as on a shared CI runner or a factory PC with antivirus and a browser. Under that load:
``compass-eol demo`` five times; a ``run --loop`` of five units on stations/sim.toml; stations/sim4.toml
with fast.toml, three cycles in process and three against a separate ``compass-eol sim`` (its CAN slots
over udp_multicast). Every unit must PASS. The whole ``compass-eol fit`` process is timed idle and loaded
side by side (targets: its CPU time loaded at most 1.5x idle, no time lost to oversubscribed BLAS threads;
its wall time at most 1.5x the fair-share floor, the wall time any one-thread process gets beside the busy
loops: 1.5x idle itself cannot hold, docs/benchmarks.md). First, idle, the simulator's own CPU per unit streaming
at each time scale (target: eight units at 15x well inside one core).
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from compass_eol.common.shipped import resolve

SIM, SIM4 = resolve("sim", "compass_eol.stations"), resolve("sim4", "compass_eol.stations")
FAST = resolve("fast", "compass_eol.recipes")
FIT_TARGET = 1.5
#: A CAN slot's dynamic heading RMSE beside the busy loops, at most this many times its idle figure: its
#: samples are timed by the unit's own counter, not by when the loaded host read them.
CAN_RMSE_TARGET = 1.10


def _exe() -> list[str]:
    exe = Path(sys.executable).with_name("compass-eol")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "compass_eol"]


@contextlib.contextmanager
def busy_host(per_core: int = 2):
    """``per_core`` busy loops per core for the duration; killed by PID, bounded by the bench."""
    n = per_core * (os.cpu_count() or 1)
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield n
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait(10)


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def sim_cpu(units: int, time_scale: float, wall_s: float = 8.0) -> float:
    """Share of one core the simulator's process uses while ``units`` compasses stream at 100 Hz."""
    from compass_eol.fixture.compass.can import CanBuses
    from compass_eol.fixture import plugins
    from compass_eol.sim.endpoints import with_endpoints
    from compass_eol.sim.process import for_station
    from compass_eol.stations.config import load_station

    from .slots import station_toml
    with tempfile.TemporaryDirectory(prefix="compass-eol-bench-load-") as d:
        path = SIM
        if units > 1:
            path = Path(d) / f"sim{units}.toml"
            path.write_text(station_toml(units), encoding="utf-8")
        st = load_station(path)
        sim = for_station(st.fixture, st.sim, time_scale=time_scale)
        fx = with_endpoints(st.fixture, sim.start())
        buses = CanBuses()
        comps = [plugins.open_compass(s.compass, f"slot {s.number}", buses) for s in fx.all_slots]
        try:
            for c in comps:
                c.open()
                c.start_stream(100)
            t0, c0 = time.monotonic(), _cpu_s(sim.pid)
            while time.monotonic() - t0 < wall_s:
                for c in comps:
                    c.read_samples(0.0)
                time.sleep(0.01)
            share = (_cpu_s(sim.pid) - c0) / (time.monotonic() - t0)
            for c in comps:
                c.stop_stream()
        finally:
            for c in comps:
                c.close()
            sim.stop()
    return share


def _run(args: list[str], stdin: str = "", timeout_s: float = 1800.0) -> tuple[int, str]:
    return _run_kept(args, stdin, timeout_s)[:2]


def _run_kept(args: list[str], stdin: str = "", timeout_s: float = 1800.0) -> tuple[int, str, list[dict]]:
    """(exit status, stdout, every record the run stored) of one command with a data folder of its own."""
    with tempfile.TemporaryDirectory(prefix="compass-eol-bench-load-") as d:
        p = subprocess.run(
            [*_exe(), *args, "--data-dir", d], input=stdin, capture_output=True, text=True, timeout=timeout_s
        )
        records = [json.loads(f.read_text(encoding="utf-8")) for f in sorted(Path(d).glob("*/*/record.json"))]
    return p.returncode, p.stdout, records


def slot_dynamic_rmse(records: list[dict]) -> dict[int, list[float]]:
    """Each slot's dynamic heading RMSE (deg) over the records that measured it."""
    out: dict[int, list[float]] = {}
    for r in records:
        for m in r.get("measurements", []):
            if m.get("name") == "dynamic_heading_rmse" and m.get("value") is not None and r.get("slot"):
                out.setdefault(int(r["slot"]["number"]), []).append(float(m["value"]))
    return out


def can_slots(station: Path) -> list[int]:
    """The numbers of the slots whose compass is on a CAN bus."""
    from compass_eol.stations.config import load_station
    return [s.number for s in load_station(station).fixture.all_slots if s.compass.transport == "can"]


def _verdicts(stdout: str) -> list[str]:
    """Each unit's verdict line's verdict, with its reason when it is not PASS ("ERROR (calibration: ...)")."""
    out = []
    for ln in stdout.splitlines():
        rest = ln.split(": ", 1)[1] if ln.startswith(("SIM", "SN")) and ": " in ln else ""
        verdict = rest.split(" ", 1)[0] if rest else ""
        if verdict in ("PASS", "FAIL", "ERROR", "ABORTED"):
            out.append(verdict if verdict == "PASS" else rest)
    return out


def _separate_sim_cycles(n: int) -> tuple[list[str], dict[int, list[float]]]:
    """Verdicts and each slot's dynamic RMSE of ``n`` sim4 cycles against a separate ``compass-eol sim``."""
    with tempfile.TemporaryDirectory(prefix="compass-eol-bench-load-") as d:
        ep = Path(d) / "ep.json"
        sim = subprocess.Popen([*_exe(), "sim", "--station", str(SIM4), "--endpoints", str(ep)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            deadline = time.monotonic() + 120
            while not ep.exists() and time.monotonic() < deadline:
                time.sleep(0.1)
            _, out, records = _run_kept(["run", "--station", str(SIM4), "--recipe", str(FAST), "--endpoints",
                                         str(ep), "--loop"], stdin="\n" * 4 * n)
        finally:
            sim.terminate()
            sim.wait(30)
    return _verdicts(out), slot_dynamic_rmse(records)


def _fit_times(cal: Path, repeats: int) -> tuple[list[float], list[float]]:
    """Wall and CPU seconds of each whole ``compass-eol fit`` process."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, r0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([*_exe(), "fit", str(cal), "--method", "dynamic", "-o", os.devnull], check=True,
                       capture_output=True)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        wall.append(time.perf_counter() - t0)
        cpu.append((r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime))
    return wall, cpu


def can_rmse_table(idle: dict[int, list[float]], loaded: dict[int, list[float]],
                   slots: list[int]) -> tuple[list[str], bool]:
    """The CAN slots' dynamic RMSE, median over the cycles, idle against loaded, and whether each held."""
    lines = ["CAN slots of stations/sim4.toml against a separate simulator, dynamic heading RMSE (median of "
             f"the cycles; target: loaded at most {CAN_RMSE_TARGET:.2f}x idle):", "",
             "| slot | idle | loaded | ratio | held |", "|---|---|---|---|---|"]
    ok = bool(slots)
    for slot in slots:
        if not idle.get(slot) or not loaded.get(slot):
            lines.append(f"| {slot} | {_median_deg(idle.get(slot))} | {_median_deg(loaded.get(slot))} | - | no |")
            ok = False
            continue
        ratio = statistics.median(loaded[slot]) / statistics.median(idle[slot])
        held = ratio <= CAN_RMSE_TARGET
        ok &= held
        lines.append(f"| {slot} | {_median_deg(idle[slot])} | {_median_deg(loaded[slot])} | {ratio:.2f}x | "
                     f"{'yes' if held else 'no'} |")
    return lines, ok


def _median_deg(values: list[float] | None) -> str:
    return f"{statistics.median(values):.3f} deg" if values else "not measured"


def _sim_cpu_table(progress) -> tuple[list[str], bool]:
    """The simulator's own CPU per unit streaming at each time scale, idle (target: 8 units at 15x in 0.8 core)."""
    lines = ["Simulator CPU, idle host (its own process; each unit streaming at 100 Hz):", "",
             "| units | time scale | share of one core | per unit |", "|---|---|---|---|"]
    ok = True
    for scale in (1.0, 6.0, 15.0):
        for units in (1, 4, 8):
            share = sim_cpu(units, scale)
            progress(f"  simulator, {units} unit(s) at {scale:g}x: {100 * share:.0f} % of a core")
            lines.append(f"| {units} | {scale:g}x | {100 * share:.0f} % | {100 * share / units:.1f} % |")
            ok &= not (units == 8 and scale == 15.0 and share > 0.8)
    return lines, ok


def _verdict_table(checks) -> tuple[list[str], bool]:
    """Each loaded run's units: how many PASSed, and why the others did not."""
    lines, ok = ["| what | units | PASS | other verdicts |", "|---|---|---|---|"], True
    for what, verdicts, want in checks:
        passes = verdicts.count("PASS")
        other = "; ".join(v.replace("|", "/") for v in verdicts if v != "PASS") or "none"
        lines.append(f"| {what} | {want} | {passes} | {other} |")
        ok &= passes == want and len(verdicts) == want
    return lines, ok


def run(progress=print, demos: int = 5, loop_units: int = 5, cycles: int = 3) -> tuple[str, bool]:
    lines = [f"Host: {os.cpu_count()} cores; load average {os.getloadavg()[0]:.1f} before the bench.", ""]
    cpu_lines, cpu_ok = _sim_cpu_table(progress)
    lines += cpu_lines
    with tempfile.TemporaryDirectory(prefix="compass-eol-bench-fit-") as d:
        cal = Path(d) / "cal.csv"
        subprocess.run([*_exe(), "simulate", "-o", str(cal), "--unit-seed", "3"], check=True, capture_output=True)
        idle, idle_cpu = _fit_times(cal, 5)
        _, idle_rmse = _separate_sim_cycles(cycles)
        progress(f"  sim4 fast, separate compass-eol sim, idle: dynamic RMSE by slot {idle_rmse}")
        with busy_host() as n:
            progress(f"  {n} busy loops running")
            loaded, loaded_cpu = _fit_times(cal, 5)
            load_avg = os.getloadavg()[0]
            demo = [_verdicts(_run(["demo"])[1]) for _ in range(demos)]
            progress(f"  demo: {demo}")
            loop = _verdicts(_run(["run", "--station", str(SIM), "--recipe", "five_pose",
                                   "--loop"], stdin="\n" * loop_units)[1])
            progress(f"  run --loop: {loop}")
            inproc = _verdicts(_run(["run", "--station", str(SIM4), "--recipe", str(FAST), "--loop"],
                                    stdin="\n" * 4 * cycles)[1])
            progress(f"  sim4 fast, simulator started by run: {inproc}")
            separate, loaded_rmse = _separate_sim_cycles(cycles)
            progress(f"  sim4 fast, separate compass-eol sim: {separate}; dynamic RMSE by slot {loaded_rmse}")
            load_after = os.getloadavg()[0]
    ratio = statistics.median(loaded) / statistics.median(idle)
    checks = [("demo", [v for d in demo for v in d], demos), ("run --loop, sim.toml, five_pose", loop, loop_units),
              ("sim4.toml, fast.toml, in process", inproc, 4 * cycles),
              ("sim4.toml, fast.toml, separate simulator", separate, 4 * cycles)]
    lines += ["", f"Under load: {n} CPU-bound busy loops ({n // (os.cpu_count() or 1)} per core); load average "
              f"{load_avg:.1f} after the fit, {load_after:.1f} at the end.", ""]
    table, ok = _verdict_table(checks)
    lines += table
    ok &= cpu_ok
    can_lines, can_ok = can_rmse_table(idle_rmse, loaded_rmse, can_slots(SIM4))
    lines += ["", *can_lines]
    ok &= can_ok
    cores = os.cpu_count() or 1
    fair = (n + 1) / cores              # a single-threaded process's wall time under fair sharing, x idle
    cpu_ratio = statistics.median(loaded_cpu) / statistics.median(idle_cpu)
    fit_ok = cpu_ratio <= FIT_TARGET and ratio <= FIT_TARGET * fair
    ok &= fit_ok
    lines += [
        "",
        f"Whole `compass-eol fit --method dynamic` process, median of 5: idle {statistics.median(idle):.2f} s, "
        f"loaded {statistics.median(loaded):.2f} s: {ratio:.2f}x. Its CPU time: "
        f"idle {statistics.median(idle_cpu):.2f} s, loaded {statistics.median(loaded_cpu):.2f} s: "
        f"{cpu_ratio:.2f}x (target at most {FIT_TARGET}x: no time lost to oversubscribed threads). A one-thread "
        f"process beside {n} busy loops on {cores} cores gets 1/{fair:g} of a core from a fair scheduler, so "
        f"{fair:g}x is the floor of its wall-time ratio whatever it computes; the wall time is "
        f"{ratio / fair:.2f}x that floor (target at most {FIT_TARGET}x). {'Met' if fit_ok else 'Missed'}.",
        "",
        f"Verdict: {'all targets met' if ok else 'a target was missed'}.",
    ]
    return "\n".join(lines) + "\n", ok
