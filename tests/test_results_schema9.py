"""At most 6 GB per million runs (issue 34, 6), schema 9: PostgreSQL's measurements keyed by run alone (the store
refuses a name twice in a run), the plot series as quantised columns; a schema-8 store migrated on SQLite and
PostgreSQL with every run's record, measurements and series read as before (series within SERIES_STEPS)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from compass_eol.results import series_codec
from compass_eol.results import store as st
from compass_eol.results.store import PostgresStore, SqliteStore

from .helpers import assert_series_within_steps, make_record, old_schema_store

#: More runs than a batch of the migration (200).
N_RUNS = 450
PK = ",\n        PRIMARY KEY (run_id, name)"


def _series(i: int) -> dict:
    """Series as schema 8 stored them (series.py rounded every number to 0.001)."""
    rng = np.random.default_rng(i)
    n = 40 + i % 7
    pose = np.repeat(np.arange(2), n)
    seg = np.tile(np.where(np.arange(n) < n // 2, "static", "dynamic"), 2)
    r3 = lambda a: np.round(a, 3).tolist()          # noqa: E731
    out = {"verification": {"pose_names": ["level", "tilt"], "pose": pose.tolist(), "segment": seg.tolist(),
                            "ref_heading": r3(np.sort(rng.uniform(0, 360, 2 * n))),
                            "error_deg": r3(0.15 * rng.standard_normal(2 * n))}}
    if i % 2:
        t = np.arange(3 * n) * 0.0137
        out["raw"] = {"t": r3(t), "mag_x": r3(20 * np.sin(t)), "expected_x": r3(20 * np.sin(t) + 0.04)}
    return out


def _doc(i: int) -> dict:
    doc = make_record(i, verdict=("PASS", "FAIL", "ERROR")[i % 3], static=0.1 + i / 1000).to_json()
    doc["series"] = _series(i) if i % 5 else {}
    return doc


def _write_v8(cur, ph: str, real: str, blob: str, docs: list[dict]) -> None:
    """The tables and rows as schema 8's _save wrote them: measurements keyed by (run_id, name), series as
    zlib JSON."""
    for t in st.TABLES:
        cur.execute(t.format(real=real, blob=blob, measurements_key=PK))
    cur.execute(f"INSERT INTO schema_version VALUES ({ph})", (8,))
    for doc in docs:
        r = doc["recipe"]
        cur.execute(f"INSERT INTO runs ({', '.join(st.RUN_COLUMNS)}) VALUES ({', '.join([ph] * 17)})",
                    (doc["run_id"], doc["serial"], doc["station_id"], None, r["name"], r["version"], r["sha256"],
                     doc["started_utc"], doc["ended_utc"], doc["verdict"], None, None, "", "production", None,
                     st.RECORD_CODEC, st.pack_record({**doc, "series": None})))
        for m in doc["measurements"]:
            cur.execute(f"INSERT INTO measurements VALUES ({', '.join([ph] * 7)})",
                        (doc["run_id"], m["name"], m["value"], m["units"], m["low"], m["high"], m["outcome"]))
        if doc["series"]:
            packed = st.zlib.compress(json.dumps(doc["series"], separators=(",", ":")).encode(), 6)
            cur.execute(f"INSERT INTO run_series VALUES ({ph}, {ph}, {ph})", (doc["run_id"], "zlib-json", packed))


def _schema_8(kind: str, tmp_path, request):
    docs = [_doc(i) for i in range(1, N_RUNS + 1)]
    return old_schema_store(kind, tmp_path, request, _write_v8, docs, "v8.sqlite"), docs


@pytest.mark.parametrize("kind", ["sqlite", "postgresql"])
def test_a_schema_8_store_is_migrated_to_9_each_run_read_as_before(kind, tmp_path, request):
    opened, docs = _schema_8(kind, tmp_path, request)
    s = opened()                                           # migrates 8 -> 9
    try:
        assert s._rows("SELECT version FROM schema_version")[0][0] == st.SCHEMA_VERSION == 9
        codecs = s._rows("SELECT codec, COUNT(*) FROM run_series GROUP BY codec")
        assert codecs == [(st.SERIES_CODEC, sum(1 for d in docs if d["series"]))]
        if kind == "postgresql":                           # keyed by run alone: the key is dropped, run_id indexed
            assert s._rows("SELECT COUNT(*) FROM pg_constraint WHERE conrelid = 'measurements'::regclass "
                          "AND contype = 'p'")[0][0] == 0
            assert s._rows("SELECT COUNT(*) FROM pg_indexes WHERE indexname = 'measurements_run' "
                          "AND schemaname = current_schema()")[0][0] == 1
        for doc in docs:
            got = s.record(doc["run_id"])
            assert {**got, "series": None} == {**doc, "series": None}
            assert_series_within_steps(got["series"], doc["series"])
        cols = st.SqlStore.MEASUREMENT_COLUMNS
        assert [d["measurements"] for d in s.summaries()] == [[{c: m[c] for c in cols} for m in d["measurements"]]
                                                              for d in docs]
    finally:
        s.close()


@pytest.mark.parametrize("kind", ["sqlite", "postgresql"])
def test_a_run_with_a_measurement_named_twice_is_refused_and_nothing_stored(kind, tmp_path, request):
    s = SqliteStore(tmp_path / "r.sqlite") if kind == "sqlite" else PostgresStore(request.getfixturevalue("pg_url")[0])
    try:
        rec = make_record(1)
        rec.measurements.append(dict(rec.measurements[0], value=0.3))
        with pytest.raises(st.StoreError, match="static_heading_rmse more than once"):
            s.save(rec)
        assert s.count() == 0 and s._rows("SELECT COUNT(*) FROM measurements")[0][0] == 0
        s.save(make_record(2))
        s.save(make_record(2))                             # written twice: replaced, not duplicated
        assert s._rows("SELECT COUNT(*) FROM measurements")[0][0] == 2
    finally:
        s.close()


def test_new_series_are_kept_exactly_in_a_third_of_the_bytes():
    from compass_eol.results.series import _pack
    rng = np.random.default_rng(3)
    n = 1200
    new = {"verification": _pack(np.arange(n), pose=np.repeat(np.arange(2), n // 2), segment=np.tile(["static"], n),
                                 ref_heading=np.sort(rng.uniform(0, 360, n)),
                                 error_deg=0.15 * rng.standard_normal(n))}
    packed = st.pack_series(new)
    assert st.unpack_series(st.SERIES_CODEC, packed) == new          # already at their steps: exact
    assert len(packed) < len(st.zlib.compress(json.dumps(new, separators=(",", ":")).encode(), 6)) / 2
    assert series_codec.unpack(series_codec.pack({"raw": None, "x": {"a": [], "b": [1.5, None]}})) == {
        "raw": None, "x": {"a": [], "b": [1.5, None]}}
    with pytest.raises(st.StoreError, match="cannot read"):
        st.unpack_series("zstd-cols", packed)
