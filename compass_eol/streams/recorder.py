"""Logging both streams for a whole cycle, and the labels the sequence puts on them.

A thread reads the compass and the reference as they stream and keeps every
sample with its host time. The sequence labels time by the compass's sample
counter ("from the next sample on, this is pose 2, static"), and waits for
dwell and settling by counting samples, so dwell is exact in the unit's own
time whatever the host does, and the same recipe runs at any time scale.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np

from compass_eol.fixture.compass.driver import CompassDriver, SampleBlock
from compass_eol.fixture.errors import DeviceTimeoutError, FixtureError
from compass_eol.fixture.reference import ReferenceSample, VectorNavReference


@dataclass(frozen=True)
class Label:
    counter: int          # first compass sample it applies to
    phase: str            # "calibration" | "verification" | ""
    pose: int             # pose index in its phase, -1 between poses
    segment: str          # "static" | "dynamic" | "transition"


#: After a read that got samples, the reader lets this long (wall s) of stream gather before the next: a
#: CAN unit's samples come one per three frames, and a round per sample (thousands a second at a fast
#: simulator clock) cost the station more CPU than the samples. Arrival times are the transport's stamps,
#: so the wait moves no sample in time.
GATHER_S = 0.005


class StreamRecorder:
    """``reference`` None: the compass alone (a slot of a multi-unit fixture; stations/slots.py maps the
    sync slot's reference onto it)."""

    def __init__(self, compass: CompassDriver, reference: VectorNavReference | None, rate_hz: float,
                 time_scale: float):
        self.compass, self.reference = compass, reference
        self.rate_hz, self.time_scale = float(rate_hz), time_scale
        self.blocks: list[SampleBlock] = []
        self.block_host_t: list[float] = []
        self.ref: list[ReferenceSample] = []
        #: The compass's last counter when each reference sample was read (the SyncIn count check).
        self.ref_compass_latest: list[int] = []
        self.labels: list[Label] = []
        self.latest = -1
        self.error: Exception | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name=f"stream-recorder {self.compass.name}", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop reading; the thread's join is checked (its read has a 50 ms timeout, so it ends)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                raise DeviceTimeoutError(self.compass.name, f"stream recorder did not stop within {timeout_s:g} s")

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                # the reference first: every sample read was triggered by a compass sample sent before it
                refs = self.reference.read_samples(0.0) if self.reference is not None else []
                b = self.compass.read_samples(0.05)
                # when the block reached the host, as its transport stamped it (not when this thread ran)
                now = getattr(self.compass, "last_arrival", None) or time.monotonic()
                with self._lock:
                    if len(b):
                        self.blocks.append(b)
                        self.block_host_t.append(now)
                        self.latest = int(b.counter[-1])
                    self.ref.extend(refs)
                    self.ref_compass_latest.extend([self.latest] * len(refs))
                if len(b):
                    self._stop.wait(GATHER_S)
        except FixtureError as e:          # the sequence sees it at its next wait
            self.error = e

    # -- used by the sequence ----------------------------------------------------------
    def check(self) -> None:
        if self.error is not None:
            raise self.error

    def label(self, phase: str, pose: int, segment: str) -> None:
        with self._lock:
            self.labels.append(Label(self.latest + 1, phase, pose, segment))

    def wall_timeout(self, fixture_s: float) -> float:
        """Generous wall-clock bound for something that takes ``fixture_s`` of fixture time."""
        return 3.0 * fixture_s / self.time_scale + 2.0

    async def wait_samples(self, n: int) -> None:
        """Wait until ``n`` more compass samples have arrived (the unit's clock)."""
        import asyncio
        target = self.latest + n
        deadline = time.monotonic() + self.wall_timeout(n / self.rate_hz)
        while self.latest < target:
            self.check()
            if time.monotonic() > deadline:
                raise DeviceTimeoutError(self.compass.name, f"stream stalled: sample {self.latest} of {target}")
            await asyncio.sleep(0.005)

    async def wait_streams(self, fixture_s: float = 1.0) -> None:
        """Both streams flowing: raise naming the silent one (no SYNC IN means no reference output)."""
        import asyncio
        deadline = time.monotonic() + self.wall_timeout(fixture_s)
        while self.latest < 0 or (not self.ref and self.reference is not None):
            self.check()
            if time.monotonic() > deadline:
                if self.latest < 0:
                    raise DeviceTimeoutError(
                        self.compass.name, f"no samples within {fixture_s:g} s of starting the stream"
                    )
                raise DeviceTimeoutError(self.reference.name, f"no samples within {fixture_s:g} s of the compass "
                                         "starting to stream (check the SYNC OUT -> SYNC IN wire)")
            await asyncio.sleep(0.005)

    async def wait_reference(self, fixture_s: float = 1.0) -> None:
        """Wait until the reference has reported the newest compass sample read (by its SyncIn count).

        The reader takes the reference before the compass in each round, so after a wait on compass
        samples the reference is up to one round behind: at a loaded host and a fast clock that is a
        large part of a turn, and a motion check on it would blame an axis that moved as commanded.
        Without SyncIn counts there is nothing to wait for.
        """
        import asyncio
        target = self.latest
        deadline = time.monotonic() + self.wall_timeout(fixture_s)
        while True:
            with self._lock:
                count = self.ref[-1].sync_count if self.ref else None
            if count is None or count - 1 >= target:
                return
            self.check()
            if time.monotonic() > deadline:
                raise DeviceTimeoutError(self.reference.name, f"reference stream behind: its SyncIn count is at "
                                         f"compass sample {count - 1}, the compass at {target}")
            await asyncio.sleep(0.005)

    async def wait_fixture_s(self, seconds: float) -> None:
        await self.wait_samples(int(round(seconds * self.rate_hz)))

    def ref_count(self) -> int:
        with self._lock:
            return len(self.ref)

    def latest_reference(self) -> ReferenceSample | None:
        with self._lock:
            return self.ref[-1] if self.ref else None

    def reference_still(self, n: int, within_deg: float) -> bool:
        """The newest ``n`` reference samples agree within ``within_deg`` in heading, pitch and roll (no
        reference: nothing to wait for)."""
        if self.reference is None:
            return True
        with self._lock:
            last = self.ref[-n:]
        if len(last) < n:
            return False
        h = np.array([r.heading for r in last])
        h = (h - h[0] + 180.0) % 360.0 - 180.0
        return all(np.ptp(v) <= within_deg for v in (h, [r.pitch for r in last], [r.roll for r in last]))

    def reference_turn_since(self, index: int) -> float:
        """How far the reference heading has turned (deg, unwrapped, signed) since sample ``index``."""
        with self._lock:
            h = np.array([r.heading for r in self.ref[max(index - 1, 0):]])
        if len(h) < 2:
            return 0.0
        return float(np.sum((np.diff(h) + 180.0) % 360.0 - 180.0))

    def reference_hole_since(self, index: int) -> tuple[float, float]:
        """The longest stretch between two reference samples from the one before sample ``index`` on, and
        where it began: (seconds, seconds of the log), in the unit's time. Each sample is placed by its SyncIn
        count (the compass sample that triggered it), else by the compass's newest sample when it was read.
        The stretch after the newest is not one: a reference behind the compass is wait_reference's to name
        (its newest sample is taken a reader's round before the compass's)."""
        with self._lock:
            start = max(index - 1, 0)
            at = [c - 1 if (c := r.sync_count) is not None else seen
                  for r, seen in zip(self.ref[start:], self.ref_compass_latest[start:], strict=True)]
        if len(at) < 2:
            return 0.0, 0.0
        edges = np.array(at, float) / self.rate_hz
        gaps = np.diff(edges)
        i = int(np.argmax(gaps))
        return float(gaps[i]), float(edges[i])

    def since(self, n_blocks: int, n_ref: int) -> tuple[list[SampleBlock], list[ReferenceSample], list[Label]]:
        """What arrived after the first ``n_blocks`` compass blocks and ``n_ref`` reference samples, and
        the labels so far (for a live view; copies of the lists, taken under the lock)."""
        with self._lock:
            return self.blocks[n_blocks:], self.ref[n_ref:], list(self.labels)

    # -- results -----------------------------------------------------------------------
    def compass_arrays(self) -> SampleBlock:
        with self._lock:
            blocks = list(self.blocks)
        if not blocks:
            return SampleBlock.of([])
        return SampleBlock(*(np.concatenate([getattr(b, f) for b in blocks])
                             for f in ("counter", "mag", "acc", "heading", "pitch", "roll")))

    def reference_arrays(self) -> dict[str, np.ndarray]:
        with self._lock:
            refs = list(self.ref)
            latest = np.array(self.ref_compass_latest, np.int64)
        count = np.array([-1 if r.sync_count is None else r.sync_count for r in refs], np.int64)
        return {"t_host": np.array([r.t_host for r in refs]), "sync_count": count,
                "heading": np.array([r.heading for r in refs]), "pitch": np.array([r.pitch for r in refs]),
                "roll": np.array([r.roll for r in refs]), "compass_latest": latest}
