"""The per-unit run record: everything a quality engineer needs to trace a verdict (JSON, one per run)."""

from __future__ import annotations

import datetime as dt
import enum
import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TypedDict

from compass_eol.common.fileio import atomic_write_text

class Verdict(enum.StrEnum):
    """What a run says: PASS/FAIL about the unit, ERROR about the station, ABORTED about the operator or the
    e-stop; a golden check's GOLDEN-PASS/GOLDEN-FAIL about the fixture; INCOMPLETE until the record is on
    disk. Str-valued: JSON, SQL and the printed lines carry the same text as before."""

    PASS = "PASS"
    FAIL = "FAIL"
    ERROR = "ERROR"
    ABORTED = "ABORTED"
    GOLDEN_PASS = "GOLDEN-PASS"
    GOLDEN_FAIL = "GOLDEN-FAIL"
    INCOMPLETE = "INCOMPLETE"


#: The verdicts a production or engineering run ends with.
FINAL = (Verdict.PASS, Verdict.FAIL, Verdict.ERROR, Verdict.ABORTED)


class Unfiled(enum.StrEnum):
    """What a front end says of a unit that has no run filed, beside the verdicts (never a record's):
    WRONG UNIT, not the unit entered (found after the safe state, nothing stored); REFUSED, kept off the
    fixture by a gate or the line."""

    WRONG_UNIT = "WRONG UNIT"
    REFUSED = "REFUSED"


class Outcome(enum.StrEnum):
    """A measurement's outcome (OpenHTF's measurement outcomes): PASS or FAIL against its limit;
    NOT_MEASURED (OpenHTF's UNSET) for a limited measurement the run never reached (it stopped earlier, e.g.
    a dead axis in the fit): neither a pass nor a failure of the unit, never a FAIL's cause; RECORDED ("")
    for one taken without a limit. Str-valued: the JSON, the store and the exports carry the text."""

    PASS = "PASS"
    FAIL = "FAIL"
    NOT_MEASURED = "NOT_MEASURED"
    RECORDED = ""


class Mode(enum.StrEnum):
    """What a run was for; only production runs count in yield."""

    PRODUCTION = "production"
    #: a recipe the station does not accept in production: marked, never in yield
    ENGINEERING = "engineering"
    #: a golden unit's check: no write-back, judged against its baseline
    GOLDEN = "golden"


def run_kind(mode: str | None, verdict: str) -> str:
    """What a run was for, as `results list` and the CSV export name it: its mode, and a golden unit's run
    judged PASS or FAIL on the recipe's limits (no baseline yet: ``run --characterise``) characterisation."""
    mode = mode or Mode.PRODUCTION                 # empty in rows from before schema 3
    if mode == Mode.GOLDEN and verdict in (Verdict.PASS, Verdict.FAIL):
        return CHARACTERISATION
    return mode


#: A golden unit's characterisation run (stored as mode golden, verdict PASS or FAIL): never in yield.
CHARACTERISATION = "characterisation"


class RecipeRef(TypedDict, total=False):
    """The recipe a run ran: what identifies it and what it asked for."""

    name: str
    version: str
    sha256: str
    path: str
    poses: list[str]
    phases: list[str]
    prompt_pictures_sha256: list[str]
    approved_by: str


class PhaseEntry(TypedDict, total=False):
    """One phase as it went: ``status`` done, fail, aborted or error, with the reason of any but done."""

    name: str
    status: str
    seconds: float
    reason: str


class WrittenParams(TypedDict, total=False):
    """The parameter block written back, and what the unit holds at the end of the run."""

    method: str
    n_parameters: int
    spectral_radius: float | None
    written_crc32: str
    crc32: str
    committed: bool
    write_back_error: str
    #: What the unit reports holding after the run: {source, crc32} (and busy: true when it was still writing
    #: its flash as the station stopped waiting, safety.commit_timeout_s), or {error}.
    held: dict


