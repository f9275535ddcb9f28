"""One slot's streams on a multi-unit fixture: its own compass, the fixture's reference put onto its clock.

The reference has one SYNC IN, wired to the sync slot's unit: its samples
carry that unit's sample count, and the sync slot is aligned exactly as a
one-unit station is. Every other slot's compass runs on its own crystal; it
is paired with the sync slot through the host's clock: each stream's sample
counter is mapped to host time by a line through the earliest arrivals (the
reads that waited least), so a reader thread that ran late does not bend
it. What is left is a constant offset between the two lines, which the
slot's own delay estimate from the tilt moves removes (stations/aligned.py),
as it removes the reference's filter latency. Then the slot's mounting is
applied: the reference's attitude turned by the slot's mount_deg is the
unit's truth, so a slot that sits 5 deg off is not calibrated 5 deg off.
"""

from __future__ import annotations

import numpy as np

from calibration.frames import mounted

from .files import host_map
from .recorder import Label, StreamRecorder

#: Windows the earliest-arrival line is fitted through (one lowest point each).
CLOCK_WINDOWS = 64
#: A window's earliest arrival this many robust deviations above the others' is a starved reader's.
LATE_CUT = 3.0
#: Wall seconds by which two readers' stamps of the same moment can differ on a loaded host (a serial
#: reader thread against a CAN frame's kernel stamp). The delay search of a paired slot is widened by it,
#: in the slot's own time: at a fast simulator clock those milliseconds are a large share of a second.
HOST_PAIRING_S = 0.1


def clock_line(counter: np.ndarray, host_t: np.ndarray) -> tuple[float, float]:
    """host time ~ a * counter + b, through the earliest arrival in each stretch of the stream. A stretch
    whose every read ran late (its reader starved through it: a loaded host, the fast clock) is dropped
    by a one-sided cut above the others before the final fit: a read can be late, never early."""
    counter, host_t = np.asarray(counter, float), np.asarray(host_t, float)
    if len(counter) < 2:
        raise ValueError("fewer than two compass blocks: no clock to pair the slot with")
    a0, b0 = np.polyfit(counter, host_t, 1)
    r = host_t - (a0 * counter + b0)
    edges = np.linspace(counter[0], counter[-1], min(CLOCK_WINDOWS, len(counter) // 2) + 1)
    win = np.clip(np.searchsorted(edges, counter, side="right") - 1, 0, len(edges) - 2)
    lowest = [int(np.flatnonzero(win == w)[np.argmin(r[win == w])]) for w in np.unique(win)]
    if len(lowest) < 2:
        return float(a0), float(b0 + r.min())
    c, h = counter[lowest], host_t[lowest]
    a, b = np.polyfit(c, h, 1)
    late = h - (a * c + b)
    spread = 1.4826 * np.median(np.abs(late - np.median(late)))
    keep = late <= np.median(late) + LATE_CUT * spread
    if 2 <= keep.sum() < len(keep):
        a, b = np.polyfit(c[keep], h[keep], 1)
    return float(a), float(b)


class SlotLog:
    """Quacks like the StreamRecorder the fit and verification phases read (stations/cycle.py)."""

    def __init__(self, own: StreamRecorder, sync: StreamRecorder, mount_deg=(0.0, 0.0, 0.0),
                 sync_slot: int = 1):
        self.own, self.sync, self.mount = own, sync, tuple(float(x) for x in mount_deg)
        self.rate_hz = own.rate_hz
        self.blocks, self.block_host_t = own.blocks, own.block_host_t
        self.paired = own is not sync
        self.sync_slot = sync_slot
        self._lines = None
        self.labels = self._map_labels(sync.labels) if self.paired else list(sync.labels)

    def lines(self):
        """(a, b) of the sync slot's and of this slot's clock line."""
        if self._lines is None:
            self._lines = (clock_line(*host_map(self.sync)), clock_line(*host_map(self.own)))
        return self._lines

    def _to_own(self, sync_counter: np.ndarray) -> np.ndarray:
        (a_s, b_s), (a_k, b_k) = self.lines()
        return ((a_s * np.asarray(sync_counter, float) + b_s) - b_k) / a_k

    def _map_labels(self, labels: list[Label]) -> list[Label]:
        if not labels:
            return []
        own = np.round(self._to_own([lb.counter for lb in labels])).astype(int)
        return [Label(int(c), lb.phase, lb.pose, lb.segment) for c, lb in zip(own, labels)]

    def compass_arrays(self):
        return self.own.compass_arrays()

    def reference_arrays(self) -> dict[str, np.ndarray]:
        ref = self.sync.reference_arrays()
        if any(self.mount):
            ref["heading"], ref["pitch"], ref["roll"] = mounted(ref["heading"], ref["pitch"], ref["roll"],
                                                                self.mount)
        if self.paired:
            if len(ref["sync_count"]) and np.all(ref["sync_count"] > 0):
                (a_s, b_s), (a_k, b_k) = self.lines()
                host = a_s * (ref["sync_count"] - 1.0) + b_s
            else:
                (a_k, b_k) = self.lines()[1]
                host = ref["t_host"]
            ref["t_ref"] = (host - b_k) / a_k / self.rate_hz
            ref["pairing_s"] = np.float64(HOST_PAIRING_S * self.own.time_scale)
            ref.pop("compass_latest", None)
        return ref

    def alignment(self) -> dict:
        """What the record says about how this slot was put on the reference's time."""
        if not self.paired:
            return {"mount_deg": list(self.mount)}
        (a_s, _), (a_k, _) = self.lines()
        return {"mount_deg": list(self.mount), "paired_with_slot": self.sync_slot,
                "clock_ratio_ppm": 1e6 * (a_k / a_s - 1.0)}
