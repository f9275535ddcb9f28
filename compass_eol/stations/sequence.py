"""Running a recipe's poses on the fixture: tilt, static points with dwell, turns; labelling the streams.

Per pose: tilt the stage (logged, labelled transition: the alignment uses
these moves), settle, then for each static point dwell (static) and move to
the next one at the turn rate (dynamic), settling after each move; the last
move closes the turn. A verification pose then makes its full turns. The
turntable does not unwind between poses (each starts where the last ended);
homing at the start of the next unit unwinds it. Every wait is bounded by the
distance actually left to go (FixtureSession.move_to).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from compass_eol.fixture.errors import DeviceIOError
from compass_eol.recipes.recipe import Pose

from compass_eol.streams.aligned import MAX_REFERENCE_GAP_S, reference_gap
from .progress import Step
from compass_eol.streams.recorder import StreamRecorder

SETTLE_AFTER_TILT_S = 0.5
#: How far the reference may disagree with a commanded tilt or turn, deg: beyond it the axis did not
#: move as it reports (a slipping coupling, a stuck stage), and nothing logged after it is worth fitting.
MOTION_CHECK_DEG = 3.0
#: The reference is judged once its last samples are still (the fixture has settled, so a reference that
#: still shows motion is behind: a loaded host, a late reader): this many samples within STILL_DEG.
STILL_SAMPLES = 20
STILL_DEG = 0.3
#: Wall seconds the check waits, at most, for a reference that is behind to show the settled fixture.
CATCH_UP_S = 3.0


class MotionMismatch(DeviceIOError):
    """An axis reports a move the reference attitude did not see."""


async def reference_settled(rec: StreamRecorder) -> None:
    """Wait (bounded) until the reference's newest samples show a still fixture: the moves are over when
    this is asked, so motion in them means the stream is behind, not that the fixture is moving. The
    judgement is then on what the reference reported, whatever the host was doing."""
    import asyncio
    import time
    deadline = time.monotonic() + CATCH_UP_S
    while time.monotonic() < deadline:
        if rec.reference_still(STILL_SAMPLES, STILL_DEG):
            return
        rec.check()
        await asyncio.sleep(0.02)


async def judged(check: Callable[[], None], rec: StreamRecorder) -> None:
    """``check`` of a move against the reference, asked again for up to CATCH_UP_S (wall) while it finds
    a mismatch: a reference behind the fixture (a loaded host, its samples still in the port's buffer) can
    look still at the pose before the move, and shows the move late; a stage that did not move never does."""
    import asyncio
    import time
    deadline = time.monotonic() + CATCH_UP_S
    while True:
        try:
            return check()
        except MotionMismatch:
            if time.monotonic() >= deadline:
                raise
        rec.check()
        await asyncio.sleep(0.02)


def check_reference(rec: StreamRecorder, since: int) -> None:
    """Before an axis is blamed: the reference samples the check judged it on, from sample ``since`` on,
    must have no hole a fit would refuse (a dropout: the samples either side of a hole over a full turn
    show the same heading). One there is the reference's fault, worded as wherever else a dropout is
    found: the axis may have moved as commanded while the reference did not report it. A reference that
    went silent or stale is behind the compass: wait_reference, before every check, names it."""
    gap, at = rec.reference_hole_since(since)
    if gap > MAX_REFERENCE_GAP_S:
        raise reference_gap(gap, at, rec.reference.name)


def check_tilt(session, rec: StreamRecorder, pitch: float, roll: float) -> None:
    ref = rec.latest_reference()
    if ref is None:
        return
    for name, want, got in (("pitch", pitch, ref.pitch), ("roll", roll, ref.roll)):
        if abs(got - want) > MOTION_CHECK_DEG:
            raise MotionMismatch(session.axes[name].name, f"reports {want:+.1f} deg, the reference reads "
                                 f"{got:+.1f} deg: the stage did not tilt (stuck or slipping?)")


def check_turn(session, rec: StreamRecorder, since: int, commanded: float) -> None:
    turned = rec.reference_turn_since(since)
    if abs(turned - commanded) > MOTION_CHECK_DEG:
        check_reference(rec, since)
        raise MotionMismatch(session.axes["azimuth"].name, f"turned {commanded:+.1f} deg as commanded, the "
                             f"reference turned {turned:+.1f} deg: the table did not turn (stuck or slipping?)")


def move_time(distance_deg: float, rate_dps: float, accel_dps2: float) -> float:
    """Duration of a trapezoidal (or triangular) move, s."""
    d = abs(distance_deg)
    if d == 0:
        return 0.0
    t_acc = rate_dps / accel_dps2
    if accel_dps2 * t_acc ** 2 >= d:
        return 2.0 * math.sqrt(d / accel_dps2)
    return 2.0 * t_acc + (d - accel_dps2 * t_acc ** 2) / rate_dps


def pose_steps(pose: Pose) -> list[float]:
    """Turntable moves of one pose (deg): between static points, the closing move, then the full turns."""
    hd = list(pose.headings_deg) + [pose.headings_deg[0] + 360.0]
    return [b - a for a, b in zip(hd, hd[1:], strict=False)]


def planned_seconds(pose: Pose, tilt_from: tuple[float, float], tilt_rate: float, tilt_accel: float) -> float:
    """Fixture time the recipe demands for a pose: motion, dwell and settling."""
    tilt = max(abs(pose.pitch_deg - tilt_from[0]), abs(pose.roll_deg - tilt_from[1]))
    t = move_time(tilt, tilt_rate, tilt_accel) + SETTLE_AFTER_TILT_S + pose.settle_s
    for step in pose_steps(pose):
        t += pose.dwell_s + move_time(step, pose.turn_rate_dps, pose.accel_dps2) + pose.settle_s
    for rate in pose.turns_dps:
        t += move_time(360.0, rate, pose.accel_dps2) + pose.settle_s
    return t


def planned_fixture_s(tilt_rate_dps: float, tilt_accel_dps2: float, poses) -> float:
    """Fixture time a list of poses demands, from a level stage (motion, dwell, settling)."""
    t, at = 0.0, (0.0, 0.0)
    for pose in poses:
        t += planned_seconds(pose, at, tilt_rate_dps, tilt_accel_dps2)
        at = (pose.pitch_deg, pose.roll_deg)
    return t


def levelling_s(tilt_rate_dps: float, tilt_accel_dps2: float, poses) -> float:
    """Fixture time of the tilt back to level after the last of ``poses`` (the safe state's move)."""
    if not poses:
        return 0.0
    last = poses[-1]
    return move_time(max(abs(last.pitch_deg), abs(last.roll_deg)), tilt_rate_dps, tilt_accel_dps2)


def planned_cycle_s(tilt_rate_dps: float, tilt_accel_dps2: float, poses) -> float:
    """The motion a cycle of ``poses`` demands of the fixture: the poses, and the stage levelled after."""
    return planned_fixture_s(tilt_rate_dps, tilt_accel_dps2, poses) + levelling_s(tilt_rate_dps, tilt_accel_dps2,
                                                                                  poses)


async def run_pose(session, rec: StreamRecorder, phase: str, index: int, pose: Pose,
                   on_step: Callable[[Step], None] = lambda s: None) -> None:
    az = session.axes["azimuth"]
    rec.label(phase, -1, "transition")
    on_step(Step("step.tilt", f"tilting to pitch {pose.pitch_deg:+g}, roll {pose.roll_deg:+g}",
                 pitch=f"{pose.pitch_deg:+g}", roll=f"{pose.roll_deg:+g}"))
    await session.tilt(pose.pitch_deg, pose.roll_deg)
    await rec.wait_fixture_s(SETTLE_AFTER_TILT_S)
    await rec.wait_reference()
    await reference_settled(rec)
    await judged(lambda: check_tilt(session, rec, pose.pitch_deg, pose.roll_deg), rec)
    rec.label(phase, index, "transition")
    await rec.wait_fixture_s(pose.settle_s)
    pos = await az.read_position()
    steps = pose_steps(pose)
    for k, step in enumerate(steps):
        rec.label(phase, index, "static")
        await rec.wait_fixture_s(pose.dwell_s)
        on_step(Step("step.static", f"static point {k + 1} of {len(steps)}", n=k + 1, of=len(steps)))
        await _turn(session, rec, phase, index, pos + step, pose.turn_rate_dps, pose.accel_dps2, pose.settle_s)
        pos += step
    for rate in pose.turns_dps:
        on_step(Step("step.turn", f"full turn at {rate:g} deg/s", rate=f"{rate:g}"))
        await _turn(session, rec, phase, index, pos + 360.0, rate, pose.accel_dps2, pose.settle_s)
        pos += 360.0
    rec.label(phase, -1, "transition")


async def _turn(session, rec, phase, index, target, rate, accel, settle_s) -> None:
    rec.label(phase, index, "dynamic")
    since, start = rec.ref_count(), await session.axes["azimuth"].read_position()
    await session.move_to(session.axes["azimuth"], target, rate, accel)
    rec.label(phase, index, "transition")
    await rec.wait_fixture_s(settle_s)
    await rec.wait_reference()          # judge the turn on reference samples up to now, not a round behind
    await reference_settled(rec)
    await judged(lambda: check_turn(session, rec, since, target - start), rec)
