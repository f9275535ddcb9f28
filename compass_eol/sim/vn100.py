"""A simulated VectorNav VN-100 on the ASCII protocol: registers, async output and SyncIn.

Registers served: 1 model, 3 serial number, 4 firmware, 5 baud rate, 6 async
output type (0 off, 1 VNYPR, 14 VNYMR), 7 async rate (Hz), 8 YPR, 27 YMR,
30 communication protocol control (SerialCount 1 appends the SyncIn count),
32 synchronization control (SyncInMode 5: one async output per SYNC IN edge;
writing register 32 restarts the SyncIn count). Replies and errors follow the
VN-100 ASCII conventions (docs/protocols.md).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import numpy as np

from ..fixture.protocol import vectornav
from ..fixture.serial_link import INTER_BYTE_GAP_S
from .kinematics import true_body_vectors

log = logging.getLogger(__name__)

ASYNC_RATES = (1, 2, 4, 5, 10, 20, 25, 40, 50, 75, 100, 200)
OUTPUT_TYPES = {0: None, 1: "YPR", 14: "YMR"}
SYNCIN_ASYNC = 5
COUNT_SYNCIN = 1
#: Gyro noise, rad/s (a MEMS gyro's few mdeg/s of white noise).
GYRO_NOISE_RAD_S = 1e-4


#: yaw, pitch, roll; then in VNYMR and register 27 the field (gauss), accel and gyro.
YPR_FIELDS = "%+08.3f,%+08.3f,%+08.3f"
YMR_TAIL = "%+07.4f,%+07.4f,%+07.4f,%+07.3f,%+07.3f,%+07.3f,%+09.6f,%+09.6f,%+09.6f"


def _bodies(head: str, ymr: bool, h, p, r, mag_uT, acc, gyro) -> list[str]:
    """Each sample's sentence body after ``head`` ("VNYMR"), without its count: one format of plain floats per
    sentence (numpy's scalars, indexed one by one, cost several times the formatting)."""
    if ymr:
        rows = np.column_stack([h, p, r, np.asarray(mag_uT) / 100.0, acc, gyro]).tolist()
        fmt = f"{head},{YPR_FIELDS},{YMR_TAIL}"
    else:
        rows = np.column_stack([h, p, r]).tolist()
        fmt = f"{head},{YPR_FIELDS}"
    return [fmt % tuple(row) for row in rows]


class VN100Sim:
    def __init__(self, attitude_fn: Callable, intensity_uT: float, inclination_deg: float,
                 rng: np.random.Generator, now: float, heading_noise_deg: float = 0.03,
                 tilt_noise_deg: float = 0.01, latency_s: float = 0.001, serial: str = "0100012345"):
        self.attitude_fn = attitude_fn
        self.field = (intensity_uT, inclination_deg)
        self.rng = rng
        self.noise = (heading_noise_deg, tilt_noise_deg)
        self.latency = latency_s
        self.regs = {1: "VN-100T-SIM", 3: serial, 4: "2.1.0.0", 5: "115200", 6: 14, 7: 40,
                     30: [0, 0, 0, 0, 1, 0, 1], 32: [0, 0, 0, 0, 0, 0, 0, 100000000, 0]}
        self.sync_count = 0
        #: Free-running sentences not built because nobody would have received them (tick's ``heard``).
        self.unbuilt = 0
        self._t_next = now
        #: Fixture-time window [start, end) in which the module outputs nothing (fault "dropout").
        self.dropout = (-1.0, -1.0)
        self._parser = vectornav.SentenceParser(gap_s=INTER_BYTE_GAP_S)
        self._out: list[bytes] = []

    # -- output ------------------------------------------------------------------------
    @property
    def output_type(self) -> str | None:
        return OUTPUT_TYPES.get(self.regs[6])

    def _state(self, t: np.ndarray):
        """Measured yaw (+-180), pitch, roll (deg), field (uT), specific force (m/s^2) and angular rate
        (rad/s, body frame) at fixture times t: the attitude with the module's noise, the rates from it."""
        t = np.asarray(t, float)
        h, p, r = self.attitude_fn(t)
        n = len(t)
        hn, tn = self.noise
        h = np.mod(h + self.rng.normal(0, hn, n), 360.0)
        h = np.where(h > 180, h - 360, h)           # VN yaw is +-180
        p = p + self.rng.normal(0, tn, n)
        r = r + self.rng.normal(0, tn, n)
        mag, acc = true_body_vectors(h, p, r, *self.field)
        return h, p, r, mag, acc, self._rates(t) + self.rng.normal(0, GYRO_NOISE_RAD_S, (n, 3))

    def _rates(self, t: np.ndarray) -> np.ndarray:
        """Body angular rate (rad/s) from the Euler angle rates (ZYX: yaw, pitch, roll), central differences."""
        dt = 1e-3
        (h0, p0, r0), (h1, p1, r1) = self.attitude_fn(t - dt), self.attitude_fn(t + dt)
        dh = np.radians((h1 - h0 + 180.0) % 360.0 - 180.0) / (2 * dt)
        dp, dr = np.radians(p1 - p0) / (2 * dt), np.radians(r1 - r0) / (2 * dt)
        th, ph = np.radians((p0 + p1) / 2), np.radians((r0 + r1) / 2)
        return np.column_stack([dr - dh * np.sin(th), dp * np.cos(ph) + dh * np.cos(th) * np.sin(ph),
                                -dp * np.sin(ph) + dh * np.cos(th) * np.cos(ph)])

    def _sentences(self, t: np.ndarray, counts: list[int] | None, now: float) -> None:
        kind = self.output_type
        if kind is None:
            return
        keep = ~((t >= self.dropout[0]) & (t < self.dropout[1]))       # each sample by its own time
        if not keep.all():
            t = t[keep]
            counts = None if counts is None else [c for c, k in zip(counts, keep, strict=False) if k]
        if not len(t):
            return
        bodies = _bodies(f"VN{kind}", kind == "YMR", *self._state(t - self.latency))
        if self.regs[30][0] == COUNT_SYNCIN and counts is not None:
            bodies = [f"{b},S{c:06d}" for b, c in zip(bodies, counts, strict=True)]
        crc = self.regs[30][4] == 3
        self._out += [vectornav.encode(b, crc=crc) for b in bodies]

    def jump_sync(self, edges: int) -> None:
        """The count it appends jumps by ``edges`` (fault sync_jump: a SYNC IN wire that picked up noise)."""
        self.sync_count += edges

    def on_sync(self, counters: np.ndarray, times: np.ndarray) -> None:
        """SYNC IN edges, one per streamed compass sample."""
        start = self.sync_count
        self.sync_count += len(counters)
        if self.regs[32][0] == SYNCIN_ASYNC:
            every = max(int(self.regs[32][2]), 0) + 1           # SyncInSkipFactor edges skipped
            idx = [i for i in range(len(times)) if (start + i + 1) % every == 0]
            if idx:
                self._sentences(np.asarray(times)[idx], [start + i + 1 for i in idx], float(times[-1]))

    def tick(self, now: float, sentences: bool = True, heard: bool = True) -> list[bytes]:
        """Queued replies, and (when ``sentences``) the free-running async output up to ``now``, unless SYNC IN
        triggers it, each sentence whole (what a link fault strikes). The fixture asks for sentences once per
        stream block, replies on every tick. Output nobody would receive (``heard`` false: sim/pty.py's
        ``unheard``) is counted through in time and not built."""
        free_running = self.regs[32][0] != SYNCIN_ASYNC and self.output_type is not None
        if sentences and free_running:
            rate = self.regs[7]
            n = int((now - self._t_next) * rate)
            if n > 0:
                t = self._t_next + (np.arange(n) + 1) / rate if heard else None
                self._t_next += n / rate
                if heard:
                    self._sentences(t, None, now)
                else:
                    self.unbuilt += n
        elif sentences:
            self._t_next = now
        out, self._out = self._out, []
        return out

    # -- commands ----------------------------------------------------------------------
    def feed(self, data: bytes, now: float) -> None:
        before = self._parser.stats.bad_checksum
        for s in self._parser.feed(data, time.monotonic()):     # the wire runs in wall time
            log.debug("simulated VN-100: VN%s,%s", s.type, ",".join(s.fields))
            self._out.append(self._command(s, now))
        if self._parser.stats.bad_checksum > before:
            self._out.append(vectornav.encode("VNERR,03"))

    def _command(self, s: vectornav.Sentence, now: float) -> bytes:
        if s.type not in ("RRG", "WRG") or not s.fields:
            return vectornav.encode("VNERR,04")
        try:
            reg = int(s.fields[0])
        except ValueError:
            return vectornav.encode("VNERR,07")
        if reg in (8, 27):
            if s.type == "WRG":
                return vectornav.encode("VNERR,09")
            [body] = _bodies(f"VNRRG,{reg:02d}", reg == 27, *self._state(np.array([now - self.latency])))
            return vectornav.encode(body)
        if reg not in self.regs:
            return vectornav.encode("VNERR,08")
        if s.type == "WRG":
            err = self._write(reg, list(s.fields[1:]), now)
            if err:
                return vectornav.encode(f"VNERR,{err:02X}")
        v = self.regs[reg]
        vals = ",".join(str(x) for x in v) if isinstance(v, list) else str(v)
        return vectornav.encode(f"VN{s.type},{reg:02d},{vals}")

    def _write(self, reg: int, vals: list[str], now: float) -> int:
        if reg in (1, 3, 4):
            return 9
        want = len(self.regs[reg]) if isinstance(self.regs[reg], list) else 1
        if len(vals) < want:
            return 5
        if len(vals) > want:
            return 6
        try:
            ints = [int(x) for x in vals]
        except ValueError:
            return 7
        if reg == 6 and ints[0] not in OUTPUT_TYPES:
            return 7
        if reg == 7 and ints[0] not in ASYNC_RATES:
            return 7
        if reg == 5:
            self.regs[5] = str(ints[0])
            return 0
        self.regs[reg] = ints if want > 1 else ints[0]
        if reg == 32:
            self.sync_count = 0
        if reg == 7:
            self._t_next = now
        return 0
