"""What the line's hooks are sent: the before_start and after_verdict payloads, and their JSON Schema.

The schema (mes-payload.schema.json, shipped in the package and printed by
``compass-eol results mes-schema``) is the contract with the MES: a payload
that would not match it is a bug of this module, and tests check every one
the station sends against it. before_start goes out before the unit is read,
so its ``serial`` is the one typed or scanned, or null when the unit is to
report it; after_verdict always has the serial the unit reported (or the one
entered, if the unit never answered), and ``serial_entered`` says what was typed.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from compass_eol.recipes.recipe import Recipe
    from compass_eol.results.record import MeasurementEntry, RunRecord

SCHEMA_FILE = "mes-payload.schema.json"
#: Bumped when a field changes meaning or goes away (adding one is compatible).
PAYLOAD_VERSION = 1


def schema() -> dict:
    return json.loads(resources.files(__package__).joinpath(SCHEMA_FILE).read_text(encoding="utf-8"))


class StationIdentity(Protocol):
    """What a before_start payload reads of a station's config (stations/config.py's StationConfig is one)."""

    @property
    def station_id(self) -> str: ...

    @property
    def line_id(self) -> str: ...


def before_start_payload(cfg: StationIdentity, recipe: Recipe, serial: str | None, mode: str,
                         operator: str) -> dict:
    return {"event": "before_start", "payload_version": PAYLOAD_VERSION, "serial": serial or None,
            "station_id": cfg.station_id, "line_id": cfg.line_id,
            "recipe": {"name": recipe.name, "version": recipe.version, "sha256": recipe.sha256},
            "mode": str(mode), "operator": operator or ""}


def after_verdict_payload(line_id: str, rec: RunRecord, run_dir: Path) -> dict:
    """``line_id``: the station's line, for a record that names none."""
    r = rec.recipe
    return {"event": "after_verdict", "payload_version": PAYLOAD_VERSION,
            "serial": rec.serial or rec.serial_entered or "", "serial_entered": rec.serial_entered or None,
            "station_id": rec.station_id, "line_id": rec.line_id or line_id, "run_id": rec.run_id,
            "recipe": {"name": r.get("name", ""), "version": r.get("version", ""), "sha256": r.get("sha256", "")},
            "started_utc": rec.started_utc, "ended_utc": rec.ended_utc or None,
            "verdict": str(rec.verdict), "mode": str(rec.mode), "reason": rec.reason or "",
            "phase": rec.phase or "", "operator": rec.operator or "",
            "measurements": [_measurement(m) for m in rec.measurements],
            "slot": rec.slot.get("number") if rec.slot else None,
            "record": str(run_dir / "record.json")}


def _measurement(m: MeasurementEntry) -> dict:
    def num(x: float | None) -> float | None:
        return None if x is None or x != x else float(x)     # NaN (not JSON) is null
    return {"name": m["name"], "value": num(m.get("value")), "units": m.get("units", ""),
            "low": num(m.get("low")), "high": num(m.get("high")), "outcome": m["outcome"]}
