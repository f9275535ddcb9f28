import datetime as dt

import numpy as np
import pytest

from compass_eol.calibration.errors import FieldError
from compass_eol.calibration.field import LocalField
from compass_eol.calibration.frames import (body_field, body_specific_force, dcm_nb, tilt_compensated_heading,
                                tilt_from_accel, wrap180)
from compass_eol.sim.kinematics import true_body_vectors


def test_wmm_test_vector():
    f = LocalField.from_wmm(42.283, -71.35, 1.0, dt.date(2028, 7, 4))
    assert f.horizontal_uT * 1000 == pytest.approx(20727, abs=1)
    assert f.inclination_deg == pytest.approx(65.990, abs=0.001)
    assert f.declination_deg == pytest.approx(-13.689, abs=0.001)


@pytest.mark.parametrize("kw", [dict(intensity_uT=50000.0, inclination_deg=60.0),
                                dict(intensity_uT=50.0, inclination_deg=95.0),
                                dict(intensity_uT=float("nan"), inclination_deg=60.0)])
def test_field_out_of_range(kw):
    with pytest.raises(FieldError):
        LocalField(**kw)


@pytest.mark.parametrize("inclination", [90.0, -90.0, 89.0])
def test_a_field_with_no_horizontal_part_to_take_a_heading_from_is_refused(inclination):
    with pytest.raises(FieldError, match="horizontal"):
        LocalField(50.0, inclination)
    assert LocalField(50.0, 87.0).horizontal_uT > 2.0          # a steep field, still a heading


def test_wrap180():
    np.testing.assert_allclose(wrap180([-180, 180, 190, -190, 540, 0.5]), [180, 180, -170, 170, 180, 0.5])


def test_level_accel_reads_minus_g():
    np.testing.assert_allclose(body_specific_force(0.0, 0.0), [0, 0, -9.80665])


@pytest.mark.parametrize("heading", [0.0, 37.0, 90.0, 135.0, 179.0, 181.0, 270.0, 359.5])
@pytest.mark.parametrize("pitch,roll", [(0, 0), (20, -15), (-45, 30), (60, 0), (0, -60), (-30, 55)])
def test_heading_recovered_at_known_attitude(heading, pitch, roll):
    h = body_field(heading, pitch, roll, 50.0, 66.0)
    f = body_specific_force(pitch, roll)
    assert wrap180(tilt_compensated_heading(h, f) - heading) == pytest.approx(0, abs=1e-9)
    p, r = tilt_from_accel(f)
    assert (p, r) == (pytest.approx(pitch, abs=1e-9), pytest.approx(roll, abs=1e-9))


def test_dcm_is_rotation_and_matches_independent_truth_model():
    rng = np.random.default_rng(3)
    hd, pt, rl = rng.uniform(0, 360, 50), rng.uniform(-60, 60, 50), rng.uniform(-60, 60, 50)
    c = dcm_nb(hd, pt, rl)
    np.testing.assert_allclose(c @ np.swapaxes(c, -1, -2), np.broadcast_to(np.eye(3), c.shape), atol=1e-12)
    h_sim, f_sim = true_body_vectors(hd, pt, rl, 50.0, 66.0)
    np.testing.assert_allclose(body_field(hd, pt, rl, 50.0, 66.0), h_sim, atol=1e-10)
    np.testing.assert_allclose(body_specific_force(pt, rl), f_sim, atol=1e-10)


def test_north_level_field_points_forward_and_down():
    np.testing.assert_allclose(body_field(0, 0, 0, 50.0, 60.0), [25.0, 0.0, 50.0 * np.sin(np.radians(60))], atol=1e-12)
    # Heading east: north is to the left (-y).
    assert body_field(90, 0, 0, 50.0, 0.0)[1] == pytest.approx(-50.0)
