"""Simulated units unlike the shipped kinds: the cases a calibration must hold on beyond the project's own good
units (issue 38). Each is a good unit of its seed with one thing changed, so that a figure that moves names
its cause. The accuracy and envelope benchmarks fit and verify each; ``recipe design`` searches across them.

| case | what differs |
|---|---|
| second_order | a second per-axis lag in cascade (a sensor with its own anti-alias filter): 25-40 ms and 10-20 ms |
| long_lag | housing eddy currents three times the good unit's: 100-150 ms |
| delay_2 | two output samples of transport delay (a buffered sensor bus) |
| delay_5_lag | five samples of delay on top of a 60-90 ms lag |
| rate_50 | a unit that samples at 50 Hz (its ADC oversampling 2) |
| rate_200 | a unit that samples at 200 Hz (oversampling 2) |
| high_latitude | a field of 58 uT at 78 deg inclination: 12 uT horizontal, heading twice as noisy as at the bench's |
| equator | a field of 32 uT at 5 deg inclination: nearly all horizontal, the vertical component small |
| soft_iron | soft iron of 12 % (the good units' 4 %), off the diagonal as well |
| steep_poses | calibrated and verified on poses tilted 45 deg instead of 30 |
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from compass_eol.calibration.dataset import Dataset
from compass_eol.calibration.field import LocalField

from .datasets import BENCH_FIELD, to_dataset
from .run import simulate_run
from .trajectory import TurnPlan
from .unit import UnitModel, make_unit

STEEP_POSES = ((0.0, 0.0), (-45.0, 0.0), (45.0, 0.0), (0.0, -45.0), (0.0, 45.0))


@dataclass(frozen=True)
class UnlikeCase:
    """One unlike unit: the unit, the field it is calibrated in, its sample rate and the poses it turns on."""

    name: str
    unit: UnitModel
    field: LocalField = BENCH_FIELD
    sample_rate_hz: float = 100.0
    #: The poses this unit is used on (None: the plan's own).
    poses: tuple[tuple[float, float], ...] | None = None

    def dataset(self, plan: TurnPlan, run_seed: int, own_poses: bool = True) -> Dataset:
        """A run of this unit through ``plan`` (``run_seed``: start headings, noise), on this case's own poses
        where it has them and ``own_poses`` (a recipe under design calibrates every unit on its own poses)."""
        if own_poses and self.poses is not None:
            plan = dataclasses.replace(plan, poses=self.poses)
        run = simulate_run(self.unit, plan, self.field.intensity_uT, self.field.inclination_deg,
                           self.sample_rate_hz, run_seed)
        return to_dataset(run, self.field, source=f"<sim unlike {self.name} run {run_seed}>")


def _changed(seed: int, **changes) -> UnitModel:
    return dataclasses.replace(make_unit("good", seed), **changes)


def unlike_cases(seed: int = 1) -> tuple[UnlikeCase, ...]:
    """The unlike cases, each from the good unit of ``seed`` (the module's table says what each changes)."""
    rng = np.random.default_rng([seed, 38])
    e = rng.uniform(-0.12, 0.12, (3, 3))
    return (
        UnlikeCase("second_order", _changed(seed, tau_s=rng.uniform(0.025, 0.040, 3),
                                            tau2_s=rng.uniform(0.010, 0.020, 3))),
        UnlikeCase("long_lag", _changed(seed, tau_s=rng.uniform(0.100, 0.150, 3))),
        UnlikeCase("delay_2", _changed(seed, delay_samples=2)),
        UnlikeCase("delay_5_lag", _changed(seed, delay_samples=5, tau_s=rng.uniform(0.060, 0.090, 3))),
        UnlikeCase("rate_50", _changed(seed, oversample=2), sample_rate_hz=50.0),
        UnlikeCase("rate_200", _changed(seed, oversample=2), sample_rate_hz=200.0),
        UnlikeCase("high_latitude", make_unit("good", seed), field=LocalField(58.0, 78.0)),
        UnlikeCase("equator", make_unit("good", seed), field=LocalField(32.0, 5.0)),
        UnlikeCase("soft_iron", _changed(seed, soft_iron=np.eye(3) + 0.5 * (e + e.T))),
        UnlikeCase("steep_poses", make_unit("good", seed), poses=STEEP_POSES),
    )
