"""The per-unit run record: everything a quality engineer needs to trace a verdict (JSON, one per run)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from calibration.fileio import atomic_write_text

FORMAT = "compass-eol/record/1"
SCHEMA_VERSION = 1


@dataclass
class RunRecord:
    run_id: str
    serial: str
    station_id: str
    line_id: str
    recipe: dict                      # name, version, sha256, path
    started_utc: str
    operator: str = ""
    ended_utc: str = ""
    verdict: str = ""                 # PASS FAIL ERROR ABORTED, INCOMPLETE while it runs
    phase: str = ""                   # the phase an ERROR or ABORTED happened in
    phase_now: str = ""               # the phase the run is in (or ended in)
    reason: str = ""
    unit: dict = field(default_factory=dict)          # model, firmware
    fixture: dict = field(default_factory=dict)       # device identities: axes, reference, compass port
    measurements: list[dict] = field(default_factory=list)
    params: dict = field(default_factory=dict)        # method, crc32, committed, spectral radius
    fits: dict = field(default_factory=dict)          # method -> fitted parameters and diagnostics, or error
    alignment: dict = field(default_factory=dict)     # delay, sync
    per_pose: dict = field(default_factory=dict)      # verification pose -> static/dynamic RMSE, max, n
    phases: list = field(default_factory=list)        # {name, status, seconds} in order
    run_dir: str = ""
    files: dict = field(default_factory=dict)         # name -> {path (relative to run_dir), sha256}
    software: str = ""
    safe_state_problems: list[str] = field(default_factory=list)
    #: The serial the operator entered ("" if it was read from the unit).
    serial_entered: str = ""
    #: Drive alarms the self-check cleared (allowed by the station's safety.clear_alarms).
    alarms_cleared: list[dict] = field(default_factory=list)
    #: What went wrong around the verdict without changing it (store, report), and a bug's traceback.
    problems: list[str] = field(default_factory=list)
    #: What the report plots, thinned (results/series.py): raw, calibration, verification.
    series: dict = field(default_factory=dict)
    #: Traceability: software revision, station config hash, fixture and reference identities and
    #: calibration dates, the local field used.
    trace: dict = field(default_factory=dict)
    #: The parameter block the unit held before write-back (source, crc32, a, b, c).
    params_before: dict = field(default_factory=dict)
    #: production, engineering (a recipe the station does not accept in production: never in yield) or
    #: golden (a golden-unit check: verdict GOLDEN-PASS or GOLDEN-FAIL, never in yield).
    mode: str = "production"
    #: A golden check: per figure its value, the baseline, the tolerance and the drift (quality/golden.py).
    golden: dict = field(default_factory=dict)
    #: Production gates and route rules met or warned about before the run (quality/gates.py).
    gates: list = field(default_factory=list)
    #: On a multi-slot fixture: {number, of, mount_deg, sync_slot, units_in_cycle}; empty on a one-unit one.
    slot: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"format": FORMAT, "schema_version": SCHEMA_VERSION, **asdict(self)}

    def save(self, path: Path) -> None:
        write_atomic(path, json.dumps(self.to_json(), indent=1, default=_plain) + "\n")


def _plain(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return str(x)


def write_atomic(path: Path, text: str) -> None:
    """Temp file in the same directory, then rename: readers never see half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, text)
