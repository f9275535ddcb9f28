"""A run's report for the operator and the quality engineer: verdict, measurements against limits, trace."""

from __future__ import annotations

from pathlib import Path

from .record import RunRecord, write_atomic


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.4g}" if isinstance(v, float) else str(v)


def markdown(rec: RunRecord) -> str:
    lines = [f"# {rec.serial}: {rec.verdict}", "",
             f"- station {rec.station_id} ({rec.line_id}), run {rec.run_id}",
             f"- recipe {rec.recipe.get('name')} {rec.recipe.get('version')} (sha256 {rec.recipe.get('sha256', '')[:12]})",
             f"- started {rec.started_utc}, ended {rec.ended_utc}",
             f"- unit {rec.unit.get('model', '?')} firmware {rec.unit.get('firmware', '?')}"]
    if rec.reason:
        lines.append(f"- {'phase ' + rec.phase + ': ' if rec.phase else ''}{rec.reason}")
    lines += ["", "| measurement | value | units | limit | outcome |", "|---|---|---|---|---|"]
    for m in rec.measurements:
        lines.append(f"| {m['name']} | {_fmt(m['value'])} | {m['units']} | {m.get('limit') or '-'} | "
                     f"{m.get('outcome') or '-'} |")
    if rec.params:
        lines += ["", "Parameters: " + ", ".join(f"{k} {_fmt(v)}" for k, v in rec.params.items())]
    if rec.alignment:
        lines += ["Alignment: " + ", ".join(f"{k} {_fmt(v)}" for k, v in rec.alignment.items())]
    if rec.phases:
        lines += ["", "| phase | wall s |", "|---|---|"] + [f"| {k} | {v:.2f} |" for k, v in rec.phases.items()]
    if rec.files:
        lines += ["", "Files: " + ", ".join(f"{k}: `{v}`" for k, v in rec.files.items())]
    if rec.safe_state_problems:
        lines += ["", "Safe state problems: " + "; ".join(rec.safe_state_problems)]
    return "\n".join(lines) + "\n"


def write_report(rec: RunRecord, path: Path) -> Path:
    write_atomic(path, markdown(rec))
    return path
