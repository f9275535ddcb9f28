"""The station's main job: one unit through self-check, calibration, write-back and verification to a verdict.

Phases: open -> self-check -> home -> calibration (every recipe pose, both
streams logged) -> fit (align, dataset, model) -> write-back (write, read
back, commit) -> verification (the unit's own calibrated output) -> verdict
-> record and report. Whatever happens, the fixture is left safe (axes
stopped, stage level, stream off) and the record is written: PASS or FAIL
from the limits, ERROR with the phase and reason for a fixture or unit
fault, ABORTED for Ctrl-C or the emergency stop. Parameters are only ever
written whole and verified (the unit keeps its old ones otherwise).
"""

from __future__ import annotations

import asyncio
import dataclasses
import datetime as dt
import sqlite3
import time
import uuid
from pathlib import Path

import numpy as np

from calibration.dataset import write_csv
from calibration.dynamic import DynamicOptions
from calibration.errors import CalibrationError
from calibration.fit import fit
from fixture.config import FixtureConfig
from fixture.errors import FixtureError
from fixture.modbus.axis import AxisAlarmError
from recipes.recipe import Recipe
from results.record import RunRecord
from results.report import write_report
from results.store import StoreError
from results.writer import ResultsWriter

from . import verdict as V
from .config import StationConfig
from .logbook import align, calibration_dataset, verification
from .progress import Progress
from .recorder import StreamRecorder
from .sequence import planned_seconds, run_pose
from .session import FixtureSession
from .writeback import to_block

ESTOP_ALARM = 0xE0
INCOMPLETE = "INCOMPLETE"
#: Wall seconds the software is expected to take beyond the motion (fit, write-back, checks): for the estimate.
SOFTWARE_ESTIMATE_S = 4.0


class Aborted(Exception):
    """The operator or the emergency stop ended the run."""


@dataclasses.dataclass
class RunResult:
    record: RunRecord
    run_dir: Path
    report: Path


def _utc() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")


def _version() -> str:
    try:
        from importlib.metadata import version
        return version("compass-eol")
    except Exception:                   # not installed (running from a checkout)
        return "unknown"


