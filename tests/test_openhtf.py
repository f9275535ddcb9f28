"""`results export --openhtf`: one OpenHTF-style test record per run, with the structure OpenHTF's JSON output
has, round-tripping the measurements and the outcome of a stored run."""

from __future__ import annotations

import json

from compass_eol.cli import main
from compass_eol.results.openhtf import from_openhtf

from .test_results import make_record

PHASE_KEYS = {"name", "start_time_millis", "end_time_millis", "outcome", "measurements", "attachments"}
MEASUREMENT_KEYS = {"name", "measured_value", "outcome", "validators", "units"}


def test_an_exported_openhtf_record_has_openhtfs_structure_and_round_trips_the_run(tmp_path, capsys):
    from compass_eol.results.store import SqliteStore
    db = tmp_path / "r.sqlite"
    s = SqliteStore(db)
    recs = [make_record(1, "SN1", "PASS"), make_record(2, "SN2", "FAIL")]
    for r in recs:
        s.save(r)
    s.close()
    out = tmp_path / "htf"
    assert main(["results", "--store", str(db), "export", "--openhtf", str(out)]) == 0
    assert "2 OpenHTF record(s) of 2 run(s)" in capsys.readouterr().err
    for r in recs:
        doc = r.to_json() if hasattr(r, "to_json") else r
        rec = json.loads((out / f"{doc['run_id']}.json").read_text())
        assert rec["dut_id"] == doc["serial"] and rec["outcome"] == doc["verdict"]
        assert isinstance(rec["start_time_millis"], int) and rec["end_time_millis"] >= rec["start_time_millis"]
        assert all(PHASE_KEYS <= set(p) for p in rec["phases"]) and rec["phases"]
        ms = [m for p in rec["phases"] for m in p["measurements"].values()]
        assert ms and all(MEASUREMENT_KEYS <= set(m) for m in ms)
        outcome, values = from_openhtf(rec)
        assert outcome == doc["verdict"]
        assert values == {m["name"]: (m["value"], m["outcome"] or "PASS") for m in doc["measurements"]}
        limited = next(m for m in ms if m["name"] == "static_heading_rmse")
        assert limited["validators"] == ["x <= 0.5"] and limited["units"]["name"] == "deg"
    (tmp_path / "file").write_text("")
    assert main(["results", "--store", str(db), "export", "--openhtf", str(tmp_path / "file")]) == 2
    assert "not a directory" in capsys.readouterr().err


def test_a_shifts_runs_export_as_junit_xml_one_suite_per_station_with_failures_errors_and_skips(tmp_path, capsys):
    import xml.etree.ElementTree as ET

    from compass_eol.results.store import SqliteStore
    db = tmp_path / "r.sqlite"
    s = SqliteStore(db)
    runs = [make_record(1, "SN1", "PASS"), make_record(2, "SN2", "FAIL", static=0.9),
            make_record(3, "SN3", "ERROR", station="ST-2"), make_record(4, "SN4", "ABORTED", station="ST-2"),
            make_record(90, "SN5", "PASS")]                 # 08:01:30, after the window
    runs[2].phase, runs[2].reason = "turn", "axis turntable stalled"
    for r in runs:
        s.save(r)
    s.close()
    assert main(["results", "--store", str(db), "export", "--junit", "-", "--since", "2026-12-13T08:00:00Z",
                 "--until", "2026-12-13T08:01:00Z"]) == 0
    out = capsys.readouterr()
    root = ET.fromstring(out.out)
    assert "4 run(s) -> - (JUnit XML)" in out.err
    assert root.tag == "testsuites" and (root.get("tests"), root.get("failures"), root.get("errors"),
                                         root.get("skipped")) == ("4", "1", "1", "1")
    suites = {s.get("name"): s for s in root.findall("testsuite")}
    assert set(suites) == {"ST-1", "ST-2"} and suites["ST-1"].get("tests") == "2"
    cases = {c.find("properties/property[@name='serial']").get("value"): c for c in root.iter("testcase")}
    assert cases["SN2"].find("failure").text == "static_heading_rmse"
    assert cases["SN3"].find("error").get("message") == "turn: axis turntable stalled"
    assert cases["SN4"].find("skipped") is not None and cases["SN1"].find("failure") is None
    assert cases["SN1"].find("properties/property[@name='measurement.static_heading_rmse']").get("value") \
        == "0.2 deg PASS"
