"""A station config's [sim] table: what the simulator simulates beyond the station's devices.

The simulator parses its own table (the station's parser hands it over); its defaults are SimConfig's
and SimUnit's own, never repeated here. The types live here, not beside the simulated fixture, so the
station's config imports them without the simulator (its threads, asyncio, pymodbus, pyserial).
"""

from __future__ import annotations

from dataclasses import dataclass

from compass_eol.common.toml_table import TomlTable

from .faults import FaultSpec, parse_fault
from .unit import SEED_MAX, UNIT_KINDS


@dataclass(frozen=True)
class SimUnit:
    """The unit the simulator puts in one slot of a multi-slot fixture ([[sim.units]])."""

    kind: str = "good"
    seed: int = 1
    serial: str | None = None
    #: False: the slot is empty (nothing answers on its link).
    present: bool = True
    #: How the slot truly sits on the table, deg; None: as the station config says (mount_deg).
    mount_deg: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class SimConfig:
    """What the simulator simulates beyond the station's devices: the unit, the field, time, faults."""

    time_scale: float = 1.0
    seed: int = 0
    unit_kind: str = "good"
    unit_seed: int = 1
    serial: str | None = None
    field_intensity_uT: float = 50.94
    field_inclination_deg: float = 65.99
    #: Magnetic heading of the turntable's zero, deg.
    north_offset_deg: float = 37.0
    compass_rate_hz: float = 100.0
    reference_heading_noise_deg: float = 0.03
    reference_tilt_noise_deg: float = 0.01
    #: Age of the reference's attitude when it is sent (its filter latency): the delay between the streams.
    reference_latency_s: float = 0.001
    #: Drive communication watchdog: a moving drive that hears nothing for this long stops with alarm
    #: 0x84. Wall seconds: communication runs on the wire's clock, whatever the time scale.
    watchdog_s: float = 0.5
    can_channel: str | None = None
    #: python-can interface of the simulated CAN bus: "virtual" (this process only) or "udp_multicast"
    #: (any process on this host; can_channel is then the multicast group).
    can_interface: str = "virtual"
    faults: tuple[FaultSpec, ...] = ()
    #: One per slot of a multi-slot fixture; empty: one unit of unit_kind/unit_seed/serial.
    units: tuple[SimUnit, ...] = ()


def parse_sim(sm: TomlTable, n_slots: int) -> SimConfig:
    """The [sim] table of a station of ``n_slots`` slots; the table's own error class names the key."""
    d = SimConfig()
    sim = SimConfig(
        time_scale=sm.get("time_scale", float, d.time_scale, lo=0.01, hi=100.0),
        seed=sm.get("seed", int, d.seed, lo=0, hi=SEED_MAX),
        unit_kind=sm.get("unit_kind", str, d.unit_kind, choices=UNIT_KINDS),
        unit_seed=sm.get("unit_seed", int, d.unit_seed, lo=0, hi=SEED_MAX),
        serial=sm.get("serial", str, d.serial),
        field_intensity_uT=sm.get("field_intensity_uT", float, d.field_intensity_uT, lo=5.0, hi=100.0),
        field_inclination_deg=sm.get("field_inclination_deg", float, d.field_inclination_deg, lo=-89.0, hi=89.0),
        north_offset_deg=sm.get("north_offset_deg", float, d.north_offset_deg, lo=-360.0, hi=360.0),
        compass_rate_hz=sm.get("compass_rate_hz", float, d.compass_rate_hz, choices=(50.0, 100.0, 200.0)),
        reference_heading_noise_deg=sm.get("reference_heading_noise_deg", float, d.reference_heading_noise_deg,
                                           lo=0.0, hi=5.0),
        reference_tilt_noise_deg=sm.get("reference_tilt_noise_deg", float, d.reference_tilt_noise_deg, lo=0.0,
                                        hi=5.0),
        watchdog_s=sm.get("watchdog_s", float, d.watchdog_s, lo=0.01, hi=60.0),
        reference_latency_s=sm.get("reference_latency_s", float, d.reference_latency_s, lo=0.0, hi=0.5),
        can_channel=sm.get("can_channel", str, d.can_channel),
        faults=_faults(sm, n_slots),
        units=_units(sm, n_slots),
    )
    sm.done()
    return sim


def _faults(sm: TomlTable, n_slots: int) -> tuple:
    out = []
    for i, f in enumerate(sm.get("faults", list, [])):
        if not isinstance(f, str):
            raise sm.err(f"faults[{i}]", "expected a string like 'alarm:azimuth@5'")
        try:
            out.append(parse_fault(f, slots=n_slots))
        except ValueError as e:
            raise sm.err(f"faults[{i}]", str(e)) from None
    return tuple(out)


def _units(sm: TomlTable, n_slots: int) -> tuple[SimUnit, ...]:
    """[[sim.units]]: the unit the simulator puts in each slot (kind, seed, serial), or an empty slot."""
    tabs = sm.tables("units", required=False)
    if tabs and len(tabs) != n_slots:
        raise sm.err("units", f"{len(tabs)} units for {n_slots} slots: give one per slot "
                     "(present = false for an empty one)")
    d = SimUnit()
    out = []
    for t in tabs:
        mount = t.get("mount_deg", list, None)
        out.append(SimUnit(t.get("kind", str, d.kind, choices=UNIT_KINDS),
                           t.get("seed", int, d.seed, lo=0, hi=SEED_MAX),
                           t.get("serial", str, d.serial), t.get("present", bool, d.present),
                           None if mount is None else t.numbers("mount_deg", None, -360.0, 360.0, 3)))
        t.done()
    return tuple(out)
