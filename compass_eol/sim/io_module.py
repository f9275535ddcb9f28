"""A simulated digital-input module on a Modbus line: the fixture's guard switch, light curtain and start
button wired to its inputs, as the station config's [safety.inputs] says.

The module's inputs are one bit array served three ways, as real modules offer one or more of them:
input n is discrete input n (function 02), coil n (01) and bit n % 16 of holding register n // 16 (03);
so whichever point the station config names reads the same wire. A real module's inputs cannot be
written; the simulator's can (coils by 05/15, registers by 06/16): a write there stands for a hand at the
fixture (opening the guard door, pressing the button), so a test or a demo can do it over the wire.
"""

from __future__ import annotations

from pymodbus.simulator import DataType, SimData, SimDevice

from ..fixture.config import InputConfig

#: How each input stands when the simulator starts: the guard closed, the curtain clear, the button up.
AT_START = {"guard": True, "light_curtain": True, "start": False}
#: Function codes the module serves (others answer exception 01).
FUNCTIONS = frozenset({1, 2, 3, 5, 6, 15, 16})


def index(cfg: InputConfig) -> int:
    """The input number of a configured point (a register's bit counts 16 per register)."""
    return 16 * cfg.address + cfg.bit if cfg.kind == "register" else cfg.address


class IoModuleSim:
    def __init__(self, device_id: int, wired: list[InputConfig]):
        self.device_id = device_id
        self.wired = {cfg.name: cfg for cfg in wired}
        self.words = max(index(c) for c in wired) // 16 + 1
        self.bits = [False] * (16 * self.words)
        #: Fixture time at which a held input lets go (start_press), by input name.
        self.release_at: dict[str, float] = {}
        self.requests = 0
        self.reset()

    def reset(self) -> None:
        """Every wired input as at the start (a technician's service closes the guard)."""
        self.release_at.clear()
        for name in self.wired:
            self.set(name, AT_START[name])

    def set(self, name: str, active: bool) -> None:
        """What INPUT_NAMES says of the input holds (``active``) or not: its level follows its polarity."""
        cfg = self.wired[name]
        self.bits[index(cfg)] = active == cfg.active_high

    def get(self, name: str) -> bool:
        cfg = self.wired[name]
        return self.bits[index(cfg)] == cfg.active_high

    def tick(self, now: float) -> None:
        for name, at in list(self.release_at.items()):
            if now >= at:
                del self.release_at[name]
                self.set(name, False)

    def _registers(self) -> list[int]:
        return [sum(1 << b for b in range(16) if self.bits[16 * w + b]) for w in range(self.words)]

    def simdevice(self) -> SimDevice:
        bits = [SimData(0, count=self.words, datatype=DataType.BITS)]
        regs = [SimData(0, count=self.words, datatype=DataType.REGISTERS)]
        return SimDevice(id=self.device_id, simdata=(bits, list(bits), regs, [SimData(0)]), action=self.action)

    async def action(self, fc, start, address, count, regs, values):
        self.requests += 1
        if values is None:
            regs[:] = self._registers()[:len(regs)]     # every read sees the wires as they are now
            return None
        if fc in (5, 15):
            for i, v in enumerate(values):
                self.bits[address + i] = bool(v)
        elif fc in (6, 16):
            for i, word in enumerate(values):
                for b in range(16):
                    self.bits[16 * (address + i) + b] = bool(word >> b & 1)
        return None
