"""A station config's [sim] table: what the simulator simulates beyond the station's devices.

The simulator parses its own table (the station's parser hands it over); its defaults are SimConfig's
and SimUnit's own, never repeated here.
"""

from __future__ import annotations

from compass_eol.common.toml_table import TomlTable

from .faults import parse_fault
from .fixture import SimConfig, SimUnit
from .unit import SEED_MAX, UNIT_KINDS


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
