"""The composition root the front ends share: a station config and a recipe, loaded once, checked against
each other, and the fixture they run on (a running simulator's endpoints, the station's own simulator
started in its own process, or the real devices the config names).

``open_station`` is the one way the command line, the panel and the benches build a station::

    with open_station("sim", "five_pose", data_dir=Path("data")) as opened:
        station = opened.station(progress=Progress(sys.stderr))
        ...
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

from compass_eol.fixture.config import FixtureConfig
from compass_eol.recipes.recipe import Recipe, load_recipe

from .config import StationConfig, load_station
from .preflight import check

if TYPE_CHECKING:
    from compass_eol.sim.process import SimProcess

    from .controller import Station
    from .progress import Progress

#: The fastest simulator clock a station takes (the benches run at 15-20x; the streams' blocks and the
#: drives' watchdogs are sized for that).
MAX_TIME_SCALE = 100.0


def check_time_scale(scale: float) -> float:
    """``scale`` if the simulator can run at it; ValueError naming the range otherwise."""
    if not 0 < scale <= MAX_TIME_SCALE:
        raise ValueError(f"{scale:g} is outside (0, {MAX_TIME_SCALE:g}]: the simulator's clock runs at most "
                         "that many times the wall clock")
    return scale


@dataclasses.dataclass(frozen=True)
class SimOptions:
    """Overrides of a simulated station's [sim] table (None: the table's own value)."""

    time_scale: float | None = None
    unit_kind: str | None = None
    unit_seed: int | None = None

    def __post_init__(self):
        if self.time_scale is not None:
            check_time_scale(self.time_scale)

    def overrides(self) -> dict:
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


@dataclasses.dataclass
class OpenStation:
    """What a front end runs: the config, the recipe, the fixture's endpoints and the simulator (if one
    was started here: ``close`` stops it)."""

    config: StationConfig
    #: None for a command about the fixture alone (doctor).
    recipe: Recipe | None
    fixture: FixtureConfig
    time_scale: float
    simulator: SimProcess | None = None

    def station(self, progress: Progress | None = None, operator: str = "", signals: bool = True) -> Station:
        """The Station on this fixture; a simulated fixture's lost time goes into its ERROR reasons."""
        from .controller import Station
        return Station(self.config, self.recipe, self.fixture, self.time_scale, progress, operator=operator,
                       signals=signals,
                       fixture_slipped=self.simulator.slipped_s if self.simulator is not None else None)

    def close(self) -> None:
        if self.simulator is not None:
            self.simulator.stop()
            self.simulator = None

    def __enter__(self) -> OpenStation:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_station(station: str | Path | StationConfig, recipe: str | Path | Recipe | None, *,
                 endpoints: str | Path | None = None, data_dir: Path | None = None,
                 sim: SimOptions = SimOptions()) -> OpenStation:
    """Load ``station`` and ``recipe`` (a path or a shipped name) once, check the recipe against the
    station before anything is started, connected or moved, and find the fixture: ``endpoints`` (a
    running ``compass-eol sim``), else the station's [sim] table's simulator, started now in its own
    process, else the real devices of the config. ``recipe`` None: the fixture alone (doctor)."""
    st = station if isinstance(station, StationConfig) else load_station(station)
    rc = recipe if isinstance(recipe, Recipe) or recipe is None else load_recipe(recipe)
    if rc is not None:
        check(rc, st)
    if data_dir is not None:
        st = dataclasses.replace(st, data_dir=Path(data_dir))
    return _with_fixture(st, rc, endpoints, sim)


def _with_fixture(st: StationConfig, rc: Recipe, endpoints, sim: SimOptions) -> OpenStation:
    from compass_eol.sim.endpoints import load_endpoints, with_endpoints
    if endpoints is not None:
        ep = load_endpoints(endpoints)
        return OpenStation(st, rc, with_endpoints(st.fixture, ep), float(ep["time_scale"]))
    if st.sim is None:
        return OpenStation(st, rc, st.fixture, 1.0)
    from compass_eol.sim.process import for_station
    process = for_station(st.fixture, st.sim, **sim.overrides())     # in its own process, as a real fixture is
    ep = process.start()
    return OpenStation(st, rc, with_endpoints(st.fixture, ep), process.sim.time_scale, process)
