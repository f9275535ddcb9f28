"""`results export --openhtf`: one OpenHTF-style test record per run, with the structure OpenHTF's JSON output
has, round-tripping the measurements and the outcome of a stored run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from compass_eol.cli import main
from compass_eol.results.openhtf import from_openhtf

from .helpers import make_record, run_station

PHASE_KEYS = {"name", "start_time_millis", "end_time_millis", "outcome", "measurements", "attachments"}
MEASUREMENT_KEYS = {"name", "measured_value", "outcome"}


def _two_runs(tmp_path):
    """An SQLite store of two runs (a PASS and a FAIL), and their records."""
    from compass_eol.results.store import SqliteStore
    db = tmp_path / "r.sqlite"
    s = SqliteStore(db)
    recs = [make_record(1, "SN1", "PASS"), make_record(2, "SN2", "FAIL")]
    for r in recs:
        s.save(r)
    s.close()
    return db, recs


def test_an_exported_openhtf_record_has_openhtfs_structure_and_round_trips_the_run(tmp_path, capsys):
    db, recs = _two_runs(tmp_path)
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
        assert limited["validators"] == ["x <= 0.5"]
        assert limited["units"] == {"name": "degree [unit of angle]", "code": "DD", "suffix": "\u00b0"}
    (tmp_path / "file").write_text("")
    assert main(["results", "--store", str(db), "export", "--openhtf", str(tmp_path / "file")]) == 2
    assert "not a directory" in capsys.readouterr().err


def _window(tmp_path, capsys) -> str:
    """A window of a PASS, a FAIL (with a measurement the run did not reach), an ERROR and an ABORTED, on two
    stations, and a PASS after the window, exported as JUnit XML."""
    from compass_eol.results.store import SqliteStore
    db = tmp_path / "r.sqlite"
    s = SqliteStore(db)
    runs = [make_record(1, "SN1", "PASS"), make_record(2, "SN2", "FAIL", static=0.9),
            make_record(3, "SN3", "ERROR", station="ST-2"), make_record(4, "SN4", "ABORTED", station="ST-2"),
            make_record(90, "SN5", "PASS")]                 # 08:01:30, after the window
    runs[1].measurements.append({"name": "dynamic_heading_rmse", "value": None, "units": "deg", "low": None,
                                 "high": 1.0, "outcome": "NOT_MEASURED", "limit": "x <= 1 deg"})
    runs[2].phase, runs[2].reason = "turn", "axis turntable stalled"
    runs[3].phase, runs[3].reason = "calibration", "interrupted by the operator"
    for r in runs:
        s.save(r)
    s.close()
    assert main(["results", "--store", str(db), "export", "--junit", "-", "--since", "2026-12-13T08:00:00Z",
                 "--until", "2026-12-13T08:01:00Z"]) == 0
    out = capsys.readouterr()
    assert "4 run(s) -> - (JUnit XML)" in out.err
    return out.out


@pytest.mark.parametrize("xsd", ["junit-10.xsd", "junit-10-2014.xsd"])     # both revisions of Jenkins' schema
def test_a_windows_junit_xml_validates_against_jenkins_junit_10_xsd(tmp_path, capsys, xsd):
    import xmlschema
    schema = xmlschema.XMLSchema(str(Path(__file__).parent / "schemas" / xsd))
    text = _window(tmp_path, capsys)
    schema.validate(text)                                   # raises, naming the element, if it is not valid
    if xsd != "junit-10.xsd":
        return
    # what Jenkins' junit-10.xsd refused in the old form, for the record (the 2014 revision allowed some)
    for bad in ('<testsuites name="x" skipped="1" />',
                '<testsuites><testsuite name="s" tests="1" failures="0" errors="0"><testcase name="c" '
                'timestamp="t" /></testsuite></testsuites>',
                '<testsuites><testsuite name="s" tests="1" failures="0" errors="0"><testcase name="c">'
                '<properties /></testcase></testsuite></testsuites>'):
        assert not schema.is_valid(bad)


def test_a_shifts_runs_export_as_junit_xml_that_junitparser_reads(tmp_path, capsys):
    import junitparser
    xml = junitparser.JUnitXml.fromstring(_window(tmp_path, capsys))
    suites = {s.name: s for s in xml}
    assert set(suites) == {"ST-1", "ST-2"} and (xml.tests, xml.failures, xml.errors) == (4, 1, 1)
    assert (suites["ST-1"].tests, suites["ST-2"].errors, suites["ST-2"].skipped) == (2, 1, 1)
    props = {p.name: p.value for s in xml for p in s.properties()}
    cases = {props[f"{c.name.split()[1]}.serial"]: c for s in xml for c in s}
    fail = cases["SN2"].result[0]
    assert isinstance(fail, junitparser.Failure) and fail.text.splitlines() == [
        "static_heading_rmse", "not measured: dynamic_heading_rmse"]           # not a failure of its own
    assert props["run-000002.measurement.dynamic_heading_rmse"] == "deg NOT_MEASURED"
    assert props["run-000001.measurement.static_heading_rmse"] == "0.2 deg PASS"
    assert isinstance(cases["SN3"].result[0], junitparser.Error)
    assert cases["SN3"].result[0].message == "turn: axis turntable stalled"
    assert isinstance(cases["SN4"].result[0], junitparser.Skipped) and cases["SN1"].result == []
    assert "measurement.static_heading_rmse = 0.2 deg PASS" in cases["SN1"].system_out


# -- the export against a real OpenHTF record ---------------------------------------------------
def _m(name, value, units, outcome, low=None, high=None, doc=""):
    return {"name": name, "value": value, "units": units, "low": low, "high": high, "outcome": outcome,
            "limit": "", "doc": doc}


STEPS = ("self-check", "home", "calibration", "fit", "write-back", "verification")


def failed_in_verification():
    rec = make_record(7, "SN-V", "FAIL")
    rec.phases = [{"name": n, "status": "done", "seconds": 1.25} for n in STEPS] + \
        [{"name": "record", "status": "done", "seconds": 0.1}]
    rec.measurements = [_m("spectral_radius", 0.4, "", "PASS", high=0.9),
                        _m("fit_residual_rms", 1.5, "uT", ""), _m("stream_delay", 12.0, "ms", ""),
                        _m("static_heading_rmse", 0.9, "deg", "FAIL", high=0.5, doc="after write-back"),
                        _m("dynamic_heading_rmse", 0.3, "deg", "PASS", low=0.0, high=1.0)]
    rec.reason = "static_heading_rmse = 0.9 deg (limit x <= 0.5 deg)"
    rec.ended_utc = "2026-12-13T08:00:14+00:00"     # to the second: 7.6 s of phases from 08:00:07 end after it
    return rec


def failed_in_fit():
    """A dead axis stopped in the fit: the fit's and the verification's limits NOT_MEASURED."""
    rec = make_record(8, "SN-F", "FAIL")
    rec.phases = [{"name": n, "status": "done", "seconds": 2.0} for n in STEPS[:3]] + \
        [{"name": "fit", "status": "fail", "seconds": 0.5, "reason": "magnetometer axis z dead"},
         {"name": "record", "status": "done", "seconds": 0.1}]
    rec.phase, rec.reason = "fit", "magnetometer axis z dead"
    rec.measurements = [_m("magnetometer_axis_response", 0.01, "", "FAIL", low=0.5),
                        _m("spectral_radius", None, "", "NOT_MEASURED", high=0.9),
                        _m("static_heading_rmse", None, "deg", "NOT_MEASURED", high=0.5),
                        _m("dynamic_heading_rmse", None, "deg", "NOT_MEASURED", high=1.0),
                        _m("static_heading_max_error", None, "deg", "NOT_MEASURED", high=2.0)]
    return rec


def real_openhtf_record(doc: dict, path) -> dict:
    """What OpenHTF itself writes (json_factory) for a test whose phases take the same measurements: each
    phase declares its measurements with their limits and units and sets those the run took; a phase the
    run never reached returns SKIP."""
    import openhtf as htf
    from openhtf.output.callbacks import json_factory
    from openhtf.util import units

    from compass_eol.stations.slots import PHASES
    unit_of = {"deg": units.DEGREE_UNIT_OF_ANGLE, "uT": units.MICROTESLA, "ms": units.MILLISECOND}

    def phase_of(name: str) -> str:           # the phase that declares it takes it; the fit every other
        return "verification" if name in PHASES["verification"].measures else "fit"
    ran = {p["name"] for p in doc["phases"]}
    names = [p["name"] for p in doc["phases"]]
    order = {n: i for i, n in enumerate(STEPS)}   # the station's phases, then its own (safe state, record)
    for m in doc["measurements"]:               # a phase the run never reached, in its place
        if (p := phase_of(m["name"])) not in names:
            names.insert(next(i for i, n in enumerate(names) if order.get(n, len(STEPS)) > order[p]), p)

    def declared(m):
        d = htf.Measurement(m["name"])
        if m["low"] is not None or m["high"] is not None:
            d = d.in_range(minimum=m["low"], maximum=m["high"])
        if m["units"]:
            d = d.with_units(unit_of[m["units"]])
        return d.doc(m["doc"]) if m["doc"] else d

    def make(name):
        mine = [m for m in doc["measurements"] if phase_of(m["name"]) == name]

        @htf.measures(*[declared(m) for m in mine])
        def phase(test):
            test.test_record.dut_id = doc["serial"]
            if name not in ran:
                return htf.PhaseResult.SKIP
            for m in mine:
                if m["value"] is not None:
                    test.measurements[m["name"]] = m["value"]
        return htf.PhaseOptions(name=name)(phase)
    test = htf.Test(*[make(n) for n in names], test_name=doc["recipe"]["name"],
                    test_version=doc["recipe"]["version"])
    test.add_output_callbacks(json_factory.OutputToJSON(str(path)))
    test.execute()
    return json.loads(path.read_text())


#: Where OpenHTF's record holds free-form maps (ours adds the run's own keys) or its own log lines.
OPEN = {"metadata", "metadata.config", "log_records"}


def same_keys(ours, theirs, where: str = "") -> list[str]:
    """Every place the two records' keys differ (a dict's keys, a list's length), recursively."""
    if where == "log_records":
        return [] if isinstance(ours, list) else [f"{where}: {ours!r}"]
    if where in OPEN or where.endswith(".options"):
        return [] if isinstance(ours, dict) and set(theirs) <= set(ours) else [f"{where}: {ours!r}"]
    if isinstance(theirs, dict):
        if not isinstance(ours, dict) or set(ours) != set(theirs):
            return [f"{where}: ours {sorted(ours) if isinstance(ours, dict) else ours!r}, OpenHTF's {sorted(theirs)}"]
        return [d for k in theirs for d in same_keys(ours[k], theirs[k], f"{where}.{k}".lstrip("."))]
    if isinstance(theirs, list) and where.endswith("phases"):
        if len(ours) != len(theirs):
            return [f"{where}: {len(ours)} phases, OpenHTF's {len(theirs)}"]
        return [d for i, (a, b) in enumerate(zip(ours, theirs, strict=True)) for d in same_keys(a, b, f"{where}[{i}]")]
    return []


