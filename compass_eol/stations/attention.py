"""Faults that need a person at the fixture: what ended a cycle, typed, so that a front end can stop taking
units and say what to do (the panel's station-down state, a line dashboard).

Only a fault of the fixture itself qualifies (one that ended every unit still in the cycle): the e-stop,
a drive alarm, an axis that moved without its load (stuck or slipping), a drive or the reference that
does not answer. A unit's own fault (its link, its firmware) ends that unit only and needs no one; a
reply taken late because this host was busy (HostStarvedError) is the host's, not a device's, and needs
no technician either. Nor does a guard opened or a light curtain broken (GuardOpen: the operator's act,
ABORTED; closing it is all the next unit needs). Nor does a hole in the reference's stream that ended
(ReferenceGapError: named, an ERROR, wherever it is found: the fit, the verification's scoring, a motion
check); a reference that does not come back is one that does not answer.
"""

from __future__ import annotations

import dataclasses
import enum

from compass_eol.fixture.errors import (DeviceInitError, DeviceNotAvailableError, DeviceTimeoutError,
                                        EmergencyStopActive, HostStarvedError)
from compass_eol.fixture.modbus.axis import AxisAlarmError

from .sequence import MotionMismatch


class Need(enum.StrEnum):
    """What the fixture needs before the next unit."""

    ESTOP = "e-stop"
    DRIVE_ALARM = "drive alarm"
    AXIS_STUCK = "axis stuck"
    DEVICE_SILENT = "device not answering"
    #: The stage found off level, or a run cut short (the program killed, the power lost), between cycles:
    #: the station's safe state and homing first, by a person's held start (the panel's recovery).
    SAFE_STATE = "safe state"


@dataclasses.dataclass(frozen=True)
class Attention:
    need: Need
    #: The device as its driver names it ("azimuth axis (device 1 on 127.0.0.1:42005)", "reference on ...").
    device: str
    #: The technical line (for the technician and the record).
    detail: str
    #: The drive's alarm code (DRIVE_ALARM, ESTOP from a drive), else None.
    code: int | None = None

    def to_json(self) -> dict:
        return {"need": str(self.need), "device": self.device, "detail": self.detail, "code": self.code}


def attention_of(e: BaseException, estop_alarms: tuple[int, ...]) -> Attention | None:
    """The person a fixture fault needs, or None (the unit's, the host's, the software's, the operator's)."""
    first = (str(e).splitlines() or [type(e).__name__])[0]
    device = getattr(e, "device", "")
    if isinstance(e, EmergencyStopActive):
        return Attention(Need.ESTOP, device, first)
    if isinstance(e, AxisAlarmError):
        need = Need.ESTOP if e.code in estop_alarms else Need.DRIVE_ALARM
        return Attention(need, device, first, e.code)
    if isinstance(e, MotionMismatch):
        return Attention(Need.AXIS_STUCK, device, first)
    if isinstance(e, HostStarvedError) or _a_compass(device):
        return None
    if isinstance(e, (DeviceNotAvailableError, DeviceTimeoutError, DeviceInitError)):
        return Attention(Need.DEVICE_SILENT, device, first)
    return None


def _a_compass(device: str) -> bool:
    """A unit under test, by its driver's name ("compass on ...", "slot 2 compass on ..."): the name before
    its port, whose path may say anything ("/tmp/compass-eol-sim-x/reference" is the reference's)."""
    return device.partition(" on ")[0].endswith("compass")
