"""Results stores (SQLite and PostgreSQL), the spool and sync, the CLI queries and the HTML report."""

import csv
import json
import shutil
import sqlite3
import subprocess
import sys
import threading

import numpy as np
import pytest

from compass_eol.results.record import RunRecord
from compass_eol.results.store import (
    RECORD_SQL,
    SCHEMA_VERSION,
    PostgresStore,
    SqliteStore,
    StoreError,
    record_doc,
)
from compass_eol.results.writer import ResultsWriter

from .pg import TcpProxy, require_service
from .helpers import ROOT, STATION, cli, make_record, run_station


def measured_hard_iron(rec: RunRecord) -> RunRecord:
    """The fit's hard iron also as the three measurements a station records (what the summary reads)."""
    hv = rec.fits["dynamic"]["diagnostics"]["static_map"]["hard_iron_uT"]
    rec.measurements += [{"name": f"hard_iron_{ax}_uT", "value": h, "units": "uT", "low": None, "high": None,
                          "outcome": "", "limit": ""} for ax, h in zip("xyz", hv, strict=True)]
    return rec


def test_runs_are_upserted_by_id_and_retests_append(store):
    r = make_record(1, "SN-A", "INCOMPLETE")
    store.save(r)
    r.verdict = "FAIL"
    store.save(r)                                   # same run: updated, not duplicated
    store.save(make_record(2, "SN-A", "PASS"))      # retest: a new run
    assert [h["verdict"] for h in store.history("SN-A")] == ["FAIL", "PASS"]
    assert store.count() == 2 and store.record("run-000002")["verdict"] == "PASS"
    with pytest.raises(StoreError, match="ambiguous"):
        store.record("run-00000")
    assert [r["serial"] for r in store.runs(verdict="PASS")] == ["SN-A"]


#: The schema as each earlier version created it (what a station in the field may still hold).
OLD_RUNS = """CREATE TABLE runs (run_id TEXT PRIMARY KEY, serial TEXT NOT NULL, station_id TEXT NOT NULL,
    recipe_name TEXT NOT NULL, recipe_version TEXT NOT NULL, recipe_sha256 TEXT NOT NULL, started_utc TEXT NOT NULL,
    ended_utc TEXT, verdict TEXT NOT NULL, phase TEXT, reason TEXT, record TEXT NOT NULL{extra})"""
OLD_TABLES = {
    1: [OLD_RUNS.format(extra=""),
        "CREATE TABLE measurements (run_id TEXT NOT NULL REFERENCES runs (run_id), name TEXT NOT NULL, value {real}, "
        "units TEXT NOT NULL, low {real}, high {real}, outcome TEXT NOT NULL, PRIMARY KEY (run_id, name))"],
    2: ["ALTER TABLE runs ADD COLUMN operator TEXT", "CREATE TABLE pending_sync (run_id TEXT PRIMARY KEY)"],
    3: ["ALTER TABLE runs ADD COLUMN mode TEXT"],
    4: ["CREATE TABLE quality_events (event_id TEXT PRIMARY KEY, station_id TEXT NOT NULL, kind TEXT NOT NULL, "
        "figure TEXT, run_id TEXT, recorded_utc TEXT NOT NULL, by_whom TEXT NOT NULL, doc TEXT NOT NULL)"],
}


def _old_store(db, version: int, real: str, ph: str) -> dict:
    """Version ``version``'s tables with one run in them, its series inside its record (as before 5)."""
    cur = db.cursor()
    cur.execute("CREATE TABLE schema_version (version INTEGER NOT NULL)")
    cur.execute(f"INSERT INTO schema_version VALUES ({version})")
    for v in range(1, version + 1):
        for q in OLD_TABLES[v]:
            cur.execute(q.format(real=real))
    doc = make_record(1).to_json()
    doc["series"] = {"raw": {"t": [0.0, 0.01, 0.02], "heading": [1.5, 2.25, 3.125]}}
    cur.execute("INSERT INTO runs (run_id, serial, station_id, recipe_name, recipe_version, recipe_sha256, "
                f"started_utc, ended_utc, verdict, record) VALUES ({', '.join([ph] * 10)})",
                (doc["run_id"], doc["serial"], doc["station_id"], "five-pose", "1.0.0", "ab" * 32, doc["started_utc"],
                 doc["ended_utc"], "PASS", json.dumps(doc)))
    db.commit()
    return doc


