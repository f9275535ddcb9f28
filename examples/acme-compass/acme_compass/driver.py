"""The station's driver of an ACME S1 (acme_compass/protocol.py), keeping the compass-eol driver contract.

The unit holds only the static model (the magnetometer's A and c, the accelerometer's A and c): a block with
dynamic terms is refused before anything is sent. A written block is checked its own way: read back as the
decimal text the unit stores, number by number, and the unit's version of it named in the SAVE.
"""

from __future__ import annotations

import logging
import queue
import threading
import time

import numpy as np

from compass_eol.fixture.contract import ParamInfo, Settled
from compass_eol.fixture.config import CompassConfig
from compass_eol.fixture.errors import DeviceIOError, DeviceTimeoutError, ProtocolError
from compass_eol.fixture.protocol.eol_commands import Identity, ParamBlock, Sample, SampleBlock
from compass_eol.fixture.queues import SampleQueue
from compass_eol.fixture.serial_link import SerialLink

from . import protocol

log = logging.getLogger(__name__)
#: Commands asked again when their reply is lost (the rest change the unit: WRITE makes a new version).
READS = frozenset({"ID", "INFO", "READ", "STOP"})
#: Wall seconds a SAVE's reply may take (the flash write).
SAVE_TIMEOUT_S = 2.0


