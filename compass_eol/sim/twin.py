"""What a factory's compass twin is: its simulated firmware on its own serial wire protocol (docs/plugins.md).

The simulated fixture hosts it in a slot as it hosts the shipped firmware: it hands the twin the bytes the
station sent and sends the bytes the twin returns, through the slot's pseudo-terminal (so the link's faults,
a dropped or corrupted byte, a pulled adapter, reach it as they reach the shipped unit), and gives it the
unit's raw sensor (sim/sensor.py). The twin keeps its own parameter block, applies it to the raw samples,
and says what the fixture keeps of it when the unit leaves (its flash). A twin on CAN is not hosted yet.
"""

from __future__ import annotations

from .sensor import UnitSensor


class SerialTwin:
    """Subclass this in a compass plugin's package, and name the subclass as the plugin's ``twin``."""

    #: The conformance kit's driver steps whose reply ``lose_next_reply`` can lose (operations/conformance.py).
    steps: tuple[str, ...] = ()

    def __init__(self, sensor: UnitSensor, now: float):
        self.sensor = sensor
        #: The unit's serial, model and firmware (``unit.serial`` ...), as the simulator made it.
        self.unit = sensor.unit
        #: Faults the fixture's injection sets (docs/protocols.md) that a twin may honour: a wrong block identity
        #: reported, one read-back corrupted, power lost in the next commit, a reset while a block is written.
        self.bad_crc = self.readback_mismatch = self.power_loss_on_commit = self.reset_on_write = False
        #: Fixture seconds a commit takes (the flash write; ``slow_commit``).
        self.commit_s = 0.05

    # -- the wire: implemented by the twin -------------------------------------------------
    def receive(self, data: bytes, now: float) -> list[bytes]:
        """The station's bytes that reached the unit by fixture time ``now``: returns the frames (or sentences)
        the unit answers with, in order; each is what a link fault (a byte dropped or corrupted) strikes."""
        raise NotImplementedError

    def tick(self, now: float) -> list[bytes]:
        """The unit's own frames due by ``now`` (its stream, a reply that waited for its flash write)."""
        raise NotImplementedError

    # -- what the fixture keeps and shows -------------------------------------------------
    @property
    def streaming(self) -> bool:
        return False

    @property
    def source(self) -> str:
        """What the unit holds active, as the snapshot shows it ("factory", "committed", ...)."""
        return "factory"

    @property
    def nv_source(self) -> str:
        return self.source

    def flash(self) -> object:
        """What the unit keeps when it leaves the fixture (given back to ``restore_flash`` when it returns)."""
        return None

    def restore_flash(self, kept: object, now: float) -> None:
        """Power up holding what ``flash`` kept."""

    @property
    def table_field_uT(self):
        return self.sensor.table_field_uT

    @table_field_uT.setter
    def table_field_uT(self, value) -> None:
        self.sensor.table_field_uT = value

    # -- the conformance kit's hooks (operations/conformance.py) ---------------------------
    def lose_next_reply(self, step: str) -> None:
        """The next reply of driver step ``step`` is lost; the unit still does the step."""
        raise NotImplementedError

    def lose_power_in_next_commit(self) -> None:
        self.power_loss_on_commit = True
