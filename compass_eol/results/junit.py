"""Runs as a JUnit XML report (the testsuites/testsuite/testcase form that CI servers, test-report viewers
and most MES report importers read): one testsuite per station, one testcase per finished run.

A FAIL or GOLDEN-FAIL is a <failure> (the unit, or the fixture's golden check, failed its limits), an ERROR
an <error> (the station), an ABORTED a <skipped> (the operator or the e-stop stopped it); every
measurement is a property of its testcase, so nothing the record judged is lost.
"""

from __future__ import annotations

import datetime as dt
import xml.etree.ElementTree as ET

FAILED = {"FAIL", "GOLDEN-FAIL"}


def _seconds(doc: dict) -> float:
    if not doc.get("ended_utc"):
        return 0.0
    span = dt.datetime.fromisoformat(doc["ended_utc"]) - dt.datetime.fromisoformat(doc["started_utc"])
    return max(0.0, span.total_seconds())


def _testcase(doc: dict) -> ET.Element:
    r = doc.get("recipe") or {}
    case = ET.Element("testcase", name=f"{doc['serial'] or '(unidentified)'} {doc['run_id']}",
                      classname=f"{doc['station_id']}.{r.get('name', '')}", time=f"{_seconds(doc):.3f}",
                      timestamp=doc["started_utc"])
    props = ET.SubElement(case, "properties")
    for k in ("run_id", "serial", "mode", "operator"):
        ET.SubElement(props, "property", name=k, value=str(doc.get(k) or ""))
    ET.SubElement(props, "property", name="recipe_version", value=str(r.get("version", "")))
    for m in doc.get("measurements", []):
        v = "" if m.get("value") is None else f"{m['value']:.6g}"
        ET.SubElement(props, "property", name=f"measurement.{m['name']}",
                      value=f"{v} {m.get('units') or ''}".strip() + (f" {m['outcome']}" if m.get("outcome") else ""))
    verdict = doc["verdict"]
    why = (f"{doc['phase']}: " if doc.get("phase") else "") + (doc.get("reason") or verdict)
    if verdict in FAILED:
        bad = [m["name"] for m in doc.get("measurements", []) if m.get("outcome") == "FAIL"]
        ET.SubElement(case, "failure", message=why, type=verdict).text = ", ".join(bad) or why
    elif verdict == "ERROR":
        ET.SubElement(case, "error", message=why, type="ERROR").text = why
    elif verdict == "ABORTED":
        ET.SubElement(case, "skipped", message=why)
    return case


def to_junit(docs: list[dict], name: str = "compass-eol") -> str:
    """The report of ``docs`` (INCOMPLETE runs are left out: they have no verdict yet)."""
    root = ET.Element("testsuites", name=name)
    by_station: dict[str, list[dict]] = {}
    for d in docs:
        if d["verdict"] != "INCOMPLETE":
            by_station.setdefault(d["station_id"], []).append(d)
    totals = dict.fromkeys(("tests", "failures", "errors", "skipped"), 0)
    for station, runs in sorted(by_station.items()):
        counts = {"tests": len(runs), "failures": sum(d["verdict"] in FAILED for d in runs),
                  "errors": sum(d["verdict"] == "ERROR" for d in runs),
                  "skipped": sum(d["verdict"] == "ABORTED" for d in runs)}
        suite = ET.SubElement(root, "testsuite", name=station, timestamp=runs[0]["started_utc"],
                              time=f"{sum(map(_seconds, runs)):.3f}", **{k: str(v) for k, v in counts.items()})
        suite.extend(_testcase(d) for d in runs)
        totals = {k: totals[k] + counts[k] for k in totals}
    root.attrib.update({k: str(v) for k, v in totals.items()})
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
