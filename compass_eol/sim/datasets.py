"""Simulated calibration datasets: the simulator's logged run as a calibration Dataset."""

from __future__ import annotations

from compass_eol.sim.run import SimRun, simulate_run
from compass_eol.sim.trajectory import TurnPlan
from compass_eol.sim.unit import make_unit

from compass_eol.calibration.dataset import Dataset
from compass_eol.calibration.field import LocalField

#: Field of the benchmarks and the demo: the WMM test vector (Natick MA, 1 km,
#: 2028-07-04), a low horizontal field (20.7 uT) that makes heading noisy.
BENCH_FIELD = LocalField(50.93984, 65.98988)


def to_dataset(run: SimRun, field: LocalField, source: str = "<sim>") -> Dataset:
    return Dataset(t=run.t, pose=run.pose, segment=run.segment, ref_heading=run.ref_heading,
                   ref_pitch=run.ref_pitch, ref_roll=run.ref_roll, mag=run.mag, acc=run.acc,
                   sample_rate_hz=run.sample_rate_hz, field=field, source=source)


def simulated_dataset(kind: str = "good", unit_seed: int = 1, run_seed: int = 0,
                      plan: TurnPlan = TurnPlan(), field: LocalField = BENCH_FIELD,
                      sample_rate_hz: float = 100.0) -> Dataset:
    unit = make_unit(kind, unit_seed)
    run = simulate_run(unit, plan, field.intensity_uT, field.inclination_deg, sample_rate_hz, run_seed)
    return to_dataset(run, field, source=f"<sim {kind} unit {unit_seed} run {run_seed}>")
