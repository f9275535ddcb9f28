"""Runs as a JUnit XML report (the testsuites/testsuite/testcase form that CI servers, test-report viewers
and most MES report importers read): one testsuite per station, one testcase per finished run, valid
against Jenkins' junit-10.xsd (tests/schemas/) and readable by junitparser.

A FAIL or GOLDEN-FAIL is a <failure> naming the measurements out of their limits (the unit, or the fixture's
golden check, failed them), an ERROR an <error> (the station), an ABORTED a <skipped> (the operator or the
e-stop stopped it). A measurement the run did not reach (NOT_MEASURED) is never a failure: the failure
names it apart ("not measured: ..."). The schema allows properties on a testsuite only, so each run's
properties (its run id, serial, mode, operator, recipe version and every measurement) are the suite's,
named ``RUN_ID.KEY``, and the testcase's <system-out> lists them again for a reader of that one case.
"""

from __future__ import annotations

import datetime as dt
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass

from compass_eol.results.record import Outcome

FAILED = {"FAIL", "GOLDEN-FAIL"}
#: A limited measurement the run did not reach (OpenHTF's UNSET).
NOT_MEASURED = Outcome.NOT_MEASURED


@dataclass
class Counts:
    """A testsuite's counts (the schema's required tests, failures, errors; skipped on a suite only)."""

    tests: int = 0
    failures: int = 0
    errors: int = 0
    skipped: int = 0

    @classmethod
    def of(cls, runs: list[dict]) -> Counts:
        return cls(len(runs), sum(d["verdict"] in FAILED for d in runs), sum(d["verdict"] == "ERROR" for d in runs),
                   sum(d["verdict"] == "ABORTED" for d in runs))

    def attrs(self, skipped: bool = True) -> dict[str, str]:
        out = {"tests": str(self.tests), "failures": str(self.failures), "errors": str(self.errors)}
        return {**out, "skipped": str(self.skipped)} if skipped else out


def _seconds(doc: dict) -> float:
    if not doc.get("ended_utc"):
        return 0.0
    span = dt.datetime.fromisoformat(doc["ended_utc"]) - dt.datetime.fromisoformat(doc["started_utc"])
    return max(0.0, span.total_seconds())


def _value(m: dict) -> str:
    v = "" if m.get("value") is None else f"{m['value']:.6g}"
    return f"{v} {m.get('units') or ''}".strip() + (f" {m['outcome']}" if m.get("outcome") else "")


def run_properties(doc: dict) -> list[tuple[str, str]]:
    """The run's properties, (key, value): its identity, then every measurement (value, units, outcome)."""
    r = doc.get("recipe") or {}
    out = [(k, str(doc.get(k) or "")) for k in ("run_id", "serial", "started_utc", "mode", "operator")]
    out.append(("recipe_version", str(r.get("version", ""))))
    return out + [(f"measurement.{m['name']}", _value(m)) for m in doc.get("measurements", [])]


def _outcome(case: ET.Element, doc: dict) -> None:
    verdict = doc["verdict"]
    why = (f"{doc['phase']}: " if doc.get("phase") else "") + (doc.get("reason") or verdict)
    ms = doc.get("measurements", [])
    if verdict in FAILED:
        bad = [m["name"] for m in ms if m.get("outcome") == "FAIL"]
        unreached = [m["name"] for m in ms if m.get("outcome") == NOT_MEASURED]
        text = ", ".join(bad) or why
        ET.SubElement(case, "failure", message=why, type=verdict).text = \
            text + (f"\nnot measured: {', '.join(unreached)}" if unreached else "")
    elif verdict == "ERROR":
        ET.SubElement(case, "error", message=why, type="ERROR").text = why
    elif verdict == "ABORTED":
        ET.SubElement(case, "skipped", message=why)


def _testcase(doc: dict) -> ET.Element:
    r = doc.get("recipe") or {}
    case = ET.Element("testcase", name=f"{doc['serial'] or '(unidentified)'} {doc['run_id']}",
                      classname=f"{doc['station_id']}.{r.get('name', '')}", time=f"{_seconds(doc):.3f}")
    _outcome(case, doc)
    ET.SubElement(case, "system-out").text = "\n".join(f"{k} = {v}" for k, v in run_properties(doc)) + "\n"
    return case


def _suite(station: str, runs: list[dict]) -> ET.Element:
    suite = ET.Element("testsuite", name=station, timestamp=runs[0]["started_utc"],
                       time=f"{sum(map(_seconds, runs)):.3f}", **Counts.of(runs).attrs())
    props = ET.SubElement(suite, "properties")
    ET.SubElement(props, "property", name="station_id", value=station)
    for d in runs:
        for k, v in run_properties(d):
            ET.SubElement(props, "property", name=f"{d['run_id']}.{k}", value=v)
    suite.extend(_testcase(d) for d in runs)
    return suite


def to_junit(docs: list[dict], name: str = "compass-eol") -> str:
    """The report of ``docs`` (INCOMPLETE runs are left out: they have no verdict yet)."""
    by_station: dict[str, list[dict]] = {}
    for d in docs:
        if d["verdict"] != "INCOMPLETE":
            by_station.setdefault(d["station_id"], []).append(d)
    finished = [d for runs in by_station.values() for d in runs]
    root = ET.Element("testsuites", name=name, time=f"{sum(map(_seconds, finished)):.3f}",
                      **Counts.of(finished).attrs(skipped=False))     # the schema has no skipped here
    root.extend(_suite(station, runs) for station, runs in sorted(by_station.items()))
    ET.indent(root)
    _xml_safe(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


#: What XML 1.0 cannot carry at all, escaped or not (a recipe name with a terminal's escape code in it made
#: the whole shift's file not well-formed): shown as \xNN, as a terminal line shows it.
_NOT_XML = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff\ud800-\udfff]")


def _xml_safe(root: ET.Element) -> None:
    def clean(text):
        return _NOT_XML.sub(lambda m: f"\\x{ord(m.group()):02x}", text) if text else text
    for el in root.iter():
        el.text, el.tail = clean(el.text), clean(el.tail)
        for k, v in el.attrib.items():
            el.attrib[k] = clean(v)