def _check_migrated(s, doc) -> None:
    assert s._rows("SELECT version FROM schema_version")[0][0] == SCHEMA_VERSION
    got = s.record(doc["run_id"])
    assert got == doc and list(got) == list(doc)             # series back in place, nothing else changed
    stored = record_doc(*s._rows(f"SELECT {RECORD_SQL.format(t='')} FROM runs")[0])
    assert stored["series"] is None and s._rows("SELECT COUNT(*) FROM run_series")[0][0] == 1
    s.save(make_record(2))                                   # and it takes new runs, with every newer column
    s.add_event({"event_id": "e1", "station_id": "SIM-01", "kind": "ack", "figure": "hard_iron_x_uT",
                 "run_id": "run-000001", "recorded_utc": "2026-12-17T00:00:00+00:00", "by_whom": "Q", "cause": "c"})
    assert s.events("SIM-01")[0]["cause"] == "c" and [h["verdict"] for h in s.history("SN00002")] == ["PASS"]
    s.add_station_event({"event_id": "s1", "station_id": "SIM-01", "kind": "sign-in", "outcome": "ok",
                         "screen": "127.0.0.1", "recorded_utc": "2026-12-17T00:00:01+00:00"})
    assert [(e["kind"], e["outcome"]) for e in s.station_events("SIM-01")] == [("sign-in", "ok")]


def _untaken(i: int, phase: str, cause: bool) -> RunRecord:
    """A FAIL as schema 6 stored it: the measurements a run never reached FAIL with no value."""
    rec = make_record(i, verdict="FAIL")
    rec.phase = phase
    rec.measurements = [{"name": n, "value": None, "units": "deg", "low": None, "high": 0.5, "outcome": "FAIL",
                         "limit": "x <= 0.5 deg"} for n in ("static_heading_rmse", "spectral_radius")]
    if cause:
        rec.measurements.insert(0, {"name": "magnetometer_axis_response", "value": 0.01, "units": "", "low": 0.5,
                                    "high": None, "outcome": "FAIL", "limit": "x >= 0.5"})
    return rec


def test_a_store_of_schema_6_has_the_measurements_a_failed_run_never_reached_not_measured(store):
    for rec in (_untaken(1, "fit", cause=True), _untaken(2, "", cause=False), _untaken(3, "fit", cause=False)):
        store.save(rec)
    cur = store.db.cursor()
    for run_id, *packed in store._rows(f"SELECT run_id, {RECORD_SQL.format(t='')} FROM runs"):     # as 6 kept them
        cur.execute(store._sql("UPDATE runs SET record = ?, record_codec = NULL, record_z = NULL WHERE run_id = ?"),
                    (json.dumps(record_doc(*packed)), run_id))
    cur.execute("UPDATE schema_version SET version = 6")
    store.db.commit()
    again = PostgresStore(store.url) if isinstance(store, PostgresStore) else SqliteStore(store.path)
    try:
        outcomes = {(r, n): o for r, n, o in again._rows("SELECT run_id, name, outcome FROM measurements")}
        assert outcomes == {("run-000001", "magnetometer_axis_response"): "FAIL",     # the cause stays
                            ("run-000001", "static_heading_rmse"): "NOT_MEASURED",
                            ("run-000001", "spectral_radius"): "NOT_MEASURED",
                            **{(f"run-00000{i}", n): "FAIL" for i in (2, 3)         # nothing else failed
                               for n in ("static_heading_rmse", "spectral_radius")}}
        assert [m["outcome"] for m in again.record("run-000001")["measurements"]] == ["FAIL", "NOT_MEASURED",
                                                                                      "NOT_MEASURED"]
        assert again._rows("SELECT version FROM schema_version")[0][0] == SCHEMA_VERSION
    finally:
        again.close()