class AcmeDriver:
    def __init__(self, cfg: CompassConfig, name: str = "compass"):
        link = cfg.serial
        self.name = f"{name} on {link.port}"
        self.timeout_s, self.attempts = link.timeout_s, link.retries + 1
        self.link = SerialLink(self.name, link.port, link.baudrate, self._on_bytes)
        self.parser = protocol.SentenceParser()
        self._replies: queue.Queue[protocol.Sentence] = queue.Queue()
        self._samples = SampleQueue()
        self._lock = threading.Lock()
        self.counter_gaps = self.lost_samples = self.retries = 0
        self._last_counter: int | None = None
        self.last_arrival: float | None = None
        self.commit_sent: float | None = None
        self.rate_hz = 100

    # -- the link ----------------------------------------------------------------------
    def open(self) -> None:
        self.link.open()

    def close(self) -> None:
        self.link.close()

    def _on_bytes(self, chunk: bytes) -> None:
        now = time.monotonic()
        for s in self.parser.feed(chunk):
            if s.kind == protocol.SAMPLE and len(s.fields) == 11:
                try:
                    v = [float(x) for x in s.fields[2:]]
                    self._samples.put((Sample(int(s.fields[1]), tuple(v[0:3]), tuple(v[3:6]), *v[6:9]), now))
                except ValueError:
                    self.parser.bad += 1
            elif s.kind == protocol.REPLY and len(s.fields) >= 3:
                self._replies.put(s)

    def request(self, cmd: str, *args: object, timeout_s: float | None = None) -> tuple[str, ...]:
        """The OK reply's fields after ``CMD,OK``; a read whose reply is lost is asked again."""
        attempts = self.attempts if cmd in READS else 1
        for attempt in range(1, attempts + 1):
            try:
                return self._once(cmd, args, timeout_s or self.timeout_s)
            except DeviceTimeoutError:
                if attempt == attempts:
                    raise
                self.retries += 1
                log.warning("%s: no reply to %s: asking again (%d of %d)", self.name, cmd, attempt + 1, attempts)
        raise AssertionError("unreachable")

    def _once(self, cmd: str, args: tuple, timeout_s: float) -> tuple[str, ...]:
        with self._lock:
            while not self._replies.empty():
                self._replies.get_nowait()
            self.link.write(protocol.encode(protocol.QUERY, cmd, *args))
            deadline = time.monotonic() + timeout_s
            while (left := deadline - time.monotonic()) > 0:
                try:
                    s = self._replies.get(timeout=min(left, 0.05))
                except queue.Empty:
                    continue
                if s.fields[1] != cmd:
                    continue                # a late reply to an earlier request
                if s.fields[2] != "OK":
                    raise DeviceIOError(self.name, f"{cmd} refused: {','.join(s.fields[3:]) or 'no reason'}")
                return s.fields[3:]
            self.link.check()
            raise DeviceTimeoutError(self.name, f"no reply to {cmd} within {timeout_s:g} s")

    # -- identity and stream -------------------------------------------------------------
    def identify(self) -> Identity:
        f = self.request("ID")
        if len(f) != 3:
            raise ProtocolError(self.name, f"ID reply with {len(f)} fields, expected 3")
        return Identity(*f)

    def start_stream(self, rate_hz: int) -> None:
        self._samples.drain()
        self._last_counter = None
        self.request("START", int(rate_hz))
        self.rate_hz = int(rate_hz)

    def stop_stream(self) -> None:
        self.request("STOP")

    def read_samples(self, timeout_s: float, max_n: int | None = None) -> SampleBlock:
        got = self._samples.take(timeout_s, max_n, self.link.check)
        if got:
            self.last_arrival = got[-1][1]
        for s, _ in got:
            if self._last_counter is not None and s.counter != self._last_counter + 1:
                self.counter_gaps += 1
                self.lost_samples += max(s.counter - self._last_counter - 1, 0)
            self._last_counter = s.counter
        return SampleBlock.of([s for s, _ in got])

    # -- what it holds -------------------------------------------------------------------
    def _info(self) -> tuple[ParamInfo, bool]:
        f = self.request("INFO")
        try:
            version, source, n, busy = int(f[0]), protocol.SOURCES[f[1]], int(f[2]), f[3] == "1"
        except (IndexError, KeyError, ValueError):
            raise ProtocolError(self.name, f"INFO reply {','.join(f)} is malformed") from None
        return ParamInfo(n, version, source), busy

    def param_info(self) -> ParamInfo:
        """The active block: its parameter count, its version (the block's identity) and where it came from."""
        return self._info()[0]

    def _read_text(self) -> tuple[int, tuple[str, ...]]:
        f = self.request("READ")
        if len(f) != 1 + protocol.N_PARAMS:
            raise ProtocolError(self.name, f"READ reply with {len(f) - 1} parameters, expected {protocol.N_PARAMS}")
        return int(f[0]), f[1:]

    def read_params(self) -> ParamBlock:
        _, text = self._read_text()
        v = np.array([float(x) for x in text])
        return ParamBlock(float(self.rate_hz), (v[0:9].reshape(3, 3),), (), v[9:12], v[12:21].reshape(3, 3), v[21:24])

    def write_params(self, block: ParamBlock) -> int:
        """Write the static model; read it back as the unit stores it; returns the new block's version."""
        if block.p or block.q:
            raise ProtocolError(self.name, f"an ACME S1 holds the static model only, not orders p = {block.p}, "
                                f"q = {block.q}")
        acc_a = np.eye(3) if block.accel_A is None else block.accel_A
        acc_c = np.zeros(3) if block.accel_c is None else block.accel_c
        values = np.concatenate([np.ravel(block.a[0]), np.ravel(block.c), np.ravel(acc_a), np.ravel(acc_c)])
        sent = tuple(protocol.number(x) for x in values)
        (version,) = self.request("WRITE", *sent)
        back_version, back = self._read_text()
        if back != sent or back_version != int(version):
            first = next((i for i, (a, b) in enumerate(zip(back, sent, strict=True)) if a != b), None)
            raise ProtocolError(self.name, f"block read back differs from the one written (version {back_version}, "
                                f"first at parameter {first})")
        return int(version)

    def commit(self, version: int) -> None:
        self.commit_sent = time.monotonic()
        self.request("SAVE", version, timeout_s=max(self.timeout_s, SAVE_TIMEOUT_S))
        info = self.param_info()
        if info.crc32 != version or info.source != "committed":
            raise ProtocolError(self.name, f"after SAVE the unit reports {info.source} version {info.crc32}, "
                                f"expected committed {version}")

    def settled_info(self, timeout_s: float, since: float | None = None) -> Settled:
        deadline = (time.monotonic() if since is None else since) + timeout_s
        while True:
            try:
                info, busy = self._info()
            except DeviceTimeoutError:
                info, busy = None, True
            if info is not None and (not busy or time.monotonic() >= deadline):
                return Settled(info, busy)
            if time.monotonic() >= deadline:
                return Settled(self.param_info(), True)
            time.sleep(0.05)

    def factory_restore(self) -> None:
        self.request("RESTORE", timeout_s=max(self.timeout_s, SAVE_TIMEOUT_S))

    def reset(self) -> None:
        self.request("RESET")

    def stats(self) -> dict[str, int]:
        return {"bad_sentences": self.parser.bad, "overflow": self._samples.overflow, "retries": self.retries,
                "counter_gaps": self.counter_gaps, "lost_samples": self.lost_samples}
