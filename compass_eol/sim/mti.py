"""A simulated Xsens MTi on its Xbus protocol: config and measurement states, MTData2 output and SyncIn.

Served: GoToConfig, GoToMeasurement (the packet counter restarts at 0), ReqDID, ReqProductCode, ReqFWRev,
SetOutputConfiguration and SetSyncSettings (empty: asked; with data: set), Reset. In config state only those
are answered; in measurement state only the state changes and Reset (anything else: Error 0x04, invalid
message), as the MTi does. Output: free-running at the orientation's configured rate, or, with SyncIn
SendLatest on In1, the latest sample on every edge of the compass's SYNC OUT (skip factor honoured).
The truth, the noise and the latency are the VN-100 twin's (sim/vn100.py), so the two families measure alike.
"""

from __future__ import annotations

import logging
import struct

import numpy as np

from ..fixture.protocol import xbus
from .vn100 import VN100Sim

log = logging.getLogger(__name__)

PRODUCT_CODE, DEVICE_ID, FIRMWARE = b"MTi-630-SIM", bytes.fromhex("03700A5C"), bytes([1, 12, 0])
#: The data identifiers this twin outputs, and their highest rates (Hz).
OUTPUTS = {xbus.PACKET_COUNTER: 0xFFFF, xbus.SAMPLE_TIME_FINE: 0xFFFF, xbus.EULER_NED: 400,
           xbus.ACCELERATION_NED: 400, xbus.MAGNETIC_FIELD_NED: 100, xbus.STATUS_WORD: 0xFFFF}
DEFAULT_OUTPUT = [(xbus.PACKET_COUNTER, 0xFFFF), (xbus.SAMPLE_TIME_FINE, 0xFFFF), (xbus.EULER_NED, 100)]
#: SampleTimeFine ticks per second.
FINE_HZ = 10_000
#: What each state answers besides the state changes.
CONFIG_ONLY = (xbus.REQ_DID, xbus.REQ_PRODUCT_CODE, xbus.REQ_FW_REV, xbus.SET_OUTPUT_CONFIGURATION,
               xbus.SET_SYNC_SETTINGS)