@pytest.mark.parametrize("version", [1, 2, 3, 4])
def test_a_sqlite_store_of_every_earlier_schema_is_migrated_and_a_newer_one_refused(tmp_path, version):
    p = tmp_path / "old.sqlite"
    db = sqlite3.connect(p)
    doc = _old_store(db, version, "REAL", "?")
    db.close()
    s = SqliteStore(p)
    _check_migrated(s, doc)
    s.db.execute("UPDATE schema_version SET version = 99")
    s.db.commit()
    s.close()
    with pytest.raises(StoreError, match="newer than this software"):
        SqliteStore(p)


@pytest.mark.parametrize("version", [1, 2, 3, 4])
def test_a_line_database_of_every_earlier_schema_is_migrated_once_under_the_advisory_lock(pg_url, version):
    import psycopg
    url, _ = pg_url
    with psycopg.connect(url) as db:
        doc = _old_store(db, version, "DOUBLE PRECISION", "%s")
    errors, stores = [], []

    def station():                       # four stations start at once on the old database
        try:
            stores.append(PostgresStore(url))
        except Exception as e:
            errors.append(e)
    threads = [threading.Thread(target=station) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(stores) == 4
    _check_migrated(stores[0], doc)
    for s in stores:
        s.close()


def test_concurrent_writers_on_postgresql_store_each_run_once(pg_url):
    url, _ = pg_url
    errors = []

    def writer(k):
        try:
            s = PostgresStore(url)
            for i in range(50):
                s.save(make_record(k * 1000 + i))
                if i % 10 == 0:
                    s.save(make_record(k * 1000 + i))   # a repeated write must not duplicate
            s.close()
        except Exception as e:
            errors.append(e)
    threads = [threading.Thread(target=writer, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    s = PostgresStore(url)
    assert s.count() == 200
    assert s._rows("SELECT COUNT(*) FROM measurements")[0][0] == 400
    s.close()


def test_line_database_down_at_start_mid_run_and_back(tmp_path, pg_url):
    url, _ = pg_url
    proxy = TcpProxy()
    w = ResultsWriter(tmp_path / "local.sqlite", proxy.url(url), retry_s=0.0)
    # down at start: the run is kept locally and marked pending
    r1 = make_record(1, verdict="INCOMPLETE")
    assert w.save(r1) is False and w.local.pending() == ["run-000001"]
    proxy.up()
    r1.verdict = "PASS"
    assert w.save(r1) is True and w.local.pending() == []
    # goes down mid-run
    r2 = make_record(2, verdict="INCOMPLETE")
    assert w.save(r2) is True
    proxy.down()
    r2.verdict = "FAIL"
    assert w.save(r2) is False
    r3 = make_record(3)
    assert w.save(r3) is False
    assert w.sync() == (0, 2)
    # comes back: sync uploads both, once; a second sync has nothing to do
    proxy.up()
    assert w.sync() == (2, 0) and w.sync() == (0, 0)
    line = PostgresStore(url)
    assert line.count() == 3 and line.record("run-000002")["verdict"] == "FAIL"
    assert w.local.count() == 3
    line.close()
    w.close()
    proxy.down()


def _filled_store(tmp_path):
    s = SqliteStore(tmp_path / "r.sqlite")
    rng = np.random.default_rng(0)
    for i in range(40):
        v = 0.15 + 0.05 * rng.standard_normal()
        rec = make_record(i, f"SN{i % 30:03d}", "PASS" if i < 30 or i % 2 else "FAIL", static=v,
                          hard_iron=(1.0 + 0.01 * i, 2.0, 3.0))
        s.save(measured_hard_iron(rec))
    s.close()
    return tmp_path / "r.sqlite"


@pytest.mark.slow
def test_cli_queries(tmp_path):
    db = _filled_store(tmp_path)
    r = cli("results", "--store", db, "show", "SN005")
    assert r.returncode == 0 and "SN005: 2 run(s)" in r.stdout and "latest verdict:" in r.stdout
    r = cli("results", "--store", db, "list", "--verdict", "FAIL")
    assert r.returncode == 0 and r.stdout.strip().endswith("5 run(s), newest first")
    assert r.stdout.splitlines()[0].split()[:2] == ["serial", "started"]
    r = cli("results", "--store", db, "list", "--limit", "2", "--json")
    assert [json.loads(x)["run_id"] for x in r.stdout.splitlines()] == ["run-000039", "run-000038"]
    r = cli("results", "--store", db, "summary")
    assert r.returncode == 0, r.stderr
    assert "first-pass yield 100.0 % (30/30); final yield 83.3 % (25/30)" in r.stdout, r.stdout
    assert "static_heading_rmse" in r.stdout and "Cpk" in r.stdout
    # 30 units (latest runs), hard iron x rising 0.01 uT a run: a slope the interval excludes zero from
    assert "x: mean" in r.stdout and "<- drift" in r.stdout.split("x: mean")[1].splitlines()[0], r.stdout
    assert "<- drift" not in r.stdout.split("y: mean")[1].splitlines()[0]
    r = cli("results", "--store", db, "export", "--csv", tmp_path / "x.csv")
    rows = list(csv.DictReader((tmp_path / "x.csv").open()))
    assert r.returncode == 0 and len(rows) == 200, r.stdout
    m = next(x for x in rows if x["measurement"] == "static_heading_rmse")
    assert (m["units"], m["high"], m["low"], m["verdict"]) == ("deg", "0.5", "", "PASS")
    r = cli("results", "--store", db, "show", "NOPE")
    assert r.returncode == 2 and "no runs of serial 'NOPE'" in r.stderr
    r = cli("results", "--store", tmp_path / "typo" / "r.sqlite", "show", "SN005")
    assert r.returncode == 2 and "no such results store" in r.stderr and not (tmp_path / "typo").exists()


@pytest.mark.slow
def test_since_and_until_mean_one_instant_however_it_is_spelled(tmp_path):
    db = _filled_store(tmp_path)                  # runs at 2026-12-13T08:00:00Z + i seconds, i = 0..39
    counts = set()
    for since, tz in (("2026-12-13T08:00:30Z", "UTC"), ("2026-12-13T09:00:30+01:00", "UTC"),
                      ("2026-12-13T09:00:30", "Europe/Berlin"), ("2026-12-13T03:00:30", "America/New_York")):
        r = cli("results", "--store", db, "list", "--since", since, env={"TZ": tz})
        assert r.returncode == 0, r.stderr
        counts.add(r.stdout.strip().splitlines()[-1])
    assert counts == {"10 run(s), newest first"}
    r = cli("results", "--store", db, "list", "--since", "2026-12-13T08:00:10Z", "--until", "2026-12-13T08:00:20Z")
    assert r.stdout.strip().endswith("10 run(s), newest first")
    r = cli("results", "--store", db, "list", "--until", "2026-12-12", env={"TZ": "UTC"})
    assert r.stdout.strip().endswith("0 run(s), newest first")
    r = cli("results", "--store", db, "list", "--until", "2026-12-13", env={"TZ": "UTC"})   # the whole day
    assert r.stdout.strip().endswith("40 run(s), newest first")
    for bad in ("foo", "2026-13-01", "yesterday"):
        r = cli("results", "--store", db, "list", "--since", bad)
        assert r.returncode == 2 and f"--since {bad!r}: not an ISO 8601 date or time" in r.stderr, r.stderr


def test_yield_counts_units_and_keeps_station_errors_apart(tmp_path):
    """A hand count: A FAILs then PASSes, B PASSes, C has a station ERROR then PASSes, D FAILs, E is
    only ever ABORTED. Units judged 4; first pass B and C (2/4); passed in the end A, B, C (3/4)."""
    s = SqliteStore(tmp_path / "r.sqlite")
    for i, (sn, v) in enumerate([("A", "FAIL"), ("B", "PASS"), ("C", "ERROR"), ("A", "PASS"), ("C", "PASS"),
                                 ("D", "FAIL"), ("E", "ABORTED")]):
        s.save(measured_hard_iron(make_record(i, f"SN-{sn}", v)))
    s.close()
    r = cli("results", "--store", tmp_path / "r.sqlite", "summary")
    assert "units judged (PASS or FAIL at least once): 4; first-pass yield 50.0 % (2/4); final yield 75.0 % (3/4)" \
        in r.stdout, r.stdout
    assert "station: 1 ERROR run(s), 1 ABORTED run(s) (not the units'; counted apart); 1 serial(s) never judged" \
        in r.stdout
    assert "hard-iron trend of ?: 4 unit(s); shown from 10" in r.stdout


def test_not_measured_is_apart_in_the_summary_the_pareto_and_the_report(tmp_path):
    """A dead-axis FAIL stopped in fit, beside a PASS: its untaken measurements are neither a bar of the
    Pareto nor failures in the summary, and the report counts them apart."""
    from compass_eol.results import line
    from compass_eol.results.report import write_report
    s = SqliteStore(tmp_path / "r.sqlite")
    dead = _untaken(1, "fit", cause=True)
    for m in dead.measurements[1:]:
        m["outcome"] = "NOT_MEASURED"
    s.save_many([make_record(0), dead])
    assert [(p["phase"], p["what"], p["count"]) for p in line.pareto(s, "2026-12-13", "2026-12-14")] == \
        [("fit", "magnetometer_axis_response", 1)]
    write_report(s.record("run-000001"), tmp_path / "dead.html")
    s.close()
    page = (tmp_path / "dead.html").read_text()
    assert '<tr class="NOT_MEASURED"><td>spectral_radius</td>' in page
    assert "0 passed, 1 failed, 2 not measured (the run stopped in fit before them" in page
    r = cli("results", "--store", tmp_path / "r.sqlite", "summary")
    assert "verdicts (production): PASS 1, FAIL 1, ERROR 0, ABORTED 0" in r.stdout, r.stdout
    assert "measurements of the FAIL runs: 1 failed, 2 not measured (the run stopped before them" in r.stdout


def test_summary_counts_golden_characterisation_and_engineering_runs_apart(tmp_path):
    """Four characterisation runs (a golden unit without a baseline, judged PASS or FAIL on the recipe's
    limits), a golden check and an engineering FAIL beside three production PASSes: none is a production
    verdict."""
    s = SqliteStore(tmp_path / "r.sqlite")
    for i, (v, mode) in enumerate([("PASS", "production")] * 3 + [("PASS", "golden")] * 3 + [
            ("FAIL", "golden"), ("GOLDEN-PASS", "golden"), ("FAIL", "engineering")]):
        rec = make_record(i, "G1" if mode == "golden" else None, v)
        rec.mode = mode
        s.save(rec)
    s.close()
    r = cli("results", "--store", tmp_path / "r.sqlite", "summary")
    assert "verdicts (production): PASS 3, FAIL 0, ERROR 0, ABORTED 0" in r.stdout, r.stdout
    assert "not in yield: 1 engineering run(s) (FAIL 1); 1 golden check(s) (GOLDEN-PASS 1); 4 characterisation " \
        "run(s) (PASS 3, FAIL 1); last golden check GOLDEN-PASS (G1" in r.stdout, r.stdout
    r = cli("results", "--store", tmp_path / "r.sqlite", "list")
    marks = [line.split()[2:4] for line in r.stdout.splitlines()[1:-1]]        # newest first
    assert marks == [["FAIL", "ENGINEERING"], ["GOLDEN-PASS", "ST-1"]] + [["FAIL", "CHARACTERISATION"]] + \
        [["PASS", "CHARACTERISATION"]] * 3 + [["PASS", "ST-1"]] * 3, r.stdout
    assert cli("results", "--store", tmp_path / "r.sqlite", "export", "--csv", tmp_path / "x.csv").returncode == 0
    rows = list(csv.DictReader((tmp_path / "x.csv").open()))
    assert [x["mode"] for x in rows if x["measurement"] == "static_heading_rmse"] == \
        ["production"] * 3 + ["characterisation"] * 4 + ["golden", "engineering"]


def test_a_closed_pipe_ends_a_query_quietly(tmp_path):
    db = tmp_path / "many.sqlite"
    s = SqliteStore(db)
    s.save_many([make_record(i) for i in range(3000)])          # ~300 KB of list: more than a pipe holds
    s.close()
    exe = [sys.executable, "-m", "compass_eol"]
    p = subprocess.Popen(exe + ["results", "--store", str(db), "list"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, cwd=ROOT)
    p.stdout.read(10)
    p.stdout.close()                                # `| head -c 10`
    err = p.stderr.read().decode()
    assert p.wait(60) == 0 and err == "", err


def test_report_of_a_record_without_data_files_still_renders(tmp_path):
    db = _filled_store(tmp_path)
    r = cli("results", "--store", db, "report", "SN003", "-o", tmp_path / "rep.html", "--json", tmp_path / "rep.json")
    assert r.returncode == 0, r.stderr
    html = (tmp_path / "rep.html").read_text()
    assert "SN003: PASS" in html and "static_heading_rmse" in html and "http" not in html.split("<body>")[1]
    assert json.loads((tmp_path / "rep.json").read_text())["serial"] == "SN003"


def test_every_record_text_is_escaped_in_the_report():
    """A record read back from a store is data from outside: nothing in it becomes markup."""
    from compass_eol.results.report import html_report
    evil = "<script>alert(1)</script>\"' onmouseover=x"
    doc = RunRecord(
        evil,
        evil,
        evil,
        evil,
        {"name": evil, "version": evil, "sha256": evil, "poses": [evil]},
        evil,
        operator=evil,
        verdict=evil,
        phase=evil,
        reason=evil,
        unit={"model": evil, "firmware": evil},
        measurements=[
            {"name": evil, "value": 1.0, "units": evil, "low": None, "high": 1.0, "outcome": evil, "limit": evil}
        ],
        params={"method": evil, "held": {"source": evil}},
        fits={evil: {"error": evil}},
        alignment={evil: evil},
        per_pose={evil: {"static": {"rmse_deg": evil}}},
        phases=[{"name": evil, "status": evil, "seconds": evil}],
        files={evil: {"path": evil, "sha256": evil}},
        safe_state_problems=[evil],
        alarms_cleared=[{"axis": evil, "code": evil, "text": evil}],
        problems=[evil],
    ).to_json()
    html = html_report(doc)
    assert "<script" not in html and evil not in html and "onmouseover=x" in html   # there, but as text
    assert html.count("&lt;script&gt;") >= 20


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _chromium(tmp_path, *args) -> subprocess.CompletedProcess:
    if CHROMIUM is None:
        require_service("headless Chromium is not installed (.ci/run installs Debian's chromium)")
    return subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                           "--disable-background-networking", "--disable-component-update", "--disable-sync",
                           f"--user-data-dir={tmp_path / 'profile'}", "--enable-logging=stderr", "--v=0", *args],
                          capture_output=True, text=True, timeout=120)


class _Dom:
    """Ids, links and text of the DOM Chromium built from a report (its --dump-dom)."""

    def __init__(self, markup: str):
        from html.parser import HTMLParser
        self.ids, self.hrefs, self.text, self.h2 = [], [], [], []
        dom, h2 = self, [False]

        class P(HTMLParser):
            def handle_starttag(self, tag, attrs):
                a = dict(attrs)
                if "id" in a:
                    dom.ids.append(a["id"])
                if tag == "a" and "href" in a:
                    dom.hrefs.append(a["href"])
                h2[0] = tag == "h2"

            def handle_data(self, data):
                dom.text.append(data)
                if h2[0]:
                    dom.h2.append(data)
                    h2[0] = False
        P().feed(markup)
        self.text = " ".join(self.text)


@pytest.mark.sim
@pytest.mark.slow
def test_run_report_renders_in_headless_chromium(tmp_path):
    """Two runs of one unit and a dead-axis unit: limits and legends are elements, each limit's doc is
    beside it, the history links resolve, a FAIL shows its raw data, a PASS prints on one A4 page."""
    run_station(tmp_path)
    res, *_ = run_station(tmp_path)
    html = res.report.read_text()
    assert "<script" not in html and "http" not in html.split("<svg", 1)[0]
    p = _chromium(tmp_path, "--dump-dom", res.report.as_uri())
    console = [ln for ln in p.stderr.splitlines() if "CONSOLE" in ln or "Failed to load resource" in ln
               or "net::ERR" in ln]
    assert p.returncode == 0 and not console, (p.stderr[-2000:], console)
    dom = _Dom(p.stdout)
    assert dom.ids.count("max-error-limit") == 2 and "rmse-band" in dom.ids and dom.ids.count("legend") >= 3
    assert "RMS of the unit's heading error while the turntable turns" in dom.text
    assert "+-RMSE" in dom.text and "(limit 2.5)" in dom.text and "max-error limit +-1.5 deg" in dom.text
    assert "Traceability" in dom.h2 and "calibrated 2026-05-15, due 2036-05-15" in dom.text      # stations/sim.toml
    assert "FIX-SIM-01" in dom.text
    assert "held before (factory" in dom.text                                   # a new simulated unit each run
    assert res.record.trace["station_config_sha256"] in dom.text
    links = [h for h in dom.hrefs if h.endswith("report.html")]
    target = (res.report.parent / links[0]).resolve()
    assert len(links) == 1 and target.exists() and target != res.report.resolve(), links   # the other run's
    pdf = tmp_path / "report.pdf"
    _chromium(tmp_path, "--no-pdf-header-footer", f"--print-to-pdf={pdf}", res.report.as_uri())
    import re
    assert len(re.findall(rb"/Type\s*/Page(?!s)", pdf.read_bytes())) == 1
    bad, *_ = run_station(tmp_path / "dead", unit_kind="dead_axis")
    assert bad.record.verdict == "FAIL"
    dom = _Dom(_chromium(tmp_path, "--dump-dom", bad.report.as_uri()).stdout)
    assert "Raw data" in dom.h2 and "expected from the reference" in dom.text, dom.h2


class _Cut:
    """Progress hook: take the line database down when the run enters a phase."""

    def __init__(self, proxy, phase):
        from compass_eol.stations.progress import Progress
        self.p = Progress(stream=open("/dev/null", "w"), live=False)
        self.proxy, self.phase = proxy, phase

    def __getattr__(self, k):
        return getattr(self.p, k)

    def say(self, phase, detail=""):
        if phase == self.phase:
            self.proxy.down()
        self.p.say(phase, detail)


@pytest.mark.sim
def test_station_keeps_working_when_the_line_database_goes_away(tmp_path, pg_url):
    url, _ = pg_url
    proxy = TcpProxy()
    proxy.up()
    res, *_ = run_station(tmp_path, line_store=proxy.url(url), progress=lambda s: _Cut(proxy, "fit"))
    assert res.record.verdict == "PASS"
    local = SqliteStore(tmp_path / "data" / "results.sqlite")
    assert local.pending() == [res.record.run_id]
    line = PostgresStore(url)
    assert line.record(res.record.run_id)["verdict"] == "INCOMPLETE"     # what it got before the cut
    local.close()
    proxy.up()
    station = tmp_path / "station.toml"
    station.write_text(STATION.read_text().replace('data_dir = "data"', f'data_dir = "{tmp_path / "data"}"\n'
                                                   f'line_store = "{proxy.url(url)}"'))
    r = cli("results", "--station", station, "sync")
    assert r.returncode == 0 and "uploaded 1 run(s); 0 still pending" in r.stdout, r.stdout + r.stderr
    assert line.record(res.record.run_id)["verdict"] == "PASS" and line.count() == 1
    r = cli("results", "--station", station, "--line", "show", res.record.serial)
    assert r.returncode == 0 and "1 run(s)" in r.stdout and "latest verdict: PASS" in r.stdout
    line.close()
    proxy.down()


@pytest.mark.sim
def test_a_report_rebuilt_from_the_line_database_elsewhere_is_the_stations(tmp_path, pg_url):
    """The data folder gone (another machine of the line): the report from PostgreSQL has the same plots."""
    import re
    url, _ = pg_url
    res, *_ = run_station(tmp_path, line_store=url)
    assert res.record.verdict == "PASS"
    station_html = res.report.read_text()
    shutil.move(tmp_path / "data", tmp_path / "gone")
    out = tmp_path / "elsewhere" / "report.html"
    r = cli("results", "--store", url, "report", res.record.serial, "-o", out)
    assert r.returncode == 0, r.stderr
    rebuilt = out.read_text()
    svgs = [re.findall(r"<svg.*?</svg>", h, re.S) for h in (station_html, rebuilt)]
    assert len(svgs[0]) == 2 and svgs[0] == svgs[1]             # calibration and verification, byte for byte
    assert "not plotted" not in rebuilt
    size = len(json.dumps(PostgresStore(url).record(res.record.run_id)["series"]))
    assert size < 400_000, size                                 # the bound docs/results.md gives per run


def test_a_progress_row_leaves_the_plot_series_to_the_final_one():
    """Eight units' progress rows at every phase copied every series (tens of ms each, on the event loop):
    a row in progress carries none, the final row all, and the record itself keeps them."""
    from compass_eol.stations.runstore import INCOMPLETE, store_doc
    rec = make_record(1)
    rec.series = {"calibration": {"pose": [0] * 1000, "after_deg": [0.1] * 1000}}
    rec.phase_now = "verification"
    doc = store_doc(rec, False)
    assert doc["series"] == {} and doc["verdict"] == INCOMPLETE and doc["phase"] == "verification"
    assert store_doc(rec, True)["series"] == rec.series and len(rec.series["calibration"]["pose"]) == 1000


def test_a_reports_figures_are_svg_elements_escaped_and_clipped_each_in_its_own_figure_without_matplotlib():
    """The unit report's figures are drawn without matplotlib (whose import and figures cost 1.3 CPU-s a
    run): names from the recipe are escaped, each figure clips its panels by ids of its own, and a cloud of
    points is one element."""
    code = """
import sys, re
from compass_eol.results.plots import calibration_plot, verification_plot
series = {"pose": [0, 0, 1, 1], "segment": ["static", "dynamic"] * 2, "ref_heading": [10.0, 200.0, 30.0, 300.0],
          "before_deg": [5.0, -7.0, 2.0, float("nan")], "after_deg": [0.1, -0.2, 0.05, 0.0], "method": "dynamic"}
cal = calibration_plot(series, ["<level>", "tilted & rolled"])
ver = verification_plot({**series, "error_deg": [0.1, -0.2, 0.3, 0.0], "pose_names": ["a", "b"]},
                        [{"name": "static_heading_max_error", "high": 1.5}])
assert "matplotlib" not in sys.modules
assert "&lt;level&gt;" in cal and "<level>" not in cal and "tilted &amp; rolled" in cal
clips = [set(re.findall(r"clipPath id='([^']+)'", s)) for s in (cal, ver)]
assert len(clips[0]) == len(clips[1]) == 4 and not clips[0] & clips[1]
assert ver.count("id='max-error-limit'") == 4 and ver.count("id='legend'") == 4
assert cal.count("stroke-linecap='round'") == 2 * 4          # before and after, one path each, per panel
print("ok")
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.stdout.strip() == "ok", p.stderr


def test_round_ticks_are_one_two_or_five_times_a_power_of_ten_inside_the_range():
    from compass_eol.results.svgfigure import nice_ticks
    assert nice_ticks(0.0, 360.0, 5) == [0, 100, 200, 300]
    assert nice_ticks(-1.62, 1.62) == [-1.0, 0.0, 1.0]
    assert nice_ticks(-0.35, 0.35) == [-0.2, 0.0, 0.2]
    assert nice_ticks(1.1, 9.3, 8) == [2.0, 4.0, 6.0, 8.0]
    assert nice_ticks(2.0, 2.0) == [2.0]
