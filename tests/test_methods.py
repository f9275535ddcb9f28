import numpy as np
import pytest

from compass_eol.calibration.errors import InsufficientDataError, SensorFaultError
from compass_eol.sim.datasets import simulated_dataset
from compass_eol.calibration.fit import fit
from compass_eol.calibration.metrics import evaluate
from compass_eol.calibration.model import ArxParams, identity_params
from compass_eol.sim.unit import make_unit


def test_multiposition_beats_ellipsoid_statically(good_cal, good_ver):
    mp = evaluate(good_ver, fit(good_cal, "multiposition", validate=False))
    el = evaluate(good_ver, fit(good_cal, "ellipsoid", validate=False))
    raw = evaluate(good_ver, identity_params(100.0))
    assert raw.static.rmse_deg > 5
    assert mp.static.rmse_deg < 0.2 < el.static.rmse_deg     # ellipsoid cannot see misalignment
    assert mp.dynamic.rmse_deg > mp.static.rmse_deg          # lag is left


def test_ellipsoid_recovers_hard_iron(good_cal):
    p = fit(good_cal, "ellipsoid", validate=False)
    unit = make_unit("good", 1)
    # x and y are well covered by the turns; z only through +-30 deg of tilt at 66 deg dip.
    np.testing.assert_allclose(p.diagnostics["hard_iron_uT"][:2], unit.hard_iron_uT[:2], atol=0.1)
    assert p.diagnostics["hard_iron_uT"][2] == pytest.approx(unit.hard_iron_uT[2], abs=0.6)
    corrected = p.correct_mag(good_cal.mag[good_cal.static])
    assert np.linalg.norm(corrected, axis=1).mean() == pytest.approx(good_cal.field.intensity_uT, rel=2e-3)


def test_accel_correction_is_stored_and_removes_bias(good_cal):
    p = fit(good_cal, "multiposition", validate=False)
    assert p.accel is not None
    assert p.diagnostics["accel_tilt_residual_deg"] < 0.05
    p2 = ArxParams.from_json(p.to_json())
    np.testing.assert_allclose(p2.accel.A, p.accel.A)


def test_params_round_trip_all_methods(tmp_path, good_cal):
    for m in ("dynamic", "multiposition", "ellipsoid"):
        p = fit(good_cal, m, validate=False)
        p.save(tmp_path / f"{m}.json")
        q = ArxParams.load(tmp_path / f"{m}.json")
        assert q.method == m and len(q.a) == len(p.a) and len(q.b) == len(p.b)
        np.testing.assert_allclose(q.correct_mag(good_cal.mag[:500]), p.correct_mag(good_cal.mag[:500]))


def test_level_only_data_is_insufficient(good_cal):
    with pytest.raises(InsufficientDataError):
        fit(good_cal.select(good_cal.pose == 0), "multiposition")


def test_dead_axis_is_named():
    ds = simulated_dataset("dead_axis", 1, 5)
    axis = "xyz"[make_unit("dead_axis", 1).dead_axis]
    for m in ("dynamic", "multiposition", "ellipsoid"):
        with pytest.raises(SensorFaultError, match=f"magnetometer axis {axis} does not respond"):
            fit(ds, m)


def test_static_map_reports_hard_iron(good_cal):
    unit = make_unit("good", 1)
    for m in ("multiposition", "dynamic"):
        d = fit(good_cal, m, validate=False).diagnostics
        np.testing.assert_allclose(d["static_map"]["hard_iron_uT"], unit.hard_iron_uT, atol=0.1)
