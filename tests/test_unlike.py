"""The unlike simulated units (sim/unlike.py) are what they say: a second pole that slows the sensor, their own
sample rate, field and poses; and the shipped kinds' samples are what they were without a second pole."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from compass_eol.sim.physics import CompassPhysics
from compass_eol.sim.trajectory import TurnPlan
from compass_eol.sim.unit import make_unit
from compass_eol.sim.unlike import STEEP_POSES, unlike_cases

CASES = {case.name: case for case in unlike_cases(4)}
PLAN = TurnPlan(poses=((0.0, 0.0), (-30.0, 0.0), (0.0, 30.0)), static_points=4, dwell_s=1.0)


def _step_response(unit, n: int = 400) -> np.ndarray:
    """x axis's output for a 10 uT step in x at sample 10, noise and quantisation off."""
    unit = dataclasses.replace(unit, mag_noise_uT=0.0, mag_lsb_uT=1e-9, hard_iron_uT=np.zeros(3),
                               soft_iron=np.eye(3), misalignment_deg=np.zeros(3))
    phys = CompassPhysics(unit, 100.0, np.random.default_rng(0))
    h = np.zeros((n * unit.oversample, 3))
    h[10 * unit.oversample:, 0] = 10.0
    return phys.step(h, np.zeros_like(h))[0][:, 0]


def test_a_second_pole_in_cascade_slows_the_rise_and_still_settles_on_the_field():
    first = make_unit("good", 4)
    second = dataclasses.replace(first, tau2_s=np.full(3, 0.02))
    a, b = _step_response(first), _step_response(second)
    assert a[-1] == pytest.approx(10.0, abs=1e-6) and b[-1] == pytest.approx(10.0, abs=1e-6)
    rise = slice(11, 30)
    assert np.all(b[rise] < a[rise])                              # later at every sample of the rise
    assert np.diff(b[10:13])[0] < 0.6 * np.diff(a[10:13])[0]     # and S-shaped: it starts slowly


def test_a_unit_without_a_second_pole_gives_the_samples_it_gave_before_it_had_one():
    unit = make_unit("good", 4)
    assert not np.any(unit.tau2_s)
    out = _step_response(unit)
    alpha = np.exp(-1.0 / (100.0 * unit.oversample * unit.tau_s[0]))
    internal = np.zeros(400 * unit.oversample)                  # the first-order lag alone, by its recursion
    for k in range(10 * unit.oversample, len(internal)):
        internal[k] = alpha * internal[k - 1] + (1 - alpha) * 10.0
    assert out == pytest.approx(internal.reshape(-1, unit.oversample).mean(axis=1), abs=1e-9)


@pytest.mark.parametrize("name, rate, intensity, tilt", [("rate_50", 50.0, None, 30.0),
                                                          ("rate_200", 200.0, None, 30.0),
                                                          ("high_latitude", 100.0, 58.0, 30.0),
                                                          ("steep_poses", 100.0, None, 45.0)])
def test_an_unlike_units_run_has_its_own_rate_field_and_poses(name, rate, intensity, tilt):
    case = CASES[name]
    ds = case.dataset(PLAN, 7)
    assert ds.sample_rate_hz == rate and np.median(np.diff(ds.t)) == pytest.approx(1.0 / rate, rel=1e-3)
    if intensity is not None:
        assert ds.field.intensity_uT == intensity
    assert np.max(np.abs(ds.ref_pitch)) == pytest.approx(tilt, abs=0.5)
    assert case.poses == (STEEP_POSES if name == "steep_poses" else None)
    if case.poses is not None:                                  # a recipe under design: its own poses
        assert np.max(np.abs(case.dataset(PLAN, 7, own_poses=False).ref_pitch)) == pytest.approx(30.0, abs=0.5)


def test_the_unlike_cases_are_ten_each_a_good_unit_with_one_thing_changed():
    good = make_unit("good", 4)
    assert len(CASES) == 10
    assert np.array_equal(CASES["delay_2"].unit.hard_iron_uT, good.hard_iron_uT)
    assert CASES["delay_2"].unit.delay_samples == 2 and CASES["second_order"].unit.tau2_s.min() >= 0.010
    assert np.abs(CASES["soft_iron"].unit.soft_iron - np.eye(3)).max() > 0.05
