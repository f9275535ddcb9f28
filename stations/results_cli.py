"""`compass-eol results ...`: history, lists, reports, exports and line summaries from a results store."""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np

from results.report import write_report
from results.store import open_store
from results.writer import ResultsWriter

FINAL = ("PASS", "FAIL", "ERROR", "ABORTED")


def add_parser(sub) -> None:
    p = sub.add_parser("results", help="query the results store: history, lists, reports, exports, yield")
    p.add_argument("--station", type=Path, default=Path(os.environ.get("COMPASS_EOL_STATION", "stations/sim.toml")),
                   help="station config whose store to use (default $COMPASS_EOL_STATION or stations/sim.toml)")
    p.add_argument("--store", help="an SQLite file or postgresql:// URL instead of the station's store")
    p.add_argument("--line", action="store_true", help="use the station's line database (results.line_store)")
    rs = p.add_subparsers(dest="results_command", required=True)
    s = rs.add_parser("show", help="a unit's history and latest verdict")
    s.add_argument("serial")
    s = rs.add_parser("list", help="runs, oldest first")
    s.add_argument("--since", help="ISO date or time (UTC)")
    s.add_argument("--verdict", choices=FINAL + ("INCOMPLETE",))
    s.add_argument("--station-id", help="only this station's runs")
    s.add_argument("--limit", type=int)
    s = rs.add_parser("report", help="write a run's HTML report (and its record as JSON)")
    s.add_argument("run", help="run id (or a unique prefix), or a serial number (its latest run)")
    s.add_argument("-o", "--output", required=True, type=Path)
    s.add_argument("--json", type=Path, help="also write the record as JSON here")
    s = rs.add_parser("export", help="one row per run with every measurement")
    s.add_argument("--csv", required=True, type=Path)
    s.add_argument("--since")
    s = rs.add_parser("summary", help="yield, first-pass yield, RMSE against limits with Cpk, parameter trends")
    s.add_argument("--since")
    s.add_argument("--station-id")
    rs.add_parser("sync", help="upload runs the line database missed (idempotent)")
    p.set_defaults(func=main)


def _store(args):
    if args.store:
        return open_store(args.store, create=False)
    from .config import load_station
    st = load_station(args.station)
    if args.line:
        if not st.line_store:
            raise ValueError(f"{args.station}: results.line_store is not set")
        return open_store(st.line_store)
    return open_store(st.store_path, create=False)


def main(args) -> int:
    if args.results_command == "sync":
        from .config import load_station
        st = load_station(args.station)
        if not st.line_store:
            raise ValueError(f"{args.station}: results.line_store is not set: nothing to sync to")
        w = ResultsWriter(st.store_path, st.line_store)
        done, left = w.sync(force=True)
        w.close()
        print(f"uploaded {done} run(s); {left} still pending" + (f" ({w.last_error})" if left else ""))
        return 0 if not left else 3
    store = _store(args)
    try:
        return {"show": show, "list": list_runs, "report": report, "export": export,
                "summary": summary}[args.results_command](store, args)
    finally:
        store.close()


def _row(r: dict) -> str:
    if r["verdict"] == "INCOMPLETE":        # still running, or cut short (power, kill): where it got to
        return f"{r['started_utc']:<26} {r['verdict']:<10} {r['station_id']:<10} {r['run_id']}  " \
               f"reached {r.get('phase') or 'start'}"
    why = f"  {r['phase'] + ': ' if r.get('phase') else ''}{r['reason']}" if r.get("reason") else ""
    return f"{r['started_utc']:<26} {r['verdict']:<10} {r['station_id']:<10} {r['run_id']}{why}"


def show(store, args) -> int:
    hist = store.history(args.serial)
    if not hist:
        raise ValueError(f"{store.name}: no runs of serial {args.serial!r}")
    print(f"{args.serial}: {len(hist)} run(s)")
    for r in hist:
        print("  " + _row(r))
    final = [r for r in hist if r["verdict"] in FINAL]
    last = hist[-1]
    if last["verdict"] not in FINAL:
        print(f"latest run: INCOMPLETE (reached {last.get('phase') or 'start'}; no record was written)")
    print(f"latest verdict: {final[-1]['verdict'] if final else 'none (INCOMPLETE only)'}")
    return 0


def list_runs(store, args) -> int:
    rows = store.runs(args.since, args.verdict, args.station_id, args.limit)
    for r in rows:
        print(f"{r['serial']:<14} " + _row(r))
    print(f"{len(rows)} run(s)")
    return 0


def _find(store, key: str) -> dict:
    doc = store.record(key)
    if doc is None:
        hist = store.history(key)
        if not hist:
            raise ValueError(f"{store.name}: no run or serial {key!r}")
        doc = store.record(hist[-1]["run_id"])
    return doc