def test_the_openhtf_export_of_a_fail_in_verification_and_in_fit_is_a_real_openhtf_records_structure(tmp_path):
    from compass_eol.results.openhtf import to_openhtf
    for rec in (failed_in_verification(), failed_in_fit()):
        doc = rec.to_json()
        ours = to_openhtf(doc)
        theirs = real_openhtf_record(doc, tmp_path / f"{doc['run_id']}.json")
        theirs["phases"] = [p for p in theirs["phases"] if p["name"] != "trigger_phase"]
        assert same_keys(ours, theirs) == []
        assert ours["outcome"] == theirs["outcome"] == "FAIL"
        assert ours["outcome_details"] == theirs["outcome_details"] == []
        assert ours["metadata"]["test_version"] == theirs["metadata"]["test_version"] == "1.0.0"
        assert [(p["name"], p["outcome"], p["result"], p["marginal"]) for p in ours["phases"]] == \
            [(p["name"], p["outcome"], p["result"], p["marginal"]) for p in theirs["phases"]]
        assert [p["measurements"] for p in ours["phases"]] == [p["measurements"] for p in theirs["phases"]]
        ends = [(p["start_time_millis"], p["end_time_millis"]) for p in ours["phases"]]
        assert ours["start_time_millis"] <= ends[0][0] and ends[-1][1] <= ours["end_time_millis"]
        assert all(a <= b for a, b in ends) and all(e <= s for (_, e), (s, _) in zip(ends, ends[1:], strict=False))
    fit = {m["name"]: m for p in ours["phases"] for m in p["measurements"].values()}
    assert {n for n, m in fit.items() if m["outcome"] == "UNSET"} == {
        "spectral_radius", "static_heading_rmse", "dynamic_heading_rmse", "static_heading_max_error"}
    assert all("measured_value" not in m for m in fit.values() if m["outcome"] == "UNSET")


