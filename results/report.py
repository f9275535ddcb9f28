"""A run's report: one self-contained HTML file (styles inline, plots embedded, no network).

Verdict banner, serial, recipe, measurements against limits, heading error
against reference heading per pose before and after calibration (static and
dynamic), the unit's own verification error, the parameters written, the fit
diagnostics of every method fitted, the trace (phases, alignment, files).
"""

from __future__ import annotations

import html
import json
from pathlib import Path

from .record import RunRecord, write_atomic

COLOURS = {"PASS": "#1b7f3b", "FAIL": "#b3261e", "ERROR": "#c25e00", "ABORTED": "#555", "INCOMPLETE": "#555"}
STYLE = """
body{font-family:system-ui,sans-serif;margin:24px;color:#222;max-width:1100px}
.banner{color:#fff;padding:14px 20px;font-size:28px;font-weight:600;border-radius:6px}
table{border-collapse:collapse;margin:8px 0 18px}td,th{border:1px solid #ccc;padding:3px 8px;font-size:13px;
text-align:left}th{background:#f2f2f2}.FAIL{color:#b3261e;font-weight:600}.PASS{color:#1b7f3b}
h2{font-size:17px;margin-top:26px}code{font-size:12px}.small{color:#666;font-size:12px}img{max-width:100%}
"""


def _e(x) -> str:
    return html.escape("" if x is None else str(x))