class Station:
    def __init__(self, cfg: StationConfig, recipe: Recipe, fixture: FixtureConfig | None = None,
                 time_scale: float = 1.0, progress: Progress | None = None, operator: str = ""):
        self.cfg = cfg
        self.operator = operator
        self.recipe = recipe
        self.fixture = fixture or cfg.fixture
        self.time_scale = time_scale
        self.progress = progress or Progress()

    def planned_fixture_s(self) -> float:
        tilt = self.fixture.axes["pitch"]
        t, at = 0.0, (0.0, 0.0)
        for pose in self.recipe.poses + self.recipe.verification:
            t += planned_seconds(pose, at, tilt.max_speed_dps, tilt.accel_dps2)
            at = (pose.pitch_deg, pose.roll_deg)
        return t

    async def run(self, serial: str | None = None) -> RunResult:
        r = self.recipe
        started = _utc()
        run_id = str(uuid.uuid4())
        dir_name = f"{dt.datetime.now(dt.timezone.utc):%Y%m%dT%H%M%SZ}-{run_id[:8]}"
        rec = RunRecord(run_id, serial or "", self.cfg.station_id, self.cfg.line_id,
                        {"name": r.name, "version": r.version, "sha256": r.sha256, "path": r.path,
                         "poses": [p.name for p in r.poses]}, started,
                        operator=self.operator, software=_version(), fixture=_fixture_identity(self.fixture))
        files: dict[str, Path] = {}
        rec.verdict = INCOMPLETE
        store = ResultsWriter(self.cfg.store_path, self.cfg.line_store)
        store.sync()                            # runs a dead line database missed earlier
        store.save(rec)                         # a crash from here on leaves an INCOMPLETE run, not nothing
        phase = "open"
        session = FixtureSession(self.fixture, self.time_scale)
        t_phase = time.monotonic()
        self.progress.plan(self.planned_fixture_s() / self.time_scale + SOFTWARE_ESTIMATE_S)

        def enter(name: str, detail: str = "", status: str = "done"):
            nonlocal phase, t_phase
            now = time.monotonic()
            rec.phases.append({"name": phase, "status": status, "seconds": round(now - t_phase, 4)})
            phase, t_phase = name, now
            rec.phase_now = name
            store.save(rec)
            self.progress.say(name, detail)

        run_dir: Path | None = None
        try:
            await session.open()
            enter("self-check")
            chk = await session.self_check(serial)
            rec.serial = serial = chk.identity.serial
            rec.unit = {"model": chk.identity.model, "firmware": chk.identity.firmware}
            rec.fixture["reference"].update(chk.reference)
            run_dir = self.cfg.data_dir / serial / dir_name
            field = self.cfg.field.resolve()
            try:
                session.compass.stop_stream()       # a unit left streaming by an earlier run
            except FixtureError:
                pass
            enter("home")
            await session.home()

            enter("calibration")
            cal = await self._log(session, "calibration", r.poses)
            enter("fit")
            al = align(cal.compass_arrays(), cal.reference_arrays(), cal.labels, r.sample_rate_hz,
                       _host_map(cal))
            ds = calibration_dataset(al, r.sample_rate_hz, field, f"{serial} {run_id} calibration")
            files.update(self._save_streams(run_dir, "calibration", cal))
            write_csv(ds, run_dir / "calibration.csv", {"serial": serial, "run_id": run_id})
            files["calibration_dataset"] = run_dir / "calibration.csv"
            params = await asyncio.to_thread(fit, ds, r.method, field,
                                             DynamicOptions(p=r.p, q=r.q, max_spectral_radius=r.max_spectral_radius),
                                             False)
            params.save(run_dir / "params.json")
            files["params"] = run_dir / "params.json"
            rec.fits = {r.method: _fit_doc(params), **await asyncio.to_thread(_baselines, ds, field, r.method)}
            d = params.diagnostics
            delay_ms = None if al.delay is None else 1000 * al.delay.delay_s
            rec.alignment = {"delay_ms": delay_ms, "sync_counts": al.sync,
                             "delay_estimated_from_samples": None if al.delay is None else al.delay.samples}

            enter("write-back")
            crc = await asyncio.to_thread(session.compass.write_params, to_block(params))
            await asyncio.to_thread(session.compass.commit, crc)
            rec.params = {"method": params.method, "n_parameters": params.n_parameters, "crc32": f"{crc:#010x}",
                          "committed": True, "spectral_radius": d.get("spectral_radius")}

            enter("verification")
            ver_log = await self._log(session, "verification", r.verification)
            files.update(self._save_streams(run_dir, "verification", ver_log))
            # the delay is the fixture's: the calibration's estimate holds for verification too
            va = align(ver_log.compass_arrays(), ver_log.reference_arrays(), ver_log.labels, r.sample_rate_hz,
                       _host_map(ver_log), delay=al.delay)
            vs = verification(va)
            if not vs.static.n or not vs.dynamic.n:
                raise CalibrationError("verification logged no static or no turning samples")
            rec.per_pose = {r.verification[i].name: {k: dataclasses.asdict(sc) for k, sc in d.items()}
                            for i, d in vs.per_pose.items()}

            enter("verdict")
            res = d.get("residual_rms_uT", {})
            values = {
                "static_heading_rmse": vs.static.rmse_deg, "dynamic_heading_rmse": vs.dynamic.rmse_deg,
                "static_heading_max_error": vs.static.max_abs_deg, "dynamic_heading_max_error": vs.dynamic.max_abs_deg,
                "spectral_radius": d.get("spectral_radius"),
                "fit_residual_rms": max((v for v in res.values() if v is not None), default=None),
                "fit_static_heading_rmse": d["heading"]["static"]["rmse_deg"],
                "fit_dynamic_heading_rmse": d["heading"]["dynamic"]["rmse_deg"],
                "stream_delay": delay_ms,
            }
            ms = V.judge(values, r)
            rec.measurements = [m.to_json() for m in ms]
            rec.verdict = V.verdict_of(ms)
            rec.reason = V.failed_reason(ms)
            _savez(run_dir / "verification_errors.npz", t=vs.t, error_deg=vs.error,
                                segment=vs.segment, pose=vs.pose, ref_heading=vs.ref_heading,
                                pose_names=np.array([p.name for p in r.verification]))
            files["verification_errors"] = run_dir / "verification_errors.npz"
        except (KeyboardInterrupt, asyncio.CancelledError, Aborted) as e:
            rec.verdict, rec.phase, rec.reason = V.ABORTED, phase, str(e) or "interrupted by the operator"
        except AxisAlarmError as e:
            if e.code == ESTOP_ALARM:
                rec.verdict, rec.phase, rec.reason = V.ABORTED, phase, f"emergency stop: {e}"
            else:
                rec.verdict, rec.phase, rec.reason = V.ERROR, phase, str(e)
        except (FixtureError, CalibrationError, OSError, sqlite3.Error, StoreError) as e:
            rec.verdict, rec.phase, rec.reason = V.ERROR, phase, str(e).splitlines()[0]
        finally:
            if rec.verdict == INCOMPLETE:       # an unexpected error is on its way out: say where it hit
                rec.phase, rec.reason = phase, "the run did not finish (unexpected error; see the station log)"
            status = {V.ERROR: "error", V.ABORTED: "aborted", INCOMPLETE: "error"}.get(rec.verdict, "done")
            enter("safe state", status=status)
            try:
                rec.safe_state_problems = await asyncio.wait_for(session.safe_state(), 60.0)
            except (Exception, asyncio.CancelledError) as e:    # never let cleanup hide the verdict
                rec.safe_state_problems = [f"safe state failed: {e!r}"]
            session.close()
            enter("record")
            rec.ended_utc = _utc()
            run_dir = run_dir or self.cfg.data_dir / (rec.serial or "unknown") / dir_name
            rec.run_dir = str(run_dir.resolve())
            rec.files = {k: {"path": str(Path(v).relative_to(run_dir)), "sha256": _sha256(v)}
                         for k, v in files.items() if Path(v).exists()}
            rec.save(run_dir / "record.json")
            report = write_report(rec, run_dir / "report.html")
            rec.phases.append({"name": "record", "status": "done", "seconds": round(time.monotonic() - t_phase, 4)})
            rec.save(run_dir / "record.json")   # again, with the time the record and report took
            store.save(rec)
            store.sync()
            store.close()
            self.progress.end()
        return RunResult(rec, run_dir, report)

    async def _log(self, session: FixtureSession, phase: str, poses) -> StreamRecorder:
        r = self.recipe
        session.reference.configure_sync(every=1)
        session.compass.start_stream(r.sample_rate_hz)
        rec = StreamRecorder(session.compass, session.reference, r.sample_rate_hz, self.time_scale)
        rec.start()
        try:
            await rec.wait_streams()
            for i, pose in enumerate(poses):
                await run_pose(session, rec, phase, i, pose,
                               lambda s, i=i, pose=pose: self.progress.say(
                                   phase, f"pose {i + 1}/{len(poses)} ({pose.name}): {s}"))
            rec.label(phase, -1, "transition")
            await rec.wait_fixture_s(0.2)
        finally:
            rec.stop()
            session.compass.stop_stream()
        rec.check()
        return rec

    @staticmethod
    def _save_streams(run_dir: Path, name: str, rec: StreamRecorder) -> dict[str, Path]:
        run_dir.mkdir(parents=True, exist_ok=True)
        b = rec.compass_arrays()
        ref = rec.reference_arrays()
        path = run_dir / f"{name}_streams.npz"
        lab = rec.labels
        last, host = _host_map(rec)
        _savez(path, counter=b.counter, mag=b.mag, acc=b.acc, heading=b.heading, pitch=b.pitch,
                            roll=b.roll, **{f"ref_{k}": v for k, v in ref.items()},
                            block_last_counter=last, block_host_t=host,
                            label_counter=np.array([x.counter for x in lab]),
                            label_pose=np.array([x.pose for x in lab]),
                            label_segment=np.array([x.segment for x in lab]))
        return {f"{name}_streams": path}


