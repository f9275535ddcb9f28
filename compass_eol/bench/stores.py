"""compass-eol bench results: query speed of a big SQLite store, concurrent writers on PostgreSQL.

SQLite: 100,000 runs (each with its measurements and a full record) are
loaded, then `history(serial)` (what `results show SERIAL` asks the store)
is timed for random serials, and the whole `compass-eol results show`
command once (most of which is Python starting). PostgreSQL: four writer
processes store 250 runs each, one transaction per run as stations do, with
every tenth run written twice; the count must come out at exactly 1000.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

from compass_eol.results.record import RunRecord, Verdict
from compass_eol.results.store import PostgresStore, SqliteStore

PG_URL = os.environ.get("COMPASS_EOL_PG_URL", "postgresql://root@127.0.0.1:5432/test")


def synthetic(i: int, rng: np.random.Generator, station: str = "ST-1") -> RunRecord:
    static, dynamic = 0.13 + 0.02 * rng.standard_normal(), 0.2 + 0.03 * rng.standard_normal()
    rec = RunRecord(str(uuid.UUID(int=(i << 16) | 0xBE, version=4)), f"SN{i // 2:07d}", station, "L1",
                    {"name": "five-pose", "version": "1.0.0", "sha256": "ab" * 32},
                    f"2026-{1 + i % 12:02d}-{1 + i % 28:02d}T{i % 24:02d}:{i % 60:02d}:00+00:00", verdict=Verdict.PASS,
                    ended_utc="2026-12-13T09:00:00+00:00")
    rec.measurements = [{"name": n, "value": float(v), "units": "deg", "low": None, "high": h, "outcome": "PASS",
                         "limit": f"x <= {h} deg"} for n, v, h in (("static_heading_rmse", static, 0.5),
                                                                    ("dynamic_heading_rmse", dynamic, 2.5))]
    rec.fits = {"dynamic": {"diagnostics": {"static_map": {"hard_iron_uT": rng.uniform(-15, 15, 3).tolist()}}}}
    return rec


def sqlite_bench(n: int = 100_000, queries: int = 200, progress=print) -> list[str]:
    with tempfile.TemporaryDirectory(prefix="compass-eol-bench-") as d:
        path = Path(d) / "results.sqlite"
        s = SqliteStore(path)
        rng = np.random.default_rng(0)
        t0 = time.perf_counter()
        for start in range(0, n, 5000):
            s.save_many([synthetic(i, rng) for i in range(start, min(n, start + 5000))])
            progress(f"  loaded {min(n, start + 5000)} runs")
        load = time.perf_counter() - t0
        serials = [f"SN{int(k):07d}" for k in rng.integers(0, n // 2, queries)]
        times = []
        for sn in serials:
            t = time.perf_counter()
            h = s.history(sn)
            times.append((time.perf_counter() - t) * 1000)
            assert len(h) == 2
        s.close()
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "compass_eol", "results", "--store", str(path), "show", serials[0]],
                       check=True, capture_output=True)
        cli_ms = (time.perf_counter() - t) * 1000
        size = path.stat().st_size / 1e6
    med, mx = statistics.median(times), max(times)
    return [f"SQLite, {n} runs ({size:.0f} MB, loaded in {load:.0f} s): `history(serial)` over {queries} random "
            f"serials: median {med:.2f} ms, max {mx:.2f} ms; the whole `compass-eol results show SERIAL` command "
            f"(Python start-up and imports included): {cli_ms:.0f} ms.",
            f"Requirement (`results show` answers from 100,000 records in under 50 ms): "
            f"{'met' if mx < 50 else 'NOT met'} for the store query (max {mx:.2f} ms)."], mx < 50


def _writer(url: str, k: int, n: int) -> None:
    s = PostgresStore(url)
    rng = np.random.default_rng(k)
    for i in range(n):
        rec = synthetic(k * 100_000 + i, rng, station=f"ST-{k}")
        s.save(rec)
        if i % 10 == 0:
            s.save(rec)
    s.close()


def postgres_bench(writers: int = 4, each: int = 250) -> tuple[list[str], bool]:
    try:
        import psycopg
        admin = psycopg.connect(PG_URL, autocommit=True, connect_timeout=3)
    except Exception as e:             # report, do not pretend
        return [f"PostgreSQL at {PG_URL}: not reachable ({str(e).strip().splitlines()[0]}); not measured."], False
    schema = f"bench_{uuid.uuid4().hex[:10]}"
    admin.execute(f"CREATE SCHEMA {schema}")
    url = f"{PG_URL}?options=-csearch_path%3D{schema}"
    try:
        PostgresStore(url).close()              # schema created before the race
        ctx = mp.get_context("spawn")
        t0 = time.perf_counter()
        procs = [ctx.Process(target=_writer, args=(url, k, each)) for k in range(writers)]
        for p in procs:
            p.start()
        for p in procs:
            p.join()
        wall = time.perf_counter() - t0
        s = PostgresStore(url)
        runs = s.count()
        distinct = s._rows("SELECT COUNT(DISTINCT run_id) FROM runs")[0][0]
        ms = s._rows("SELECT COUNT(*) FROM measurements")[0][0]
        s.close()
    finally:
        admin.execute(f"DROP SCHEMA {schema} CASCADE")
        admin.close()
    ok = runs == distinct == writers * each and ms == 2 * runs and all(p.exitcode == 0 for p in procs)
    return [f"PostgreSQL ({PG_URL}): {writers} writer processes x {each} runs (every 10th written twice), "
            f"one transaction per run: {runs} runs stored, {distinct} distinct, {ms} measurement rows, in "
            f"{wall:.1f} s ({writers * each * 1.1 / wall:.0f} writes/s).",
            f"Requirement (all {writers * each} stored exactly once): {'met' if ok else 'NOT met'}."], ok


def run(progress=print) -> tuple[str, bool]:
    progress("SQLite: loading 100,000 runs")
    lines, ok1 = sqlite_bench(progress=progress)
    progress("PostgreSQL: concurrent writers")
    pl, ok2 = postgres_bench()
    return "\n\n".join(["\n".join(lines), "\n".join(pl)]), ok1 and ok2
