"""Firmware of the simulated compass: the end-of-line command set, streaming, and its own calibration.

The firmware applies the parameter block written to it in the recursive ARX
form of docs/formats.md, corrects the accelerometer, levels the field and
reports heading, pitch and roll. It is written apart from calibration/ on
purpose (levelling from the gravity vector, not the closed-form angles), as
the real unit's firmware would be: verification then checks the two agree.
Parameters written are active at once but survive a reset only after COMMIT.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..fixture.protocol import eol_commands
from .filters import first_order
from .sensor import UnitSensor

RATES_HZ = (50, 100, 200)
BOOT_S = 0.5


def factory_block(sample_rate_hz: float = 100.0) -> bytes:
    """Factory calibration: identity (raw field passes through), no accelerometer correction."""
    return eol_commands.ParamBlock(sample_rate_hz, (np.eye(3),), (), np.zeros(3)).encode()


@dataclass
class _Transfer:
    length: int
    crc: int
    buf: bytearray


class ArxFilter:
    """h_k = sum a_m v_{k-m} + sum b_n h_{k-n} + c, started at rest on the first sample.

    A whole block at a time: the moving-average part as one product per term, the recursion as
    3q scalar first-order filters (the modes of its companion matrix), so a block of any length costs a
    handful of array operations. A companion matrix too close to defective for its modes keeps the
    sample-by-sample loop.
    """

    #: Beyond this condition number of the mode matrix the modal form loses digits: loop instead.
    MAX_MODE_CONDITION = 1e8

    def __init__(self, block: eol_commands.ParamBlock):
        self.blk = block
        self.a = np.array(block.a)
        self.b = np.array(block.b) if block.b else np.zeros((0, 3, 3))
        self.c = np.asarray(block.c, float)
        self._v: np.ndarray | None = None       # the last p inputs, newest first (p, 3)
        self._s: np.ndarray | None = None       # the last q outputs, newest first, stacked (3q,)
        q = len(self.b)
        self._modes = None
        if q:
            lam, vec = np.linalg.eig(_companion(self.b))
            if np.linalg.cond(vec) < self.MAX_MODE_CONDITION:
                self._modes = (lam, vec, np.linalg.inv(vec))

    def _start(self, v0: np.ndarray) -> None:
        p, q = len(self.a) - 1, len(self.b)
        s = np.linalg.solve(np.eye(3) - self.b.sum(axis=0), self.a.sum(axis=0) @ v0 + self.c) if q else None
        self._v = np.repeat(v0[None, :], p, axis=0)
        self._s = np.tile(s, q) if q else np.zeros(0)

    def step(self, v: np.ndarray) -> np.ndarray:
        if not len(v):
            return np.empty_like(v)
        if self._v is None:
            self._start(v[0])
        p, q = len(self.a) - 1, len(self.b)
        hist = np.concatenate([self._v[::-1], v])            # oldest first: p samples of history, then v
        n = len(v)
        x = np.broadcast_to(self.c, (n, 3)).copy()
        for m in range(p + 1):
            x += hist[p - m:p - m + n] @ self.a[m].T
        self._v = hist[len(hist) - p:][::-1] if p else self._v
        if not q:
            return x
        if self._modes is None:
            return self._loop(x)
        lam, vec, inv = self._modes
        drive = x @ inv[:, :3].T                               # the input enters the first block of the state
        z0 = inv @ self._s
        z = np.empty((n, 3 * q), complex)
        for i, li in enumerate(lam):
            z[:, i] = first_order(drive[:, i], complex(li), 1.0, li * z0[i])[0]
        states = (z @ vec.T).real
        self._s = states[-1]
        return states[:, :3]

    def _loop(self, x: np.ndarray) -> np.ndarray:
        q = len(self.b)
        out = np.empty_like(x)
        hist = list(self._s.reshape(q, 3))
        for k in range(len(x)):
            h = x[k] + sum(self.b[j] @ hist[j] for j in range(q))
            out[k] = h
            hist = ([h] + hist)[:q]
        self._s = np.concatenate(hist)
        return out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (n, 3) arrays (np.cross costs more in its checks than in its arithmetic)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def attitude(mag: np.ndarray, acc: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Heading, pitch, roll (deg) from corrected field and specific force, by levelling with gravity."""
    down = -acc / np.sqrt(np.einsum("ij,ij->i", acc, acc))[:, None]
    east = _cross(down, mag)
    east /= np.sqrt(np.einsum("ij,ij->i", east, east))[:, None]
    north = _cross(east, down)
    heading = np.degrees(np.arctan2(east[:, 0], north[:, 0])) % 360.0
    pitch = np.degrees(np.arctan2(-down[:, 0], np.hypot(down[:, 1], down[:, 2])))
    roll = np.degrees(np.arctan2(down[:, 1], down[:, 2]))
    return heading, pitch, roll


