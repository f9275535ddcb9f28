"""The ``compass_eol.compass`` entry point of the ACME S1 (pyproject.toml): its driver, its twin, what it holds."""

from __future__ import annotations

from compass_eol.fixture.errors import DeviceInitError
from compass_eol.fixture.plugins import CompassPlugin, ModelKind, UnitHolds

from .protocol import N_PARAMS


def open_unit(cfg, name, can_buses):
    """The driver of one ACME S1 on the serial port of ``cfg`` ([compass.serial])."""
    from .driver import AcmeDriver
    if cfg.serial is None:
        raise DeviceInitError(name, "an ACME S1 speaks on a serial port ([compass.serial])")
    return AcmeDriver(cfg, name)


PLUGIN = CompassPlugin(open_unit, "ACME S1: ASCII sentences, the static model only", transports=("serial",),
                       twin="acme_compass.twin:AcmeTwin",
                       holds=UnitHolds(ModelKind.STATIC, number_format=f"{N_PARAMS} decimals, 7 significant digits",
                                       read_back=True, atomic_commit=True, identity="version"))