class MTiSim(VN100Sim):
    """The VN-100 twin's truth and noise, on the MTi's wire: its registers are not used."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._xparser = xbus.MessageParser()
        self.measuring = True
        self.output = list(DEFAULT_OUTPUT)
        #: (function, line, polarity, trigger once, skip first, skip factor, width, offset), or None.
        self.sync = None
        self.packet_counter = 0

    # -- what the fixture asks of a reference twin -------------------------------------
    def feed(self, data: bytes, now: float) -> None:
        for msg in self._xparser.feed(data):
            log.debug("simulated MTi: message %#04x (%d bytes)", msg.mid, len(msg.data))
            reply = self._command(msg.mid, msg.data, now)
            if reply is not None:
                self._out.append(xbus.encode(*reply))

    def jump_sync(self, edges: int) -> None:
        """Its packet counter jumps by ``edges`` (fault sync_jump): the count the station pairs by is off."""
        self.packet_counter += edges

    def on_sync(self, counters: np.ndarray, times: np.ndarray) -> None:
        """SYNC IN edges, one per streamed compass sample: with SendLatest, the latest sample on each."""
        start = self.sync_count
        self.sync_count += len(counters)
        if not (self.measuring and self._send_latest()):
            return
        every = self.sync[5] + 1
        idx = [i for i in range(len(times)) if (start + i + 1) % every == 0]
        if idx:
            self._packets(np.asarray(times)[idx])

    def tick(self, now: float, sentences: bool = True, heard: bool = True) -> list[bytes]:
        """As the VN-100's (sim/vn100.py): output nobody would receive is counted, not built."""
        if sentences and self.measuring and not self._send_latest():
            rate = dict(self.output).get(xbus.EULER_NED, 0)
            n = int((now - self._t_next) * rate) if 0 < rate < 0xFFFF else 0
            if n > 0:
                t = self._t_next + (np.arange(n) + 1) / rate if heard else None
                self._t_next += n / rate
                if heard:
                    self._packets(t)
                else:
                    self.packet_counter += n
        elif sentences:
            self._t_next = now
        out, self._out = self._out, []
        return out

    # -- output ------------------------------------------------------------------------
    def _send_latest(self) -> bool:
        return self.sync is not None and self.sync[0] == xbus.SYNC_SEND_LATEST and self.sync[1] == xbus.SYNC_LINE_IN1

    def _packets(self, t: np.ndarray) -> None:
        keep = ~((t >= self.dropout[0]) & (t < self.dropout[1]))
        t = t[keep]
        if not len(t):
            self.packet_counter += int((~keep).sum())      # sent while the module was out: counted, not seen
            return
        h, p, r, mag, acc, _ = self._state(t - self.latency)
        field = mag / self.field[0]                         # the MTi's field is normalised to its magnitude
        want = {xdi for xdi, _ in self.output}
        for i in range(len(t)):
            items = []
            if xbus.PACKET_COUNTER in want:
                items.append((xbus.PACKET_COUNTER, struct.pack(">H", self.packet_counter & 0xFFFF)))
            if xbus.SAMPLE_TIME_FINE in want:
                items.append((xbus.SAMPLE_TIME_FINE, struct.pack(">I", int(t[i] * FINE_HZ) & 0xFFFFFFFF)))
            if xbus.EULER_NED in want:
                items.append((xbus.EULER_NED, struct.pack(">3f", r[i], p[i], h[i])))
            if xbus.ACCELERATION_NED in want:
                items.append((xbus.ACCELERATION_NED, struct.pack(">3f", *acc[i])))
            if xbus.MAGNETIC_FIELD_NED in want:
                items.append((xbus.MAGNETIC_FIELD_NED, struct.pack(">3f", *field[i])))
            if xbus.STATUS_WORD in want:
                items.append((xbus.STATUS_WORD, struct.pack(">I", 0x00000003)))     # self test and filter valid
            self.packet_counter += 1
            self._out.append(xbus.encode(xbus.MTDATA2, xbus.mtdata2(items)))

    # -- commands ----------------------------------------------------------------------
    def _command(self, mid: int, data: bytes, now: float) -> tuple[int, bytes] | None:
        if mid == xbus.GO_TO_CONFIG:
            self.measuring = False
            return mid + 1, b""
        if mid == xbus.GO_TO_MEASUREMENT:
            self.measuring, self.packet_counter, self._t_next = True, 0, now
            return mid + 1, b""
        if mid == xbus.RESET:
            self.measuring, self.output, self.sync, self._t_next = True, list(DEFAULT_OUTPUT), None, now
            self._out.append(xbus.encode(mid + 1))
            return xbus.WAKEUP, b""             # as the MTi does as it comes up again
        if mid == xbus.WAKEUP:
            return None
        if self.measuring or mid not in CONFIG_ONLY:
            return xbus.ERROR, bytes([0x04])
        return self._configure(mid, data)

    def _configure(self, mid: int, data: bytes) -> tuple[int, bytes]:
        if mid == xbus.REQ_DID:
            return mid + 1, DEVICE_ID
        if mid == xbus.REQ_PRODUCT_CODE:
            return mid + 1, PRODUCT_CODE.ljust(20, b" ")
        if mid == xbus.REQ_FW_REV:
            return mid + 1, FIRMWARE
        if mid == xbus.SET_OUTPUT_CONFIGURATION:
            return self._output_configuration(data)
        return self._sync_settings(data)

    def _output_configuration(self, data: bytes) -> tuple[int, bytes]:
        if data:
            if len(data) % 4:
                return xbus.ERROR, bytes([0x04])
            items = [struct.unpack(">HH", data[i:i + 4]) for i in range(0, len(data), 4)]
            if any(xdi not in OUTPUTS or not (0 < rate <= OUTPUTS[xdi] or rate == 0xFFFF) for xdi, rate in items):
                return xbus.ERROR, bytes([0x21])
            self.output = items
        return xbus.SET_OUTPUT_CONFIGURATION + 1, xbus.output_configuration(self.output)

    def _sync_settings(self, data: bytes) -> tuple[int, bytes]:
        size = struct.calcsize(xbus.SYNC_SETTING)
        if data:
            if len(data) % size:
                return xbus.ERROR, bytes([0x04])
            self.sync = struct.unpack(xbus.SYNC_SETTING, data[:size])
            self.sync_count = 0
        return xbus.SET_SYNC_SETTINGS + 1, b"" if self.sync is None else struct.pack(xbus.SYNC_SETTING, *self.sync)