def test_an_error_and_an_abort_say_why_as_openhtf_does():
    from compass_eol.results.openhtf import to_openhtf
    err, ab = make_record(9, "SN-E", "ERROR"), make_record(10, "SN-A", "ABORTED")
    err.phase, err.reason = "home", "internal error: KeyError: 'x'"
    ab.phase, ab.reason = "calibration", "interrupted by the operator"
    assert to_openhtf(err.to_json())["outcome_details"] == [{"code": "KeyError",
                                                            "description": "home: internal error: KeyError: 'x'"}]
    assert to_openhtf(ab.to_json())["outcome_details"] == [{"code": "ABORTED", "description":
                                                           "calibration: interrupted by the operator"}]


@pytest.mark.sim
@pytest.mark.slow
def test_a_real_dead_axis_run_exports_the_same_to_openhtf_and_junit(tmp_path):
    """A simulated unit with a dead axis, stopped in the fit: its untaken measurements are UNSET in the OpenHTF
    record (matching a real OpenHTF record of them key for key) and never failures in JUnit, which names the
    same failed measurement as OpenHTF."""
    import xml.etree.ElementTree as ET

    import xmlschema

    from compass_eol.results.junit import to_junit
    from compass_eol.results.openhtf import to_openhtf
    res, *_ = run_station(tmp_path, unit_kind="dead_axis")
    doc = json.loads(json.dumps(res.record.to_json(), default=str))
    assert doc["verdict"] == "FAIL" and doc["phase"] == "fit"
    ours = to_openhtf(doc)
    theirs = real_openhtf_record(doc, tmp_path / "htf.json")
    theirs["phases"] = [p for p in theirs["phases"] if p["name"] != "trigger_phase"]
    assert same_keys(ours, theirs) == [] and ours["outcome"] == theirs["outcome"] == "FAIL"
    assert [p["measurements"] for p in ours["phases"]] == [p["measurements"] for p in theirs["phases"]]
    htf = {m["name"]: m["outcome"] for p in ours["phases"] for m in p["measurements"].values()}
    unset = {n for n, o in htf.items() if o == "UNSET"}
    assert unset == {m["name"] for m in doc["measurements"] if m["outcome"] == "NOT_MEASURED"} and unset
    text = to_junit([doc])
    xmlschema.XMLSchema(str(Path(__file__).parent / "schemas" / "junit-10.xsd")).validate(text)
    failure = ET.fromstring(text).find(".//failure").text.splitlines()
    assert set(failure[0].split(", ")) == {n for n, o in htf.items() if o == "FAIL"} == {"magnetometer_axis_response"}
    assert set(failure[1].removeprefix("not measured: ").split(", ")) == unset


