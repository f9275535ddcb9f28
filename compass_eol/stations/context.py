"""What the phases and the record phase see of the station: a narrow, frozen run context (OpenHTF's
``TestApi``, "protecting internal-only structures"), never the Station itself.

The Station builds one when it is built and hands it to each unit's Cycle, to the fixture's SlotCycle and
to the record phase (Filing). The phases read the station's config, the recipe, the fixture, the
simulator's time scale, the operator's progress, the fit workers and a simulated fixture's lost time
through it; the run guard, the heartbeat, the stop requests and the estimate of the next run stay the
controller's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING

from .phases import StationFault

if TYPE_CHECKING:
    from compass_eol.fixture.config import FixtureConfig
    from compass_eol.recipes.recipe import Recipe

    from .config import StationConfig
    from .fitjob import FitDone, FitJob
    from .progress import Progress
    from .workers import FitWorkers


@dataclasses.dataclass(frozen=True)
class RunContext:
    """The station as a run sees it: read-only, the same for every cycle of one Station."""

    cfg: StationConfig
    recipe: Recipe
    fixture: FixtureConfig
    #: The simulator's clock against the wall (1.0 on real hardware).
    time_scale: float
    #: Where the operator sees the run (a terminal's line, the panel's screen).
    progress: Progress
    #: The fit workers of a multi-slot fixture (threads on a one-unit station).
    workers: FitWorkers
    #: A simulated fixture's lost time: wall seconds its clock has stood still so far (SimProcess.slipped_s),
    #: read without a call; an ERROR while it slipped says so. None on real hardware.
    slipped: Callable[[], float] | None = None

    def slipped_now(self) -> float | None:
        return self.slipped() if self.slipped is not None else None

    async def fitting(self, job: FitJob) -> FitDone:
        """One unit's fit job (stations/fitjob.py): in a worker process on a multi-slot fixture (N fits
        side by side), in a thread otherwise; bounded by FIT_TIMEOUT_S either way."""
        from concurrent.futures.process import BrokenProcessPool

        from .cycle import FIT_TIMEOUT_S
        from .fitjob import run_fit_job
        await self.workers.ready()
        try:
            return await self.workers.run("fitting", FIT_TIMEOUT_S, run_fit_job, job)
        except BrokenProcessPool as e:          # a worker died (out of memory, killed): the station's fault
            self.workers.close()
            raise StationFault(f"the fit worker process died: {e}") from None
