"""One unit's fit phase as a job: streams in, aligned data, data files, parameters and plot series out.

It takes and returns plain picklable data, so a multi-slot station runs N
of them side by side in worker processes (stations/controller.py) and a
one-unit station in a thread. Nothing in it touches a device. A fault is
returned with what was made before it (the data files and the raw series:
a dead axis still gets its raw plot), and the phase raises it.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING

from compass_eol.calibration.dataset import write_csv
from compass_eol.calibration.dynamic import DynamicOptions
from compass_eol.calibration.errors import CalibrationError
from compass_eol.calibration.field import LocalField
from compass_eol.calibration.fit import fit
from compass_eol.fixture.compass.driver import SampleBlock
from compass_eol.results import series as plot_series

from compass_eol.streams.aligned import align, calibration_dataset

if TYPE_CHECKING:
    import numpy as np

    from compass_eol.calibration.alignment import DelayEstimate
    from compass_eol.calibration.dataset import Dataset
    from compass_eol.calibration.model import ArxParams

    from compass_eol.streams.recorder import Label
from compass_eol.streams.files import save_stream_arrays


#: How much a fit worker process yields to the station process. Its jobs (fits, data files, plots,
#: reports) run while the fixture moves; the station's stream readers time each sample's arrival, which
#: pairs a slot's clock with the reference (streams/slotlog.py), so they must not wait behind a plot.
WORKER_NICE = 10


def lower_priority() -> None:
    """A fit worker's initializer: WORKER_NICE above the station (it still has every idle core)."""
    os.nice(WORKER_NICE)


@dataclasses.dataclass
class FitJob:
    compass: SampleBlock
    reference: dict[str, np.ndarray]
    labels: list[Label]
    #: (last counter of each compass block, host time it arrived): streams/files.py host_map
    host: tuple
    rate_hz: float
    field: LocalField
    method: str
    opts: DynamicOptions
    run_dir: Path
    serial: str
    run_id: str
    #: The two streams, as a DelayError names them.
    streams: str


@dataclasses.dataclass
class FitDone:
    """What a fit job hands back to the station (pickled from a worker process on a multi-slot fixture)."""

    delay: DelayEstimate | None = None
    sync: bool = False
    #: A paired slot's drift found from its tilt moves, s per s (streams/aligned.py).
    drift: float = 0.0
    files: dict[str, Path] = dataclasses.field(default_factory=dict)
    series: dict = dataclasses.field(default_factory=dict)
    params: ArxParams | None = None
    #: Each method's parameters and diagnostics, or its error (the record's ``fits``).
    fits: dict[str, dict] = dataclasses.field(default_factory=dict)
    error: BaseException | None = None
    #: The calibration dataset, for write_fit_data after the fit (None when the job wrote it itself).
    dataset: Dataset | None = None


def fit_models(ds, field, method: str, opts: DynamicOptions):
    """The model to write back, and the baselines for the record."""
    params = fit(ds, method, field, opts, False)
    fits = {method: params.to_plain()}
    for m in ("dynamic", "multiposition", "ellipsoid"):
        if m != method:
            try:
                fits[m] = fit(ds, m, field, validate=False).to_plain()
            except CalibrationError as e:
                fits[m] = {"error": str(e)}
    return params, fits


def run_fit_job(job: FitJob) -> FitDone:
    """What write-back needs, as soon as it can be had. The data files are left to write_fit_data, which
    the station runs while the fixture moves through verification (the CPU is idle then), except when
    the fit fails: then they are written here, and a dead axis still gets its raw plot."""
    out = FitDone()
    ds = None
    try:
        job.run_dir.mkdir(parents=True, exist_ok=True)
        al = align(job.compass, job.reference, job.labels, job.rate_hz, job.host, streams=job.streams)
        out.delay, out.sync, out.drift = al.delay, al.sync, al.drift
        ds = calibration_dataset(al, job.rate_hz, job.field, f"{job.serial} {job.run_id} calibration")
        raw = plot_series.raw_series(ds)
        if raw:
            out.series["raw"] = raw
        out.params, out.fits = fit_models(ds, job.field, job.method, job.opts)
        out.series["calibration"] = plot_series.calibration_series(ds, out.params)
        out.params.save(job.run_dir / "params.json")
        out.files["params"] = job.run_dir / "params.json"
        out.dataset = ds
    except Exception as e:              # handed back with what was made: the phase raises it
        out.error = e
        if ds is not None:
            try:
                out.files.update(write_fit_data(job, ds))
            except Exception:
                pass                    # the fit's fault is the one to report
    return out


def fit_data_and_figure(job: FitJob, ds, series: dict | None, pose_names: list[str]) -> tuple[dict, dict]:
    """What waits for the fixture's verification motion (the CPU is idle then): the calibration data files
    and, given ``series``, the report's calibration plot drawn from the record's own. Returns (files, figures)."""
    from compass_eol.results.report import calibration_figure
    files = write_fit_data(job, ds)
    fig = calibration_figure(series.get("calibration"), pose_names) if series else None
    return files, ({"calibration": fig} if fig else {})


def write_fit_data(job: FitJob, ds) -> dict:
    """The calibration streams (npz) and dataset (CSV) of one unit; the files written, by name."""
    files = save_stream_arrays(job.run_dir, "calibration", job.compass, job.reference, job.labels, *job.host)
    side = {"serial": job.serial, "run_id": job.run_id}
    if ds.field is not None:
        side.update(field_declination_deg=ds.field.declination_deg)
    write_csv(ds, job.run_dir / "calibration.csv", side)
    return {**files, "calibration_dataset": job.run_dir / "calibration.csv"}