def test_a_name_with_control_characters_never_breaks_the_junit_xml(tmp_path, capsys):
    import xmlschema

    from compass_eol.results.junit import to_junit
    rec = make_record(1)
    rec.recipe = {**rec.recipe, "name": "ctl\x01x\x0cy\x1b[31mred"}      # stored before recipes were checked
    rec.serial = "SN\x00\x7f"
    xml = to_junit([rec.to_json()])
    xmlschema.XMLSchema(str(Path(__file__).parent / "schemas" / "junit-10.xsd")).validate(xml)
    assert "ctl\\x01x\\x0cy\\x1b[31mred" in xml


def test_a_recipe_name_must_be_printable(tmp_path):
    from compass_eol.recipes.recipe import RecipeError, load_recipe
    shipped = Path(__file__).resolve().parents[1] / "compass_eol" / "recipes" / "quick.toml"
    bad = tmp_path / "r.toml"
    bad.write_text(shipped.read_text().replace('name = "quick-check"', 'name = "q\\u001b[31m"', 1))
    with pytest.raises(RecipeError, match=r"recipe\.name: .*1-64 printable characters"):
        load_recipe(bad)


def test_a_link_in_the_export_folder_is_refused_not_followed_and_nothing_is_written(tmp_path, capsys):
    """The file names come from the store's run ids: a link planted under one (a shared folder) would have
    the export replace whatever it points to."""
    db, recs = _two_runs(tmp_path)
    victim = tmp_path / "victim.txt"
    victim.write_text("kept")
    out = tmp_path / "htf"
    out.mkdir()
    ids = sorted(r.run_id for r in recs)
    (out / f"{ids[1]}.json").symlink_to(victim)
    assert main(["results", "--store", str(db), "export", "--openhtf", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "not a regular file (a link or a folder); nothing exported" in err, err
    assert victim.read_text() == "kept" and sorted(p.name for p in out.iterdir()) == [f"{ids[1]}.json"]
