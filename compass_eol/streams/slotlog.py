"""One slot's streams on a multi-unit fixture: its own compass, the fixture's reference put onto its clock.

The reference has one SYNC IN, wired to the sync slot's unit: its samples
carry that unit's sample count, and the sync slot is aligned exactly as a
one-unit station is. Every other slot's compass runs on its own crystal; it
is paired with the sync slot through the host's clock: each stream's
earliest arrivals (the reads that waited least, so a reader thread that ran
late does not count) are matched at common host times, and a line is fitted
from the sync slot's counter to this slot's: a host clock that bent under
both streams at once (a simulator that slipped) bends both alike and drops
out. What is left is a constant offset between the two counters, which the
slot's own delay estimate from the tilt moves removes (streams/aligned.py),
as it removes the reference's filter latency. Then the slot's mounting is
applied: the reference's attitude turned by the slot's mount_deg is the
unit's truth, so a slot that sits 5 deg off is not calibrated 5 deg off.
"""

from __future__ import annotations

import numpy as np

from compass_eol.calibration.frames import mounted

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


def _earliest(counter: np.ndarray, host_t: np.ndarray):
    """The earliest arrival in each stretch of the stream (the read that waited least), as (counter, host
    time) points, and the line through them. A stretch whose every read ran late (its reader starved
    through it: a loaded host, the fast clock) is dropped by a one-sided cut above the others: a read can
    be late, never early."""
    counter, host_t = np.asarray(counter, float), np.asarray(host_t, float)
    if len(counter) < 2:
        raise ValueError("fewer than two compass blocks: no clock to pair the slot with")
    a0, b0 = np.polyfit(counter, host_t, 1)
    r = host_t - (a0 * counter + b0)
    edges = np.linspace(counter[0], counter[-1], min(CLOCK_WINDOWS, len(counter) // 2) + 1)
    win = np.clip(np.searchsorted(edges, counter, side="right") - 1, 0, len(edges) - 2)
    lowest = [int(np.flatnonzero(win == w)[np.argmin(r[win == w])]) for w in np.unique(win)]
    if len(lowest) < 2:
        i = int(np.argmin(r))
        return counter[[i]], host_t[[i]], (float(a0), float(b0 + r.min()))
    c, h = counter[lowest], host_t[lowest]
    a, b = np.polyfit(c, h, 1)
    late = h - (a * c + b)
    spread = 1.4826 * np.median(np.abs(late - np.median(late)))
    keep = late <= np.median(late) + LATE_CUT * spread
    if 2 <= keep.sum() < len(keep):
        c, h = c[keep], h[keep]
        a, b = np.polyfit(c, h, 1)
    return c, h, (float(a), float(b))


def clock_line(counter: np.ndarray, host_t: np.ndarray) -> tuple[float, float]:
    """host time ~ a * counter + b, through the earliest arrivals (``_earliest``)."""
    return _earliest(counter, host_t)[2]


def pair_clocks(sync: tuple[np.ndarray, np.ndarray], own: tuple[np.ndarray, np.ndarray],
                alpha: float | None = None) -> tuple[float, float]:
    """own counter ~ alpha * sync counter + beta, from each stream's (counter, host time) blocks; with
    ``alpha`` given (the rate a calibration measured), only beta.

    Two crystals keep a straight line between their counters; the host's clock need not keep one with
    either (a simulator whose clock slipped, a host clock stepped by NTP), but whatever bends it bends both
    streams at the same host instant. So the streams are paired with each other at common host times (each
    of this slot's earliest arrivals against the sync slot's earliest arrivals around it), and only then is
    a line fitted, with a two-sided cut: a pair straddling a bend is off either way."""
    c_s, h_s, _ = _earliest(*sync)
    c_k, h_k, _ = _earliest(*own)
    inside = (h_k >= h_s[0]) & (h_k <= h_s[-1])
    if inside.sum() < 2 or len(c_s) < 2:
        raise ValueError("the slot's stream and the sync slot's do not overlap in time: no clock to pair with")
    s, k = np.interp(h_k[inside], h_s, c_s), c_k[inside]
    keep = np.ones(len(s), bool)
    for _ in range(3):
        if alpha is None:
            a, beta = np.polyfit(s[keep], k[keep], 1)
        else:
            a, beta = alpha, float(np.median(k[keep] - alpha * s[keep]))
        r = k - (a * s + beta)
        spread = max(1.4826 * np.median(np.abs(r[keep] - np.median(r[keep]))), 1e-9)
        new = np.abs(r - np.median(r[keep])) <= LATE_CUT * spread
        if new.sum() < 2 or (new == keep).all():
            break
        keep = new
    return float(a), float(beta)


def clock_ratio_ppm(rate_ppm: float) -> float:
    """The record's clock ratio (the sync slot's counter against this slot's, less 1, ppm) of a pairing whose
    alpha - 1 is ``rate_ppm``."""
    return 1e6 * (1e6 / (1e6 + rate_ppm) - 1.0)


class SlotLog:
    """Quacks like the StreamRecorder the fit and verification phases read (stations/cycle.py).

    ``rate``: the clock ratio (this slot's counter per sync slot count) a calibration measured, or None to
    measure it from this recording's stamps. Two crystals keep their rate through a run, and the
    calibration's recording is the longer, with the tilt moves that correct what its stamps left of a rate
    error (``measured_rate``), so a verification takes its rate from there and only its offset from its own
    stamps: at a fast simulated clock a few wall milliseconds of a loaded host's stamps over a short
    verification are thousands of ppm."""

    def __init__(self, own: StreamRecorder, sync: StreamRecorder, mount_deg=(0.0, 0.0, 0.0),
                 sync_slot: int = 1, rate: float | None = None):
        self.own, self.sync, self.mount = own, sync, tuple(float(x) for x in mount_deg)
        self.rate_hz = own.rate_hz
        self.blocks, self.block_host_t = own.blocks, own.block_host_t
        self.paired = own is not sync
        self.sync_slot = sync_slot
        self.rate = rate
        self._pairing = None
        self.labels = self._map_labels(sync.labels) if self.paired else list(sync.labels)

    def pairing(self) -> tuple[float, float]:
        """(alpha, beta): this slot's counter ~ alpha * the sync slot's counter + beta."""
        if self._pairing is None:
            self._pairing = pair_clocks(host_map(self.sync), host_map(self.own), self.rate)
        return self._pairing

    def measured_rate(self, drift: float) -> float:
        """The clock ratio this recording measured, less the ``drift`` (s/s) its tilt moves found in it."""
        return self.pairing()[0] * (1.0 - drift)

    def stamp_rate_ppm(self) -> float:
        """alpha - 1 (ppm) of this recording's own stamps, whatever rate it is timed by: what the host did."""
        return 1e6 * (pair_clocks(host_map(self.sync), host_map(self.own))[0] - 1.0) if self.paired else 0.0

    def _to_own(self, sync_counter: np.ndarray) -> np.ndarray:
        alpha, beta = self.pairing()
        return alpha * np.asarray(sync_counter, float) + beta

    def _map_labels(self, labels: list[Label]) -> list[Label]:
        if not labels:
            return []
        own = np.round(self._to_own([lb.counter for lb in labels])).astype(int)
        return [Label(int(c), lb.phase, lb.pose, lb.segment) for c, lb in zip(own, labels, strict=False)]

    def compass_arrays(self):
        return self.own.compass_arrays()

    def reference_arrays(self) -> dict[str, np.ndarray]:
        ref = self.sync.reference_arrays()
        if any(self.mount):
            ref["heading"], ref["pitch"], ref["roll"] = mounted(ref["heading"], ref["pitch"], ref["roll"],
                                                                self.mount)
        if self.paired:
            if len(ref["sync_count"]) and np.all(ref["sync_count"] > 0):
                ref["t_ref"] = self._to_own(ref["sync_count"] - 1.0) / self.rate_hz
            else:                       # no SYNC wire at all: the reference's own arrivals, on this slot's line
                a_k, b_k = clock_line(*host_map(self.own))
                ref["t_ref"] = (ref["t_host"] - b_k) / a_k / self.rate_hz
            ref["pairing_s"] = np.float64(HOST_PAIRING_S * self.own.time_scale)
            ref.pop("compass_latest", None)
        return ref

    def rate_ppm(self) -> float:
        """alpha - 1 of the pairing, in ppm (0 for the sync slot)."""
        return 1e6 * (self.pairing()[0] - 1.0) if self.paired else 0.0

    def alignment(self) -> dict:
        """What the record says about how this slot was put on the reference's time."""
        if not self.paired:
            return {"mount_deg": list(self.mount)}
        return {"mount_deg": list(self.mount), "paired_with_slot": self.sync_slot,
                "clock_ratio_ppm": clock_ratio_ppm(self.rate_ppm())}
