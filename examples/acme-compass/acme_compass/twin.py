"""The ACME S1's simulated firmware, hosted by compass-eol's simulated fixture (compass_eol.sim.twin.SerialTwin).

It reads its unit's raw sensor, applies the static model it holds (h = A v + c, f = A_acc f_raw + c_acc),
levels the field with gravity and streams heading, pitch and roll; it keeps a factory block and a stored
one, answers SAVE when its flash write is done, and honours the simulator's faults of the parameter path
(bad_crc: a wrong version reported; readback_mismatch: one READ corrupted; power_loss_commit; slow_commit).
"""

from __future__ import annotations

import numpy as np

from compass_eol.sim.firmware import attitude
from compass_eol.sim.twin import SerialTwin

from . import protocol

RATES_HZ = (50, 100, 200)
BOOT_S = 0.5
#: The conformance kit's steps, by the command of this protocol each is (docs/plugins.md of compass-eol).
STEPS = {"identify": "ID", "param_info": "INFO", "param_read": "READ", "param_end": "WRITE", "commit": "SAVE",
         "stream_stop": "STOP"}


def factory_block() -> np.ndarray:
    return np.concatenate([np.eye(3).ravel(), np.zeros(3), np.eye(3).ravel(), np.zeros(3)])


class AcmeTwin(SerialTwin):
    steps = tuple(STEPS)

    def __init__(self, sensor, now: float):
        super().__init__(sensor, now)
        self.parser = protocol.SentenceParser()
        self.nv, self.nv_flag, self.nv_version = factory_block(), "F", 1
        self.active, self.flag, self.version = self.nv, "F", 1
        self._streaming = False
        self._boot_until = 0.0
        self._saving: tuple[float, int] | None = None        # (fixture time done, version)
        self._lose: set[str] = set()

    # -- what the fixture sees -----------------------------------------------------------
    @property
    def streaming(self) -> bool:
        return self._streaming

    @property
    def source(self) -> str:
        return protocol.SOURCES[self.flag]

    @property
    def nv_source(self) -> str:
        return protocol.SOURCES[self.nv_flag]

    def flash(self):
        return self.nv.copy(), self.nv_flag, self.nv_version

    def restore_flash(self, kept, now: float) -> None:
        self.nv, self.nv_flag, self.nv_version = kept
        self.active, self.flag, self.version = self.nv.copy(), self.nv_flag, self.nv_version

    def lose_next_reply(self, step: str) -> None:
        self._lose.add(STEPS[step])

    # -- the wire ----------------------------------------------------------------------------
    def receive(self, data: bytes, now: float) -> list[bytes]:
        if now < self._boot_until:
            return []
        out = []
        for s in self.parser.feed(data):
            if s.kind != protocol.QUERY or len(s.fields) < 2:
                continue
            cmd = s.fields[1]
            reply = self._answer(cmd, s.fields[2:], now)
            if reply is not None and cmd in self._lose:
                self._lose.discard(cmd)
            elif reply is not None:
                out.append(protocol.encode(protocol.REPLY, cmd, *reply))
        return out

    def _answer(self, cmd: str, args: tuple[str, ...], now: float) -> tuple | None:
        handler = getattr(self, f"_on_{cmd.lower()}", None)
        if handler is None:
            return ("ERR", "UNKNOWN")
        if self._saving is not None and cmd not in ("ID", "INFO", "STOP"):
            return ("ERR", "BUSY")
        try:
            return handler(args, now)
        except (ValueError, IndexError):
            return ("ERR", "ARGS")

    def _on_id(self, args, now):
        return ("OK", self.unit.serial, "ACME-S1-SIM", "0.1.0")

    def _on_start(self, args, now):
        rate = int(args[0])
        if rate not in RATES_HZ:
            return ("ERR", "RATE")
        self.sensor.set_rate(rate, now)
        self.sensor.counter = 0
        self._streaming = True
        return ("OK",)

    def _on_stop(self, args, now):
        self._streaming = False
        return ("OK",)

    def _on_info(self, args, now):
        version = self.version + (1000 if self.bad_crc else 0)
        return ("OK", version, self.flag, protocol.N_PARAMS, int(self._saving is not None))

    def _on_read(self, args, now):
        values = [protocol.number(x) for x in self.active]
        if self.readback_mismatch and self.flag == "W":     # the read-back of a block just written
            self.readback_mismatch = False
            values[0] = protocol.number(self.active[0] + 0.5)
        return ("OK", self.version, *values)

    def _on_write(self, args, now):
        if self._streaming:
            return ("ERR", "STREAMING")
        if len(args) != protocol.N_PARAMS:
            return ("ERR", "COUNT")
        self.active = np.array([float(protocol.number(float(x))) for x in args])
        self.flag, self.version = "W", self.version + 1
        return ("OK", self.version)

    def _on_save(self, args, now):
        if int(args[0]) != self.version:
            return ("ERR", "VERSION")
        if self.power_loss_on_commit:
            self.power_loss_on_commit = False
            self._reboot(now)
            return None
        self._saving = (now + self.commit_s, self.version)
        return None                    # answered when the flash write is done (tick)

    def _on_restore(self, args, now):
        self.nv, self.nv_flag, self.nv_version = factory_block(), "F", 1
        self.active, self.flag, self.version = self.nv.copy(), "F", 1
        return ("OK",)

    def _on_reset(self, args, now):
        self._reboot(now)
        return ("OK",)

    def _reboot(self, now: float) -> None:
        self._streaming, self._saving = False, None
        self.active, self.flag, self.version = self.nv.copy(), self.nv_flag, self.nv_version
        self._boot_until = now + BOOT_S

    # -- its own output ------------------------------------------------------------------
    def tick(self, now: float) -> list[bytes]:
        out = []
        if self._saving is not None and now >= self._saving[0]:
            self.nv, self.nv_flag, self.nv_version = self.active.copy(), "C", self._saving[1]
            self.flag, self._saving = "C", None
            if "SAVE" in self._lose:
                self._lose.discard("SAVE")
            else:
                out.append(protocol.encode(protocol.REPLY, "SAVE", "OK"))
        if now < self._boot_until:
            self.sensor.hold(now)
            return out
        if not self._streaming:
            self.sensor.skip(self.sensor.due(now))
            return out
        got = self.sensor.samples(now)
        if got is None:
            return out
        counters, t, mag, acc = got
        a = self.active
        m_c = mag @ a[0:9].reshape(3, 3).T + a[9:12]
        f_c = acc @ a[12:21].reshape(3, 3).T + a[21:24]
        heading, pitch, roll = attitude(m_c, f_c)
        self.sensor.sync_out(counters, t)
        rows = np.column_stack([mag, acc, heading, pitch, roll])
        out += [protocol.encode(protocol.SAMPLE, int(c), *(f"{x:.4f}" for x in row))
                for c, row in zip(counters, rows, strict=True)]
        return out