def _num(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return _e(v)


def _table(head: list[str] | None, rows: list[list], cls: list[str] | None = None) -> str:
    out = ["<table>" + ("<tr>" + "".join(f"<th>{_e(h)}</th>" for h in head) + "</tr>" if head else "")]
    for i, r in enumerate(rows):
        c = f' class="{_e(cls[i])}"' if cls and cls[i] else ""
        out.append(f"<tr{c}>" + "".join(f"<td>{x}</td>" for x in r) + "</tr>")
    return "".join(out) + "</table>"


def _matrix(m) -> str:
    return "<br>".join(" ".join(f"{x:+.5f}" for x in row) for row in m)


def _diag_rows(d: dict, prefix: str = "") -> list[list]:
    rows = []
    for k, v in d.items():
        if k in ("lopo",):
            continue
        if isinstance(v, dict):
            rows += _diag_rows(v, f"{prefix}{k}.")
        elif isinstance(v, list) and v and isinstance(v[0], list):
            rows.append([_e(prefix + k), _matrix(v)])
        elif isinstance(v, list):
            rows.append([_e(prefix + k), ", ".join(_num(x) for x in v)])
        else:
            rows.append([_e(prefix + k), _num(v)])
    return rows


def html_report(doc: dict) -> str:
    v = _e(doc.get("verdict") or "INCOMPLETE")
    run_dir = Path(doc.get("run_dir") or ".")
    r = doc.get("recipe", {})
    parts = [f"<!doctype html><html lang=en><head><meta charset=utf-8><title>{_e(doc.get('serial'))} {v}</title>"
             f"<style>{STYLE}</style></head><body>",
             f"<div class=banner style='background:{COLOURS.get(v, '#555')}'>{_e(doc.get('serial'))}: {v}</div>"]
    if doc.get("reason"):
        ph = f"phase {doc['phase']}: " if doc.get("phase") else ""
        parts.append(f"<p><b>{_e(ph)}</b>{_e(doc['reason'])}</p>")
    unit = doc.get("unit", {})
    parts.append(_table(None, [
        ["serial", _e(doc.get("serial"))], ["model / firmware", f"{_e(unit.get('model'))} / {_e(unit.get('firmware'))}"],
        ["station / line", f"{_e(doc.get('station_id'))} / {_e(doc.get('line_id'))}"],
        ["operator", _e(doc.get("operator")) or "-"],
        ["recipe", f"{_e(r.get('name'))} {_e(r.get('version'))} <code>{_e(r.get('sha256'))}</code>"],
        ["run", f"<code>{_e(doc.get('run_id'))}</code>"],
        ["started / ended (UTC)", f"{_e(doc.get('started_utc'))} / {_e(doc.get('ended_utc'))}"],
        ["software", _e(doc.get("software"))]]))
    ms = doc.get("measurements", [])
    parts.append("<h2>Measurements</h2>" + _table(
        ["measurement", "value", "units", "limit", "outcome"],
        [[_e(m["name"]), _num(m["value"]), _e(m["units"]), _e(m.get("limit") or "-"), _e(m.get("outcome") or "-")]
         for m in ms], [m.get("outcome", "") for m in ms]))
    if doc.get("per_pose"):
        rows = []
        for pose, d in doc["per_pose"].items():
            st, dy = d.get("static", {}), d.get("dynamic", {})
            rows.append([_e(pose), _num(st.get("rmse_deg")), _num(st.get("max_abs_deg")), _num(dy.get("rmse_deg")),
                         _num(dy.get("max_abs_deg"))])
        parts.append("<h2>Verification per pose (deg)</h2>" + _table(
            ["pose", "static RMSE", "static max", "dynamic RMSE", "dynamic max"], rows))
    limits = {m["name"]: m["high"] for m in ms if m.get("high") is not None}
    plots = []
    try:
        plots = [p for p in (_calibration(run_dir, r.get("poses")), _verification(run_dir, limits)) if p]
    except Exception as e:           # a report without plots beats no report
        parts.append(f"<p class=small>plots unavailable: {_e(e)}</p>")
    if plots:
        parts.append("<h2>Heading error</h2>" + "".join(f"<img alt='heading error plot' src='{p}'>" for p in plots))
    elif doc.get("run_dir"):
        parts.append(f"<p class=small>no plots: the run's data files are not in {_e(run_dir)}</p>")
    p = doc.get("params", {})
    fits = doc.get("fits", {})
    if p:
        parts.append("<h2>Parameters written</h2>" + _table(None, [[_e(k), _num(x)] for k, x in p.items()]))
        f = fits.get(p.get("method"), {})
        if "a" in f:
            rows = [[f"a{i}", _matrix(m)] for i, m in enumerate(f["a"])] + \
                   [[f"b{i + 1}", _matrix(m)] for i, m in enumerate(f["b"])] + [["c (uT)", _matrix([f["c"]])]]
            if "accel" in f:
                rows += [["accel A", _matrix(f["accel"]["A"])], ["accel c", _matrix([f["accel"]["c"]])]]
            parts.append(_table(None, rows))
    for method, f in fits.items():
        if "error" in f:
            parts.append(f"<h2>Fit: {_e(method)}</h2><p>{_e(f['error'])}</p>")
        elif f.get("diagnostics"):
            parts.append(f"<h2>Fit diagnostics: {_e(method)}</h2>" + _table(None, _diag_rows(f["diagnostics"])))
    if doc.get("alignment"):
        parts.append("<h2>Alignment</h2>" + _table(None, [[_e(k), _num(x)] for k, x in doc["alignment"].items()]))
    if doc.get("phases"):
        parts.append("<h2>Phases</h2>" + _table(["phase", "status", "wall s"],
                                                 [[_e(x["name"]), _e(x["status"]), _num(x["seconds"])]
                                                  for x in doc["phases"]]))
    if doc.get("fixture"):
        parts.append("<h2>Fixture</h2><pre class=small>" + _e(json.dumps(doc["fixture"], indent=1)) + "</pre>")
    if doc.get("files"):
        parts.append("<h2>Files</h2>" + _table(["file", "path", "sha256"], [
            [_e(k), f"<code>{_e(x['path'])}</code>", f"<code>{_e(x['sha256'])}</code>"]
            for k, x in doc["files"].items()]) + f"<p class=small>in {_e(run_dir)}</p>")
    if doc.get("safe_state_problems"):
        parts.append("<h2>Safe state</h2><p class=FAIL>" + "<br>".join(map(_e, doc["safe_state_problems"])) + "</p>")
    if doc.get("alarms_cleared"):
        parts.append("<h2>Drive alarms cleared at self-check</h2>" + _table(["axis", "code", "text"], [
            [_e(a.get("axis")), _e(hex(a["code"]) if isinstance(a.get("code"), int) else a.get("code")),
             _e(a.get("text"))] for a in doc["alarms_cleared"]]))
    if doc.get("problems"):
        parts.append("<h2>Problems around the verdict</h2>" +
                     "".join(f"<pre class=small>{_e(p)}</pre>" for p in doc["problems"]))
    parts.append("</body></html>")
    return "\n".join(parts)


def _calibration(run_dir: Path, pose_names):
    from .plots import calibration_plot
    return calibration_plot(run_dir, pose_names)


def _verification(run_dir: Path, limits):
    from .plots import verification_plot
    return verification_plot(run_dir, limits)


def write_report(rec: RunRecord | dict, path: Path) -> Path:
    doc = rec.to_json() if isinstance(rec, RunRecord) else rec
    write_atomic(Path(path), html_report(doc))
    return Path(path)