class Alignment(TypedDict, total=False):
    """How the compass stream was put on the reference's time (streams/aligned.py, streams/slotlog.py)."""

    delay_ms: float
    sync_counts: dict
    delay_estimated_from_samples: int
    drift_ppm: float
    verification_delay_ms: float | None
    mount_deg: list[float]
    paired_with_slot: int
    clock_ratio_ppm: float
    verification_clock_ratio_ppm: float


class MeasurementEntry(TypedDict, total=False):
    """A measurement as recorded (stations/verdict.py Measurement.to_json)."""

    name: str
    value: float | None
    units: str
    low: float | None
    high: float | None
    outcome: str                      # an Outcome's text
    limit: str
    doc: str


#: The folder (under the data directory) of the runs whose unit could not be identified.
UNIDENTIFIED = "_unidentified"


def utc_now() -> str:
    """This instant as a record writes it: ISO 8601 UTC to the second."""
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


def run_folder(serial: str, started_utc: str, run_id: str) -> Path:
    """Where a run's files are, relative to the data directory: SERIAL/20261217T140102Z-1a2b3c4d."""
    name = f"{dt.datetime.fromisoformat(started_utc):%Y%m%dT%H%M%SZ}-{run_id[:8]}"
    return Path(serial or UNIDENTIFIED) / name


#: A run folder's own name (run_folder): the start, to the second, and the run id's first 8 digits.
RUN_FOLDER_NAME = re.compile(r"\d{8}T\d{6}Z-[0-9a-f]{8}")


def is_run_folder(path: Path) -> bool:
    """Whether ``path`` is a stored run's folder: named as run_folder names one, holding its record."""
    return bool(RUN_FOLDER_NAME.fullmatch(path.name)) and (path / "record.json").is_file()


FORMAT = "compass-eol/record/1"
SCHEMA_VERSION = 1


@dataclass
class RunRecord:
    run_id: str
    serial: str
    station_id: str
    line_id: str
    recipe: RecipeRef
    started_utc: str
    operator: str = ""
    ended_utc: str = ""
    verdict: Verdict = Verdict.INCOMPLETE     # INCOMPLETE while it runs
    phase: str = ""                   # the phase an ERROR or ABORTED happened in
    phase_now: str = ""               # the phase the run is in (or ended in)
    reason: str = ""
    unit: dict = field(default_factory=dict)          # model, firmware
    fixture: dict = field(default_factory=dict)       # device identities: axes, reference, compass port
    measurements: list[MeasurementEntry] = field(default_factory=list)
    params: WrittenParams = field(default_factory=dict)
    fits: dict = field(default_factory=dict)          # method -> fitted parameters and diagnostics, or error
    alignment: Alignment = field(default_factory=dict)
    per_pose: dict = field(default_factory=dict)      # verification pose -> static/dynamic RMSE, max, n
    phases: list[PhaseEntry] = field(default_factory=list)     # in order, the safe state and record last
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
    mode: Mode = Mode.PRODUCTION
    #: A golden check: per figure its value, the baseline, the tolerance and the drift (quality/golden.py).
    golden: dict = field(default_factory=dict)
    #: A golden check: the unit's earlier checks on the station ({run_id, started_utc, verdict, values}).
    golden_history: list = field(default_factory=list)
    #: A GOLDEN-FAIL: the production units judged since the last GOLDEN-PASS (quality/containment.py).
    suspects: list = field(default_factory=list)
    #: Production gates and route rules met or warned about before the run (quality/gates.py).
    gates: list = field(default_factory=list)
    #: On a multi-slot fixture: {number, of, mount_deg, sync_slot, units_in_cycle}; empty on a one-unit one.
    slot: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """The record as JSON holds it: the enums as their text (the store and the exports read that)."""
        doc = {"format": FORMAT, "schema_version": SCHEMA_VERSION, **asdict(self)}
        doc["verdict"], doc["mode"] = str(self.verdict), str(self.mode)
        return doc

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
