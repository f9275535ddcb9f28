"""One simulated unit's raw sensor in its slot: its magnetometer and accelerometer at its own crystal's rate.

The truth (the table's and stage's attitude, the slot's mounting, the local field, a magnetised fixture)
goes through the unit's physics (hard and soft iron, misalignment, noise, lag: sim/physics.py) and comes
out as raw samples, numbered by the unit's own sample counter. The shipped firmware (sim/firmware.py)
and a factory's twin (sim/twin.py) both read their unit's samples here, so both see the same unit.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .kinematics import body_vectors
from .physics import CompassPhysics
from .unit import UnitModel

#: Orientation truth: times (n,) -> the unit's C_nb (body to NED), (n, 3, 3).
OrientationFn = Callable[[np.ndarray], np.ndarray]


class UnitSensor:
    """The raw samples of one unit, up to fixture time now, at the rate its firmware set."""

    def __init__(self, unit: UnitModel, orientation_fn: OrientationFn, intensity_uT: float, inclination_deg: float,
                 rng: np.random.Generator, now: float, rate_hz: float = 100.0):
        self.unit = unit
        self.orientation_fn = orientation_fn
        self.field = (intensity_uT, inclination_deg)
        self.rng = rng
        #: A magnetised fixture: a field that turns and tilts with the unit (body frame, uT).
        self.table_field_uT = np.zeros(3)
        #: The unit's sample counter: the number of the next sample.
        self.counter = 0
        #: Called with each block of samples a twin streams (counters, fixture times): the unit's SYNC OUT, which
        #: pulses once per streamed sample and drives the reference's SYNC IN (a factory's twin calls sync_out).
        self.sync_listeners: list[Callable[[np.ndarray, np.ndarray], None]] = []
        self.set_rate(rate_hz, now)

    def set_rate(self, rate_hz: float, now: float) -> None:
        """Sample at ``rate_hz`` (on the unit's own crystal, off by its clock_ppm) from ``now``."""
        self.rate_hz = float(rate_hz)
        #: The rate its samples really come at (fixture time).
        self.clock_hz = self.rate_hz * (1.0 + 1e-6 * self.unit.clock_ppm)
        self.physics = CompassPhysics(self.unit, self.clock_hz, self.rng)
        self._t_next = now

    def hold(self, now: float) -> None:
        """Take no samples before ``now`` (the unit was not sampling: booting)."""
        self._t_next = max(self._t_next, now)

    def due(self, now: float) -> int:
        """How many samples are due by ``now``."""
        return max(int((now - self._t_next) * self.clock_hz), 0)

    def skip(self, n: int) -> None:
        """Count ``n`` samples without computing them (a unit nobody reads)."""
        self._t_next += n / self.clock_hz
        self.counter += n

    def take(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The next ``n`` samples: (counters, fixture times, magnetometer uT (n, 3), accelerometer m/s^2 (n, 3))."""
        over = self.unit.oversample
        dt = 1.0 / (self.clock_hz * over)
        t = self._t_next + (np.arange(n * over) + 1) * dt
        self._t_next += n / self.clock_hz
        hb, fb = body_vectors(self.orientation_fn(t), *self.field)
        mag, acc = self.physics.step(hb + self.table_field_uT, fb)
        counters = self.counter + np.arange(n)
        self.counter += n
        return counters, t[over - 1::over], mag, acc

    def samples(self, now: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """Every sample due by ``now`` (None if none is)."""
        n = self.due(now)
        return self.take(n) if n > 0 else None

    def sync_out(self, counters: np.ndarray, t: np.ndarray) -> None:
        """The SYNC OUT pulses of streamed samples (a twin streams them)."""
        for fn in self.sync_listeners:
            fn(counters, t)
