"""A SIGTERM is never lost: sent at two dozen points spread over a run, every run ends ABORTED, its axes
stopped and its stage level. The points are the run's own progress events (not wall times), and the
signal is a real one, through the guard's handler."""

from __future__ import annotations

import os
import signal

import pytest

from compass_eol.stations.progress import Progress

from .helpers import run_station

pytestmark = pytest.mark.sim

POINTS = 24


class Events(Progress):
    """Counts the run's progress events; sends SIGTERM to this process at event ``at``."""

    def __init__(self, at: int | None = None):
        super().__init__(stream=open(os.devnull, "w"), live=False)
        self.at, self.seen, self.where = at, [], ""

    def _event(self, what: str) -> None:
        if self.at is not None and len(self.seen) == self.at:
            self.where = what
            os.kill(os.getpid(), signal.SIGTERM)
        self.seen.append(what)

    def say(self, phase, detail=""):
        super().say(phase, detail)
        self._event(f"{phase} {detail}".strip())

    def at_pose(self, phase, index, count, name):
        super().at_pose(phase, index, count, name)
        self._event(f"{phase} pose {index + 1}")


@pytest.fixture(scope="module")
def events(tmp_path_factory) -> int:
    """How many progress events a whole run has before its record phase (from there on the safe state
    has been reached, and a signal is only noted)."""
    probe = Events()
    res, *_ = run_station(tmp_path_factory.mktemp("count"), progress=lambda sim: probe)
    assert res.record.verdict == "PASS"
    return next(i for i, e in enumerate(probe.seen) if e.startswith("record"))


@pytest.mark.parametrize("k", range(POINTS))
@pytest.mark.slow
def test_sigterm_at_any_point_of_a_run_is_aborted_with_the_axes_safe(tmp_path, events, k):
    at = k * max(events - 1, 1) // POINTS           # spread from the first event to the last
    prog = Events(at)
    res, _, moving, tilt = run_station(tmp_path, progress=lambda sim: prog)
    rec = res.record
    assert prog.where, f"event {at} of {events} was never reached"
    assert rec.verdict == "ABORTED", (prog.where, rec.verdict, rec.reason)
    assert "SIGTERM received" in rec.reason
    assert rec.phase == prog.where.split()[0], (prog.where, rec.phase)    # it stopped there, not phases later
    assert not moving and all(abs(t) < 0.1 for t in tilt), (prog.where, moving, tilt)


@pytest.mark.slow
def test_a_commit_slower_than_its_reply_wait_is_recorded_as_the_unit_reports_it(tmp_path):
    """The flash write takes 5 s of wall time, the driver waits 2 s for COMMIT's reply: the write-back is
    an error, and the record says what the unit holds once it is done: the new block, committed."""
    from compass_eol.sim.faults import FaultSpec
    res, sim, moving, tilt = run_station(tmp_path, faults=(FaultSpec("slow_commit", "compass", 5.0 * 20.0),))
    p = res.record.params
    assert res.record.verdict == "ERROR" and res.record.phase == "write-back"
    assert "no reply to commit" in p["write_back_error"]
    assert p["held"]["source"] == "committed" and p["held"]["crc32"] == p["written_crc32"], p
    assert p["committed"] is True
    assert sim.firmware.source == 2 and not moving


@pytest.mark.slow
def test_a_commit_of_40_s_is_waited_for_and_recorded_committed_with_the_crc_the_unit_holds(tmp_path):
    """40 s of the unit's time (4 s of wall time at 10x): the commit's reply is late (the driver waits 2 s),
    and the station asks the unit until it is done, within safety.commit_timeout_s (default 120 s)."""
    from compass_eol.sim.faults import FaultSpec
    res, sim, moving, tilt = run_station(tmp_path, faults=(FaultSpec("slow_commit", "compass", 40.0),),
                                         time_scale=10.0)
    p = res.record.params
    assert res.record.verdict == "ERROR" and "no reply to commit" in p["write_back_error"], p
    assert p["held"] == {"source": "committed", "crc32": p["written_crc32"]}, p
    assert p["committed"] is True
    assert sim.firmware.source == 2 and not moving


@pytest.mark.slow
def test_a_commit_longer_than_the_unit_may_take_is_recorded_as_the_unit_then_reports_it(tmp_path):
    """When the station stops waiting (safety.commit_timeout_s after the COMMIT) it asks the unit again:
    the block is written, not committed, and the unit still busy (its 80 s are 8 s of wall time at 10x)."""
    from compass_eol.sim.faults import FaultSpec
    res, sim, moving, tilt = run_station(tmp_path, faults=(FaultSpec("slow_commit", "compass", 80.0),),
                                         time_scale=10.0, safety={"commit_timeout_s": 25.0})
    p = res.record.params
    held = p["held"]
    assert (held["source"], held["crc32"]) == ("written, not committed", p["written_crc32"]), p
    assert "safety.commit_timeout_s" in held["busy"] and p["committed"] is False


@pytest.mark.slow
def test_a_run_that_ends_before_write_back_records_what_the_unit_holds(tmp_path):
    from compass_eol.sim.faults import FaultSpec
    res, *_ = run_station(tmp_path, faults=(FaultSpec("stuck", "azimuth", at_s=45.0),))
    assert res.record.verdict == "ERROR" and res.record.params["held"]["source"] == "factory", res.record.params
