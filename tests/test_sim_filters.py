"""The simulator's first-order filters agree with scipy.signal.lfilter (the oracle), split anywhere."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from compass_eol.sim.filters import CHUNK, first_order


@pytest.mark.parametrize("pole", [0.0, 0.35, 0.93, 0.999, -0.6, 0.8 + 0.4j, 0.97 * np.exp(0.3j)])
@pytest.mark.parametrize("n", [1, CHUNK - 1, CHUNK, 3 * CHUNK + 5, 2000])
def test_a_block_filters_as_lfilter_does_and_its_state_carries_to_the_next(pole, n):
    rng = np.random.default_rng(n)
    x = rng.normal(size=n) + (1j * rng.normal(size=n) if isinstance(pole, complex) else 0)
    zi, gain = 0.3 - 0.2j if isinstance(pole, complex) else 0.7, 1 - abs(pole) if abs(pole) < 1 else 0.5
    want, want_zf = lfilter([gain], [1.0, -pole], x, zi=[zi])
    got, zf = first_order(x, pole, gain, zi)
    assert np.allclose(got, want, rtol=1e-12, atol=1e-12) and np.isclose(zf, want_zf[0], rtol=1e-12, atol=1e-12)
    cut = n // 3                                         # the same samples from two blocks
    first, state = first_order(x[:cut], pole, gain, zi)
    second, _ = first_order(x[cut:], pole, gain, state)
    assert np.allclose(np.concatenate([first, second]), want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("ppm", [-50.0, 0.0, 80.0])
def test_a_units_samples_come_at_its_own_crystals_rate(ppm):
    """A unit's crystal is not the fixture's clock: over 1,000 fixture seconds at 100 Hz a unit 80 ppm fast
    gives 8 samples more, one 50 ppm slow 5 fewer (a paired slot's clock ratio is two of these)."""
    import dataclasses

    from compass_eol.sim.firmware import CompassFirmware
    from compass_eol.sim.sensor import UnitSensor
    from compass_eol.sim.kinematics import orientation
    from compass_eol.sim.unit import make_unit
    unit = dataclasses.replace(make_unit("good", 1), clock_ppm=ppm)
    level = lambda t: orientation(np.zeros_like(t), np.zeros_like(t), np.zeros_like(t))   # noqa: E731
    fw = CompassFirmware(UnitSensor(unit, level, 50.0, 60.0, np.random.default_rng(1), 0.0, 100.0), 0.0)
    for now in np.arange(1, 1001, 50.0):
        fw.tick(now)
    fw.tick(1000.0)
    assert fw.counter == pytest.approx(100_000 * (1 + ppm * 1e-6), abs=1)
