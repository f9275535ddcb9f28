"""Recipes: the shipped ones load; a bad one is refused with file, key and reason before any motion."""

from pathlib import Path

import pytest

from compass_eol.recipes.recipe import RecipeError, load_recipe

from .helpers import ROOT, cli

FIVE = ROOT / "compass_eol" / "recipes" / "five_pose.toml"


def test_shipped_recipes_load():
    r = load_recipe(FIVE)
    assert [p.name for p in r.poses] == ["level", "pitched forward", "pitched back", "rolled left", "rolled right"]
    assert [(p.pitch_deg, p.roll_deg) for p in r.poses] == [(0, 0), (-30, 0), (30, 0), (0, -30), (0, 30)]
    assert r.poses[0].headings_deg == tuple(45.0 * i for i in range(8))
    assert str(r.limit("static_heading_rmse")) == "x <= 0.5 deg"
    assert str(r.limit("dynamic_heading_rmse")) == "x <= 2.5 deg"
    assert len(r.sha256) == 64 and r.method == "dynamic" and (r.p, r.q) == (2, 1)
    assert load_recipe(ROOT / "compass_eol" / "recipes" / "quick.toml").verification[0].turns_dps == (30.0,)


def test_limits_fail_missing_and_nan_values():
    lim = load_recipe(FIVE).limit("static_heading_rmse")
    assert lim.check(0.5) and not lim.check(0.51) and not lim.check(None) and not lim.check(float("nan"))


def _edit(tmp_path, old, new, count=1):
    text = FIVE.read_text()
    assert old in text, old
    f = tmp_path / "r.toml"
    f.write_text(text.replace(old, new, count))
    return f


@pytest.mark.parametrize("old, new, message", [
    ('p = 2', 'p = 2\nwobble = 1', r"calibration.wobble: unknown key"),
    ('sample_rate_hz = 100', 'sample_rate_hz = 120', r"logging.sample_rate_hz: 120 is not one of 50, 100, 200"),
    ('pitch_deg = -30.0', 'pitch_deg = -60.0', r"calibration.poses\[1\].pitch_deg: -60.0 is outside"),
    ('dwell_s = 2.0\nsettle_s = 0.5\n\n[[calibration', 'dwell_s = "2"\nsettle_s = 0.5\n\n[[calibration',
     r"calibration.dwell_s: expected float"),
    ('name = "dynamic_heading_rmse"', 'name = "dynamic_heading_rmse_x"', r"limits\[1\].name: 'dynamic_heading_rmse_x'"),
    ('units = "uT"', 'units = "nT"', r"limits\[4\].units: fit_residual_rms is measured in 'uT'"),
    ('turns_dps = [30.0]', 'turns_dps = []', None),
    ('method = "dynamic"', 'method = "magic"', r"calibration.method: 'magic' is not one of"),
])
def test_bad_recipe_names_file_key_and_reason(tmp_path, old, new, message):
    f = _edit(tmp_path, old, new, count=2 if "turns_dps" in old else 1)
    with pytest.raises(RecipeError, match=message or "at least one pose needs a full turn"):
        load_recipe(f)


def test_missing_required_limit(tmp_path):
    text = FIVE.read_text()
    start = text.index('[[limits]]\nname = "dynamic_heading_rmse"')
    end = text.index("[[limits]]", start + 5)
    f = tmp_path / "r.toml"
    f.write_text(text[:start] + text[end:])
    with pytest.raises(RecipeError, match="missing the dynamic_heading_rmse limit"):
        load_recipe(f)


@pytest.mark.sim
def test_cli_refuses_a_bad_recipe_before_any_motion(tmp_path):
    f = _edit(tmp_path, 'roll_deg = 30.0', 'roll_deg = 30.0\npitch_deg = 40.0')
    r = cli(
        "run", "--station", ROOT / "compass_eol" / "stations" / "sim.toml", "--recipe", f, "--data-dir", tmp_path / "d"
    )
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and str(f) in r.stderr
    assert not (tmp_path / "d").exists()


def test_level_only_recipe_is_refused_for_the_dynamic_model(tmp_path):
    text = Path(ROOT / "compass_eol" / "recipes" / "quick.toml").read_text()
    f = tmp_path / "r.toml"
    f.write_text(text.replace("pitch_deg = -30.0", "pitch_deg = 0.0").replace("roll_deg = 30.0", "roll_deg = 0.0"))
    with pytest.raises(RecipeError, match="at least two tilts"):
        load_recipe(f)


def test_fast_recipe_is_the_benchmarked_candidate_with_five_poses_gates():
    """recipes/fast.toml is what `bench recipe` scored (docs/benchmarks.md), at most half five_pose's
    calibration motion, and its verification and limits are five_pose's: the gate is not weakened."""
    from compass_eol.bench.recipes import FAST, FIVE_POSE, candidate
    from compass_eol.stations.config import load_station
    from compass_eol.stations.sequence import planned_fixture_s
    five, fast = load_recipe(FIVE_POSE), load_recipe(FAST)
    assert fast.poses == candidate(five, "five", 3, 1.0, 60.0).poses
    assert fast.verification == five.verification and fast.limits == five.limits
    assert (fast.method, fast.p, fast.q) == (five.method, five.p, five.q)
    tilt = load_station("sim").fixture.axes["pitch"]
    motion = [planned_fixture_s(tilt.max_speed_dps, tilt.accel_dps2, r.poses) for r in (five, fast)]
    assert motion[1] <= 0.5 * motion[0]
