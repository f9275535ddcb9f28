from pathlib import Path

import numpy as np
import pytest

from compass_eol.calibration.dataset import Dataset
from compass_eol.calibration.field import LocalField
from compass_eol.sim.kinematics import true_body_vectors
from compass_eol.sim.trajectory import TurnPlan, build_trajectory
from compass_eol.sim.datasets import simulated_dataset

from .helpers import SIM_SCALE
from .pg import pg_url  # noqa: F401  (the PostgreSQL fixture, for every test module)

FIELD = LocalField(50.0, 60.0)
K_LAG = np.array([[1.05, 0.03, -0.02], [0.03, 0.97, 0.01], [-0.02, 0.01, 1.02]])
O_LAG = np.array([8.0, -5.0, 3.0])


def lag_unit_dataset(alpha: float, noise_uT: float, seed: int = 0, plan: TurnPlan = TurnPlan()):
    """The analytic unit v_k = alpha v_{k-1} + (1 - alpha)(K h_k + o), exact reference, 100 Hz.

    Returns the dataset and the true body field h.
    """
    rng = np.random.default_rng(seed)
    tr = build_trajectory(plan, 100.0, rng.uniform(0, 360, len(plan.poses)))
    h, f = true_body_vectors(tr.heading, tr.pitch, tr.roll, FIELD.intensity_uT, FIELD.inclination_deg)
    u = h @ K_LAG.T + O_LAG
    v = np.empty_like(u)
    for p in np.unique(tr.pose):
        prev = None
        for k in np.flatnonzero(tr.pose == p):
            prev = u[k] if prev is None else alpha * prev + (1 - alpha) * u[k]
            v[k] = prev
    v = v + rng.normal(0, noise_uT, v.shape)
    ds = Dataset(t=tr.t, pose=tr.pose, segment=tr.segment, ref_heading=tr.heading, ref_pitch=tr.pitch,
                 ref_roll=tr.roll, mag=v, acc=f, sample_rate_hz=100.0, field=FIELD, source="<lag unit>")
    return ds, h


@pytest.fixture(scope="session")
def good_cal():
    return simulated_dataset("good", 1, 101)


@pytest.fixture(scope="session")
def good_ver():
    return simulated_dataset("good", 1, 201)


# -- stores and the browser, shared by several test modules -------------------------------------

@pytest.fixture(params=["sqlite", "postgresql"])
def store(request, tmp_path):
    """An empty results store, once SQLite and once the test PostgreSQL database."""
    from compass_eol.results.store import PostgresStore, SqliteStore
    if request.param == "sqlite":
        s = SqliteStore(tmp_path / "r.sqlite")
    else:
        url, _ = request.getfixturevalue("pg_url")
        s = PostgresStore(url)
    yield s
    s.close()


def _verification(rng, slope: float) -> dict:
    """A run's static dwell samples at 10, 100, 190 and 280 deg (the reference's headings), its heading error
    rising with the heading."""
    ref = np.repeat([10.0, 100.0, 190.0, 280.0], 40) + rng.normal(0, 0.05, 160)
    err = slope * ref + rng.normal(0, 0.05, 160)
    return {"pose": [0] * 160, "segment": ["static"] * 160, "ref_heading": ref.round(3).tolist(),
            "error_deg": err.round(3).tolist()}


@pytest.fixture
def study_store(tmp_path):
    """The path of a SQLite store of runs to study: six units with verification dwells, a golden unit's 22
    checks (the 21st one off), three units tested twice."""
    from compass_eol.results.store import SqliteStore

    from .helpers import doc
    rng = np.random.default_rng(2)
    docs = [doc(i, f"U{i:03d}", series={"verification": _verification(rng, 0.001)}) for i in range(6)]
    values = np.concatenate([0.12 + rng.normal(0, 0.003, 20), [0.16, 0.12]])
    docs += [doc(100 + i, "GLD1", "GOLDEN-PASS", "golden", float(v)) for i, v in enumerate(values)]
    for j, verdicts in enumerate([("PASS", "PASS"), ("FAIL", "PASS"), ("FAIL", "FAIL")]):
        docs += [doc(200 + 2 * j + k, f"A{j}", v) for k, v in enumerate(verdicts)]
    db = tmp_path / "r.sqlite"
    s = SqliteStore(db)
    s.save_many(docs)
    s.close()
    return str(db)