def _savez(path: Path, **arrays) -> None:
    """np.savez_compressed through a temporary file and a rename: never half a file."""
    import os
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _sha256(path) -> str:
    import hashlib
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _fit_doc(params) -> dict:
    return params.to_plain()


def _baselines(ds, field, done: str) -> dict:
    """The article's baselines fitted on the same data, for the record (never written to the unit)."""
    out = {}
    for m in ("dynamic", "multiposition", "ellipsoid"):
        if m == done:
            continue
        try:
            out[m] = _fit_doc(fit(ds, m, field, validate=False))
        except CalibrationError as e:
            out[m] = {"error": str(e)}
    return out


def _fixture_identity(cfg: FixtureConfig) -> dict:
    lines = {n: (f"{c.host}:{c.port}" if c.transport == "tcp" else str(c.port)) for n, c in cfg.lines.items()}
    comp = cfg.compass
    return {"axes": {n: {"profile": a.profile, "device_id": a.device_id, "line": a.line, "at": lines[a.line]}
                     for n, a in cfg.axes.items()},
            "reference": {"port": cfg.reference.serial.port},
            "compass": {"transport": comp.transport,
                        "at": comp.serial.port if comp.transport == "serial" and comp.serial else
                        (f"{comp.can.interface}:{comp.can.channel} node {comp.can.node}" if comp.can else "")}}


def _host_map(rec: StreamRecorder):
    last = np.array([int(b.counter[-1]) for b in rec.blocks]) if rec.blocks else np.zeros(0)
    return last, np.array(rec.block_host_t)