#: Samples a unit that does not stream computes of each idle block (the rest are counted): enough for the
#: calibration's recursion to forget the block before (spectral radius 0.93: 0.93^150 < 2e-5).
IDLE_WARMUP = 150


class CompassFirmware:
    """One simulated unit, on whichever transport; ``tick`` runs its sensor up to fixture time now."""

    def __init__(self, sensor: UnitSensor, now: float):
        self.sensor = sensor
        self.unit = sensor.unit
        rate_hz = sensor.rate_hz
        self.nv = factory_block(rate_hz)
        self.active = self.nv
        self.source = self.nv_source = eol_commands.SOURCE_FACTORY
        self.reset_on_write = False
        #: Faults of the parameter path: a wrong CRC reported, one read-back corrupted, power lost in COMMIT.
        self.bad_crc = False
        self.readback_mismatch = False
        self.power_loss_on_commit = False
        #: Fixture seconds a COMMIT takes (the flash write); its reply comes when it is done.
        self.commit_s = 0.05
        #: Commands whose next reply is lost on its way (the command itself is done): the conformance kit's
        #: lost reply at each step (lose_next_reply).
        self.lose_replies: set[int] = set()
        #: Replies not yet due: (fixture time, reply, action to run then).
        self.deferred: list[tuple[float, tuple[int, bytes], Callable[[], None]]] = []
        self.resets = 0
        self._boot_until = 0.0
        self._transfer: _Transfer | None = None
        self.streaming = False
        self._set_rate(rate_hz, now)
        self.last = eol_commands.Sample(0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0)

    def _commit(self) -> None:
        self.nv = self.active
        if self.source == eol_commands.SOURCE_WRITTEN:
            self.source = eol_commands.SOURCE_COMMITTED
        self.nv_source = self.source

    def flash(self) -> tuple[bytes, int]:
        """What the unit keeps when it leaves the fixture: its stored block and where it came from."""
        return self.nv, self.nv_source

    def restore_flash(self, kept: tuple[bytes, int], now: float) -> None:
        """Power up holding the block a unit committed before it left the fixture."""
        nv, nv_source = kept
        self.nv, self.nv_source = nv, nv_source
        self.active, self.source = nv, nv_source
        self._set_rate(eol_commands.ParamBlock.decode(nv).sample_rate_hz, now)

    # -- the twin's hooks for the conformance kit (docs/plugins.md) ----------------------
    @property
    def steps(self) -> tuple[str, ...]:
        return tuple(CONFORMANCE_STEPS)

    def lose_next_reply(self, step: str) -> None:
        """The next reply of driver step ``step`` (CONFORMANCE_STEPS) is lost; the unit still does the step."""
        self.lose_replies.add(CONFORMANCE_STEPS[step])

    def lose_power_in_next_commit(self) -> None:
        """The next COMMIT is cut by a power cycle before its flash write completes."""
        self.power_loss_on_commit = True

    def _delivered(self, reply: tuple[int, bytes] | None) -> tuple[int, bytes] | None:
        if reply is not None and reply[0] & 0x7F in self.lose_replies:
            self.lose_replies.discard(reply[0] & 0x7F)
            return None
        return reply

    def due(self, now: float) -> list[tuple[int, bytes]]:
        """Deferred replies whose work is done by ``now`` (the work is done first)."""
        out, keep = [], []
        for due, reply, action in self.deferred:
            if due <= now:
                action()
                if self._delivered(reply) is not None:
                    out.append(reply)
            else:
                keep.append((due, reply, action))
        self.deferred = keep
        return out

    # -- sensor ------------------------------------------------------------------------
    @property
    def rate_hz(self) -> float:
        return self.sensor.rate_hz

    @property
    def counter(self) -> int:
        return self.sensor.counter

    @counter.setter
    def counter(self, value: int) -> None:
        self.sensor.counter = value

    @property
    def table_field_uT(self) -> np.ndarray:
        return self.sensor.table_field_uT

    @table_field_uT.setter
    def table_field_uT(self, value: np.ndarray) -> None:
        self.sensor.table_field_uT = value

    @property
    def sync_listeners(self) -> list:
        return self.sensor.sync_listeners

    def _set_rate(self, rate_hz: float, now: float) -> None:
        self.sensor.set_rate(rate_hz, now)
        self._load(self.active)

    def _load(self, block: bytes) -> None:
        blk = eol_commands.ParamBlock.decode(block)
        self.filter = ArxFilter(blk)

    def tick(self, now: float) -> eol_commands.SampleBlock | None:
        """Samples due up to ``now``, as one block of arrays; returned only while streaming. A unit that does not
        stream is only asked for its latest sample (READ_ANGLES) and its counter: all but its last IDLE_WARMUP
        samples are counted, not computed, and those few bring its short-memory filters (lag, delay line, the
        calibration's recursion) to the present, as the samples it did compute would have."""
        if now < self._boot_until:
            self.sensor.hold(now)
            return None
        n = self.sensor.due(now)
        if n <= 0:
            return None
        if not self.streaming and n > IDLE_WARMUP:
            self.sensor.skip(n - IDLE_WARMUP)
            n = IDLE_WARMUP
        counters, t_out, v, f = self.sensor.take(n)
        blk = self.filter.blk
        f_c = f @ blk.accel_A.T + blk.accel_c if blk.accel_A is not None else f
        m_c = self.filter.step(v)
        hd, pt, rl = attitude(m_c, f_c)
        if self.streaming:
            self.sensor.sync_out(counters, t_out)
        out = eol_commands.SampleBlock(counters, v, f, hd, pt, rl)
        self.last = out.sample(-1)
        return out if self.streaming else None

    # -- commands ----------------------------------------------------------------------
    def reboot(self, now: float) -> None:
        """Power cycle: stream off, uncommitted parameters lost."""
        self.resets += 1
        self.streaming = False
        self._transfer = None
        self.deferred.clear()           # a commit cut by the reset never happened: the flash keeps the old block
        self.active, self.source = self.nv, self.nv_source
        self._boot_until = now + BOOT_S
        self._set_rate(self.rate_hz, now)

    def handle(self, cmd: int, data: bytes, now: float) -> tuple[int, bytes] | None:
        """Reply to one command, or None if the unit is booting (no answer)."""
        if now < self._boot_until:
            return None
        try:
            reply = self._dispatch(cmd, data, now)
        except (struct.error, ValueError, IndexError):
            reply = eol_commands.status(False, 0x07)
        return None if reply is None else self._delivered((cmd | 0x80, reply))

    def _dispatch(self, cmd: int, data: bytes, now: float) -> bytes | None:
        """The reply to ``cmd`` (None: none yet, or an unknown command, to which the family stays silent)."""
        handler = COMMANDS.get(cmd)
        if handler is None:
            return None
        if cmd not in ANY_TIME:
            if self.deferred and cmd != eol_commands.PARAM_INFO:
                return eol_commands.status(False, 0x0A)        # busy writing the flash
            if self.streaming and cmd in NOT_WHILE_STREAMING:
                return eol_commands.status(False, 0x08)
        return handler(self, data, now)

    def _on_identity(self, data: bytes, now: float) -> bytes | None:
        u = self.unit
        return eol_commands.Identity(u.serial, u.model, u.firmware).encode()

    def _on_read_angles(self, data: bytes, now: float) -> bytes | None:
        from ..fixture.protocol.compass_frame import encode_bcd_angle
        s = self.last
        return encode_bcd_angle(s.pitch) + encode_bcd_angle(s.roll) + encode_bcd_angle(s.heading)

    def _on_stream_start(self, data: bytes, now: float) -> bytes | None:
        (rate,) = struct.unpack(">H", data)
        if rate not in RATES_HZ:
            return eol_commands.status(False, 0x09)
        blk = eol_commands.ParamBlock.decode(self.active)
        if (blk.p or blk.q) and not math.isclose(blk.sample_rate_hz, rate, rel_tol=1e-6):
            return eol_commands.status(False, 0x04)
        if rate != self.rate_hz:
            self._set_rate(rate, now)
        self.counter = 0
        self.streaming = True
        return eol_commands.status()

    def _on_stream_stop(self, data: bytes, now: float) -> bytes | None:
        self.streaming = False
        return eol_commands.status()

    def _on_reset(self, data: bytes, now: float) -> bytes | None:
        self.reboot(now)
        return eol_commands.status()

    def _on_param_begin(self, data: bytes, now: float) -> bytes | None:
        length, crc = struct.unpack(">HI", data)
        self._transfer = _Transfer(length, crc, bytearray(length))
        return eol_commands.status()

    def _on_param_data(self, data: bytes, now: float) -> bytes | None:
        if self._transfer is None:
            return eol_commands.status(False, 0x05)
        (off,) = struct.unpack(">H", data[:2])
        chunk = data[2:]
        if off + len(chunk) > self._transfer.length:
            return eol_commands.status(False, 0x06)
        if self.reset_on_write and off > 0:
            self.reset_on_write = False
            self.reboot(now)
            return None
        self._transfer.buf[off:off + len(chunk)] = chunk
        return eol_commands.status()

    def _on_param_end(self, data: bytes, now: float) -> bytes | None:
        tr = self._transfer
        if tr is None:
            return eol_commands.status(False, 0x05)
        self._transfer = None
        block = bytes(tr.buf)
        if eol_commands.crc32(block) != tr.crc:
            return eol_commands.status(False, 0x01)
        try:
            blk = eol_commands.ParamBlock.decode(block)
        except ValueError:
            return eol_commands.status(False, 0x02)
        if not any(math.isclose(blk.sample_rate_hz, r) for r in RATES_HZ):
            return eol_commands.status(False, 0x04)
        if blk.b and max(abs(np.linalg.eigvals(_companion(blk.b)))) >= 1.0:
            return eol_commands.status(False, 0x03)
        self.active, self.source = block, eol_commands.SOURCE_WRITTEN
        if not math.isclose(blk.sample_rate_hz, self.rate_hz):
            self._set_rate(blk.sample_rate_hz, now)
        else:
            self._load(block)
        return eol_commands.status()

    def _on_param_read(self, data: bytes, now: float) -> bytes | None:
        off, n = struct.unpack(">HB", data)
        if off > len(self.active):
            return eol_commands.status(False, 0x06)
        chunk = bytearray(self.active[off:off + min(n, eol_commands.CHUNK)])
        if self.readback_mismatch and chunk:
            self.readback_mismatch = False
            chunk[len(chunk) // 2] ^= 0x01
        return struct.pack(">H", off) + bytes(chunk)

    def _on_param_info(self, data: bytes, now: float) -> bytes | None:
        crc = eol_commands.crc32(self.active) ^ (0x5A5A5A5A if self.bad_crc else 0)
        return struct.pack(eol_commands.INFO_FMT, len(self.active), crc, self.source)

    def _on_commit(self, data: bytes, now: float) -> bytes | None:
        (crc,) = struct.unpack(">I", data)
        if crc != eol_commands.crc32(self.active):
            return eol_commands.status(False, 0x01)
        if self.power_loss_on_commit:
            self.power_loss_on_commit = False
            self.reboot(now)            # the flash write never completes: the old block stays
            return None
        self.deferred.append(
            (now + self.commit_s, (eol_commands.COMMIT | 0x80, eol_commands.status()), self._commit)
        )
        return None                 # answered when the flash write is done (see due)

    def _on_factory_restore(self, data: bytes, now: float) -> bytes | None:
        self.nv = self.active = factory_block(self.rate_hz)
        self.source = self.nv_source = eol_commands.SOURCE_FACTORY
        self._load(self.active)
        return eol_commands.status()


#: Each command the unit answers, and its handler.
COMMANDS = {
    eol_commands.IDENTITY: CompassFirmware._on_identity,
    eol_commands.READ_ANGLES: CompassFirmware._on_read_angles,
    eol_commands.STREAM_START: CompassFirmware._on_stream_start,
    eol_commands.STREAM_STOP: CompassFirmware._on_stream_stop,
    eol_commands.RESET: CompassFirmware._on_reset,
    eol_commands.PARAM_BEGIN: CompassFirmware._on_param_begin,
    eol_commands.PARAM_DATA: CompassFirmware._on_param_data,
    eol_commands.PARAM_END: CompassFirmware._on_param_end,
    eol_commands.PARAM_READ: CompassFirmware._on_param_read,
    eol_commands.PARAM_INFO: CompassFirmware._on_param_info,
    eol_commands.COMMIT: CompassFirmware._on_commit,
    eol_commands.FACTORY_RESTORE: CompassFirmware._on_factory_restore,
}
#: The driver's steps whose reply the twin can lose (lose_next_reply), by the command each sends.
CONFORMANCE_STEPS = {
    "identify": eol_commands.IDENTITY,
    "param_info": eol_commands.PARAM_INFO,
    "param_read": eol_commands.PARAM_READ,
    "param_begin": eol_commands.PARAM_BEGIN,
    "param_data": eol_commands.PARAM_DATA,
    "param_end": eol_commands.PARAM_END,
    "commit": eol_commands.COMMIT,
    "stream_stop": eol_commands.STREAM_STOP,
}
#: Answered even while the unit writes its flash or streams.
ANY_TIME = frozenset(
    {
        eol_commands.IDENTITY,
        eol_commands.READ_ANGLES,
        eol_commands.STREAM_START,
        eol_commands.STREAM_STOP,
        eol_commands.RESET,
    }
)
#: Refused while streaming (the parameter block may not change under a running stream).
NOT_WHILE_STREAMING = frozenset(
    {
        eol_commands.PARAM_BEGIN,
        eol_commands.PARAM_DATA,
        eol_commands.PARAM_END,
        eol_commands.COMMIT,
        eol_commands.FACTORY_RESTORE,
    }
)


def _companion(b) -> np.ndarray:
    q = len(b)
    top = np.hstack(list(b))
    if q == 1:
        return top
    return np.vstack([top, np.hstack([np.eye(3 * (q - 1)), np.zeros((3 * (q - 1), 3))])])