@pytest.fixture
def browser():
    """A function that starts a headless Chromium (skipped where there is none); each is quit after the test."""
    from compass_eol.panel.browser import BrowserMissing, chromium

    from .pg import require_service
    made = []

    def make():
        try:
            d = chromium(1400, 1000)
        except BrowserMissing as e:
            require_service(str(e))
        d.set_page_load_timeout(30)
        made.append(d)
        return d
    yield make
    for d in made:
        d.quit()


# -- simulated fixture ---------------------------------------------------------------------

SIM_STATION = Path(__file__).resolve().parents[1] / "compass_eol" / "stations" / "sim.toml"


@pytest.fixture
def sim_factory():
    """Start simulated fixtures of stations/sim.toml (fast clock); all are stopped after the test."""
    import dataclasses

    from compass_eol.sim.fixture import SimulatedFixture
    from compass_eol.stations.config import load_station

    started = []

    def make(**over):
        st = load_station(SIM_STATION)
        sim = dataclasses.replace(st.sim, **{"time_scale": 10.0, **over})
        fx = SimulatedFixture(st.fixture, sim)
        fx.start()
        started.append(fx)
        return fx

    yield make
    for fx in started:
        fx.stop()
        assert not fx.errors, f"simulator tick raised: {fx.errors[0]!r}"


@pytest.fixture
def sim_ep(tmp_path):
    """In-process simulated fixtures of stations/sim.toml and their endpoints files, for `run --endpoints`:
    ``sim, ep = sim_ep(**sim_overrides)`` (time_scale SIM_SCALE unless given); all are stopped after the test."""
    import dataclasses

    from compass_eol.sim.fixture import SimulatedFixture
    from compass_eol.stations.config import load_station

    started = []

    def make(**over):
        st = load_station(SIM_STATION)
        sim = SimulatedFixture(st.fixture, dataclasses.replace(st.sim, **{"time_scale": SIM_SCALE, **over}))
        sim.start()
        started.append(sim)
        ep = tmp_path / f"ep{len(started)}.json"
        sim.write_endpoints(ep)
        return sim, ep

    yield make
    for s in started:
        s.stop()
        assert not s.errors


# -- the suite's lanes ---------------------------------------------------------------------
# Every test is in one lane (pyproject.toml's markers; docs/testing.md): ``unit`` (no simulator, browser,
# database or built wheel), ``sim`` (a simulated fixture, in this process or another), ``browser``
# (Debian's Chromium), ``pg`` (the machine's PostgreSQL), ``wheel`` (a built wheel in a fresh venv).
# A module declares its lane with ``pytestmark``, a test its own with a decorator; ``pg`` and
# ``browser`` also follow from the fixtures a test takes; ``unit`` is what is left. ``slow`` is apart:
# a test that takes more than about 4 s on an idle 2-core host, whatever its lane (docs/testing.md).

LANES = ("wheel", "browser", "pg", "sim", "unit")


def _lane(item) -> str:
    own = {m.name for m in item.iter_markers()}
    names = set(getattr(item, "fixturenames", ()))
    if "browser" in names:
        own.add("browser")
    if "pg_url" in names or "[postgresql" in item.nodeid:
        own.add("pg")
    return next((lane for lane in LANES if lane in own), "unit")


def pytest_collection_modifyitems(config, items):
    for item in items:
        lane = _lane(item)
        item.add_marker(lane)
        item.user_properties.append(("lane", lane))


@pytest.fixture(autouse=True)
def _heap_frozen_before_each_test():
    """What earlier tests left in this worker is collected once and frozen out of the collector's view. A
    worker's heap grows with every module it has run (about 190,000 objects after two modules), and a full
    collection of it paused the simulator and the station in this process for 160 ms on an idle host, several
    times that beside busy loops: long enough for a drive's watchdog (0.5 s) to stop an axis. Frozen, a test's
    collections see only its own objects (49 ms at most on the same modules)."""
    import gc
    gc.collect()
    gc.freeze()


@pytest.fixture(autouse=True)
def _unit_lane_starts_no_simulator(request, monkeypatch):
    """A test in the unit lane that starts a simulator in this process fails, naming the decorator it lacks:
    ``make check`` picks tests by lane, so a lane must say what the test needs."""
    if dict(request.node.user_properties).get("lane") != "unit":
        return

    def refuse(*args, **kwargs):
        raise AssertionError(f"{request.node.nodeid} starts a simulator but is in the unit lane: "
                             "mark it (or its module) with pytest.mark.sim")

    import compass_eol.sim.fixture
    import compass_eol.sim.process
    monkeypatch.setattr(compass_eol.sim.fixture.SimulatedFixture, "start", refuse)
    monkeypatch.setattr(compass_eol.sim.process.SimProcess, "start", refuse)