def report(store, args) -> int:
    doc = _find(store, args.run)
    write_report(doc, args.output)
    if args.json:
        from results.record import write_atomic
        write_atomic(args.json, json.dumps(doc, indent=1) + "\n")
    print(f"{doc['serial']} {doc['verdict']} run {doc['run_id']}: {args.output}")
    return 0


def export(store, args) -> int:
    from calibration.fileio import atomic_write_text
    docs = store.records(args.since)
    names = sorted({m["name"] for d in docs for m in d.get("measurements", [])})
    head = ["run_id", "serial", "station_id", "operator", "recipe", "recipe_version", "started_utc", "ended_utc",
            "verdict", "phase", "reason"] + names
    import io
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    for d in docs:
        ms = {m["name"]: m["value"] for m in d.get("measurements", [])}
        w.writerow([d["run_id"], d["serial"], d["station_id"], d.get("operator", ""), d["recipe"].get("name"),
                    d["recipe"].get("version"), d["started_utc"], d.get("ended_utc", ""), d["verdict"],
                    d.get("phase", ""), d.get("reason", "")] + ["" if ms.get(n) is None else ms[n] for n in names])
    atomic_write_text(args.csv, buf.getvalue())
    print(f"{len(docs)} run(s) -> {args.csv}")
    return 0


def _cpk(values: np.ndarray, low: float | None, high: float | None) -> float | None:
    if len(values) < 2 or values.std(ddof=1) == 0:
        return None
    mu, sd = values.mean(), values.std(ddof=1)
    c = [x for x in ((high - mu) / (3 * sd) if high is not None else None,
                     (mu - low) / (3 * sd) if low is not None else None) if x is not None]
    return min(c) if c else None


def summary(store, args) -> int:
    docs = [d for d in store.records(args.since, args.station_id)]
    final = [d for d in docs if d["verdict"] in FINAL]
    units: dict[str, list[dict]] = {}
    for d in final:
        units.setdefault(d["serial"], []).append(d)
    n_pass = sum(d["verdict"] == "PASS" for d in final)
    fpy = sum(runs[0]["verdict"] == "PASS" for runs in units.values())
    last_pass = sum(runs[-1]["verdict"] == "PASS" for runs in units.values())
    print(f"{len(final)} finished run(s) of {len(units)} unit(s)" +
          (f", {len(docs) - len(final)} incomplete" if len(docs) > len(final) else ""))
    if not final:
        return 0
    counts = {v: sum(d["verdict"] == v for d in final) for v in FINAL}
    print("verdicts: " + ", ".join(f"{v} {n}" for v, n in counts.items()))
    print(f"run yield {100 * n_pass / len(final):.1f} %; first-pass yield {100 * fpy / len(units):.1f} %; "
          f"units passed (latest run) {100 * last_pass / len(units):.1f} %")
    limited: dict[str, list] = {}
    for d in final:
        for m in d.get("measurements", []):
            if m.get("outcome") and m["value"] is not None and math.isfinite(m["value"]):
                limited.setdefault(m["name"], []).append((m["value"], m["low"], m["high"], m["units"]))
    if limited:
        print(f"\n{'measurement':<26} {'n':>5} {'mean':>8} {'sd':>8} {'p95':>8} {'max':>8} {'limit':>12} {'Cpk':>6}")
        for name, vals in limited.items():
            v = np.array([x[0] for x in vals])
            lo, hi, u = vals[-1][1], vals[-1][2], vals[-1][3]
            cpk = _cpk(v, lo, hi)
            lim = (f"<= {hi:g}" if lo is None else f">= {lo:g}" if hi is None else f"{lo:g}..{hi:g}") + f" {u}"
            print(f"{name:<26} {len(v):>5} {v.mean():>8.3f} {v.std(ddof=1) if len(v) > 1 else 0:>8.3f} "
                  f"{np.percentile(v, 95):>8.3f} {v.max():>8.3f} {lim:>12} {'-' if cpk is None else f'{cpk:.2f}':>6}")
    hi_trend = []
    for d in final:
        f = d.get("fits", {}).get(d.get("params", {}).get("method", ""), {})
        hv = f.get("diagnostics", {}).get("static_map", {}).get("hard_iron_uT")
        if hv is not None:
            hi_trend.append((d["started_utc"], np.asarray(hv, float)))
    if len(hi_trend) >= 3:
        hv = np.array([x[1] for x in hi_trend])
        k = np.arange(len(hv))
        slope = np.polyfit(k, hv, 1)[0] * 100
        tenth = max(len(hv) // 10, 1)
        print(f"\nhard iron across {len(hv)} runs, in run order (a common drift hints at a magnetised fixture):")
        for i, ax in enumerate("xyz"):
            print(f"  {ax}: first {tenth} mean {hv[:tenth, i].mean():+7.2f} uT, last {tenth} mean "
                  f"{hv[-tenth:, i].mean():+7.2f} uT, trend {round(slope[i], 3) + 0.0:+.3f} uT per 100 units")
    return 0


