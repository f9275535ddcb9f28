"""The record at a third of its size (issue 34, 6): runs.record_z packed with the store's record codec, and a
schema-7 store (records as text) migrated to it on SQLite and PostgreSQL with every record read as before."""

from __future__ import annotations

import hashlib
import json
import zlib

import pytest

from compass_eol.results import store as st
from compass_eol.results.record_zdict import ZDICT

from .helpers import assert_series_within_steps, make_record, old_schema_store, run_station

#: The schema-7 tables: today's, the runs without the two columns schema 8 added.
V7_TABLES = [t.replace(",\n        record_codec TEXT,\n        record_z {blob})", ")") for t in st.TABLES]
#: More runs than a batch of the migration (200).
N_RUNS = 450


def _doc(i: int) -> dict:
    rec = make_record(i, verdict=("PASS", "FAIL", "ERROR")[i % 3], static=0.1 + i / 1000)
    rec.operator = "Zoë Ångström"              # not ASCII
    rec.problems = [f"line database down; run {i} spooled"] if i % 7 == 0 else []
    doc = rec.to_json()
    doc["series"] = {"raw": {"t": [0.0, 0.01 * i], "heading": [-0.0, 1e-17, i / 3]}} if i % 2 else {}
    return doc


def _write_v7(cur, ph: str, real: str, blob: str, docs: list[dict]) -> None:
    """The tables and rows as schema 7's _save wrote them: the record as text, its series apart."""
    for t in V7_TABLES:
        cur.execute(t.format(real=real, blob=blob, measurements_key=",\n        PRIMARY KEY (run_id, name)"))
    cur.execute(f"INSERT INTO schema_version VALUES ({ph})", (7,))
    cols = st.RUN_COLUMNS[:-2]
    for doc in docs:
        kept = {**doc, "series": None}
        r = doc["recipe"]
        cur.execute(f"INSERT INTO runs ({', '.join(cols)}) VALUES ({', '.join([ph] * len(cols))})",
                    (doc["run_id"], doc["serial"], doc["station_id"], doc["operator"], r["name"], r["version"],
                     r["sha256"], doc["started_utc"], doc["ended_utc"], doc["verdict"], None, None,
                     json.dumps(kept, default=str), "production", None))
        for m in doc["measurements"]:
            cur.execute(f"INSERT INTO measurements VALUES ({', '.join([ph] * 7)})",
                        (doc["run_id"], m["name"], m["value"], m["units"], m["low"], m["high"], m["outcome"]))
        if doc["series"]:
            cur.execute(f"INSERT INTO run_series VALUES ({ph}, {ph}, {ph})",
                        (doc["run_id"], "zlib-json", zlib.compress(json.dumps(doc["series"]).encode())))


def _schema_7(kind: str, tmp_path, request):
    """A schema-7 store of N_RUNS runs (and a function opening it with today's code), and the records it
    reads as schema 7 read them (the record's text, its series put back)."""
    docs = [_doc(i) for i in range(1, N_RUNS + 1)]
    return old_schema_store(kind, tmp_path, request, _write_v7, docs, "v7.sqlite"), docs


@pytest.mark.parametrize("kind", ["sqlite", "postgresql"])
def test_a_schema_7_store_is_migrated_to_packed_records_each_read_as_before(kind, tmp_path, request):
    opened, docs = _schema_7(kind, tmp_path, request)
    s = opened()                                           # migrates 7 -> 8 (and on to 9: series requantised)
    try:
        assert s._rows("SELECT version FROM schema_version")[0][0] == st.SCHEMA_VERSION == 9
        left = s._rows("SELECT COUNT(*) FROM runs WHERE record <> '' OR record_codec IS NULL OR record_codec <> ?",
                       (st.RECORD_CODEC,))
        assert left[0][0] == 0                             # every record packed, none left as text
        for doc in docs:
            got = s.record(doc["run_id"])
            assert {**got, "series": None} == {**doc, "series": None} and list(got) == list(doc)   # keys in order
            assert_series_within_steps(got["series"], doc["series"])       # schema 9 rounds them to their steps
        assert json.dumps(s.records(series=False), default=str) == json.dumps(
            [{**d, "series": {}} for d in sorted(docs, key=lambda d: (d["started_utc"], d["run_id"]))], default=str)
        assert s.history_dirs("SN00001")[0]["run_dir"] == docs[0]["run_dir"]
        s.save(make_record(N_RUNS + 1))                    # a new run, packed as it is written
        assert s.record(f"run-{N_RUNS + 1:06d}") == make_record(N_RUNS + 1).to_json()
    finally:
        s.close()


def test_the_record_codec_is_lossless_smaller_and_its_dictionary_frozen():
    doc = _doc(3)
    packed = st.pack_record(doc)
    assert st.record_doc("", st.RECORD_CODEC, packed) == json.loads(json.dumps(doc, default=str))
    assert len(packed) < len(json.dumps(doc)) / 3
    assert st.record_doc(json.dumps(doc), None, None) == doc           # a row from before schema 8
    with pytest.raises(st.StoreError, match="cannot read"):
        st.record_doc("", "zstd-json", packed)
    # records packed with it are read with it: the dictionary never changes (a new one is a new codec)
    assert hashlib.sha256(ZDICT).hexdigest() == "6f41f1f9498b456d272a5e634c2a14d9009092bbc2c2f047f562337404d5173e"


@pytest.mark.sim
@pytest.mark.slow
def test_a_run_the_line_database_never_took_says_in_its_record_it_was_spooled(tmp_path, pg_url):
    """Issue 34, 5: the line's events in the record's problems, so its report shows a run that was spooled."""
    from .pg import TcpProxy
    url, _ = pg_url
    proxy = TcpProxy()                          # never up: the line database is unreachable
    res, *_ = run_station(tmp_path, line_store=proxy.url(url))
    assert res.record.verdict == "PASS"
    spooled = [p for p in res.record.problems if "spooled" in p]
    assert spooled and "line database" in spooled[0] and "sync" in spooled[0], res.record.problems
    on_disk = json.loads(next((tmp_path / "data").glob("*/*/record.json")).read_text())
    assert spooled[0] in on_disk["problems"]
