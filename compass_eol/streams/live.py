"""The unit's heading error against the reference while the poses run: what the operator watches.

Each reference sample carries the SyncIn count of the compass sample that
triggered it (count c is compass sample c - 1), so the live error pairs the
two exactly, as the alignment does, without its delay estimate: at the turn
rate a delay of a few ms shows as a few hundredths of a degree. A reference
without a count is paired with the newest compass sample. The view is an
indication; the verdict is scored on the aligned streams after the phase.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from compass_eol.calibration.frames import mounted, wrap180

if TYPE_CHECKING:
    from .recorder import StreamRecorder

#: Compass samples kept to pair late reference samples with.
KEEP_SAMPLES = 4096


@dataclass
class SegmentRms:
    n: int = 0
    sum_sq: float = 0.0

    def add(self, err: np.ndarray) -> None:
        self.n += int(err.size)
        self.sum_sq += float(np.sum(err * err))

    @property
    def rms(self) -> float | None:
        return float(np.sqrt(self.sum_sq / self.n)) if self.n else None


@dataclass
class LiveError:
    """Follows one stream recorder; :meth:`take` returns the error points that arrived since the last call."""

    recorder: StreamRecorder
    rate_hz: float
    n_blocks: int = 0
    n_ref: int = 0
    t0: int | None = None
    counters: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    headings: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rms: dict = field(default_factory=lambda: {"static": SegmentRms(), "dynamic": SegmentRms()})

    def take(self, max_points: int = 40) -> list[list]:
        """New points [t_s, error_deg, segment, pose], at most ``max_points`` evenly spread; the running
        RMS per segment counts every sample."""
        blocks, refs, labels = self.recorder.since(self.n_blocks, self.n_ref)
        self._add(blocks)
        self.n_ref += len(refs)
        if not refs or not self.counters.size:
            return []
        target = np.array([self.counters[-1] if r.sync_count is None else r.sync_count - 1 for r in refs],
                          np.int64)
        return self._points(target, target, np.array([r.heading for r in refs]), labels, max_points)

    def _add(self, blocks) -> None:
        self.n_blocks += len(blocks)
        if blocks:
            self.counters = np.concatenate([self.counters, *(b.counter for b in blocks)])[-KEEP_SAMPLES:]
            self.headings = np.concatenate([self.headings, *(b.heading for b in blocks)])[-KEEP_SAMPLES:]

    def _points(self, own: np.ndarray, clock: np.ndarray, ref_heading: np.ndarray, labels,
                max_points: int) -> list[list]:
        """The error at each reference sample whose compass sample (``own``, this unit's counter) is here;
        ``clock`` the sync unit's counter the sequence labelled."""
        if not self.counters.size:
            return []
        i = np.clip(np.searchsorted(self.counters, own), 0, self.counters.size - 1)
        ok = self.counters[i] == own
        if not ok.any():
            return []
        i, clock = i[ok], clock[ok]
        err = wrap180(self.headings[i] - ref_heading[ok])
        seg, pose = _labels_at(labels, clock)
        for k, acc in self.rms.items():
            acc.add(err[seg == k])
        if self.t0 is None:
            self.t0 = int(clock[0])
        t = (clock - self.t0) / self.rate_hz
        pick = np.unique(np.linspace(0, err.size - 1, min(max_points, err.size)).round().astype(int))
        return [[round(float(t[j]), 3), round(float(err[j]), 4), str(seg[j]), int(pose[j])] for j in pick]

    def summary(self) -> dict:
        return {k: {"n": v.n, "rms_deg": v.rms} for k, v in self.rms.items()}


@dataclass
class PairedLiveError(LiveError):
    """A unit in another slot than the sync slot: the reference reaches it only through the sync unit's
    counter. Paired by sample count from both streams' first samples (they start side by side, a few
    samples apart: about a degree while turning, nothing at a dwell, where the figures match the scored
    ones), against the
    reference turned by the slot's mounting, as the fit does. An indication, as the sync unit's is: the
    verdict is scored on each slot's aligned streams (streams/slotlog.py)."""

    #: The sync slot's recorder: the reference samples and the labels.
    clock: StreamRecorder | None = None
    mount_deg: tuple = (0.0, 0.0, 0.0)
    offset: int | None = None

    def take(self, max_points: int = 40) -> list[list]:
        blocks, _, _ = self.recorder.since(self.n_blocks, 0)
        self._add(blocks)
        clock_blocks, refs, labels = self.clock.since(0 if self.offset is None else 1 << 62, self.n_ref)
        if self.offset is None:
            if not (clock_blocks and self.counters.size):
                return []
            self.offset = int(self.counters[0]) - int(clock_blocks[0].counter[0])
        self.n_ref += len(refs)
        refs = [r for r in refs if r.sync_count is not None]
        if not refs:
            return []
        clock = np.array([r.sync_count - 1 for r in refs], np.int64)
        heading = mounted(np.array([r.heading for r in refs]), np.array([r.pitch for r in refs]),
                          np.array([r.roll for r in refs]), self.mount_deg)[0]
        return self._points(clock + self.offset, clock, heading, labels, max_points)


def _labels_at(labels, counters: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The segment and pose the sequence had labelled each compass counter with."""
    if not labels:
        return np.full(counters.size, "transition"), np.full(counters.size, -1)
    starts = np.array([lb.counter for lb in labels])
    j = np.searchsorted(starts, counters, side="right") - 1
    seg = np.array([lb.segment for lb in labels] + ["transition"])
    pose = np.array([lb.pose for lb in labels] + [-1])
    return seg[j], pose[j]       # j == -1 (before the first label) takes the appended transition
