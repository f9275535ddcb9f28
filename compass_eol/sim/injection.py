"""What each fault kind of sim/faults.py does to a running SimulatedFixture: one handler per kind.

``HANDLERS`` holds exactly the kinds ``faults.KINDS`` declares (tests/test_sim_cli.py checks it), so a
kind is declared, parsed and applied in one place each.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .faults import FaultSpec, slot_of

if TYPE_CHECKING:
    from .fixture import SimulatedFixture


def _firmware(fx: SimulatedFixture, f: FaultSpec):
    return fx.slots[slot_of(f.target)].firmware


def _link(fx: SimulatedFixture, f: FaultSpec):
    return fx.ref_link if f.target == "reference" else fx.slots[slot_of(f.target)].link


def _no_response(fx: SimulatedFixture, f: FaultSpec) -> None:
    if f.target == "io":
        fx.mute_io_modules()
        return
    fx.line_of(f.target).muted.add(fx.config.axes[f.target].device_id)
    fx.drives[f.target].link_dead = True


def _stuck(fx: SimulatedFixture, f: FaultSpec) -> None:
    d = fx.drives[f.target]
    d.stuck_at = float(d.kin.state(fx.clock.now())[0])


def _dropout(fx: SimulatedFixture, f: FaultSpec) -> None:
    now = fx.clock.now()
    fx.reference.dropout = (now, now + f.value)


def _magnetised_table(fx: SimulatedFixture, f: FaultSpec) -> None:
    for sl in fx.slots:
        sl.firmware.table_field_uT = np.array([f.value, 0.0, 0.0])


def _sync_jump(fx: SimulatedFixture, f: FaultSpec) -> None:
    fx.reference.jump_sync(int(f.value))


def _estop(fx: SimulatedFixture, f: FaultSpec) -> None:
    for d in fx.drives.values():
        d.estop()


def _input(name: str, active: bool):
    """A person at the fixture: the input ``name`` set to ``active`` (ValueError if it is not wired)."""
    return lambda fx, f: fx.io_module(name).set(name, active)


def _start_press(fx: SimulatedFixture, f: FaultSpec) -> None:
    m = fx.io_module("start")
    m.set("start", True)
    m.release_at["start"] = fx.clock.now() + f.value


def _set(obj, attr: str, value) -> None:
    setattr(obj, attr, value)


HANDLERS = {
    "no_response": _no_response,
    "exception": lambda fx, f: _set(fx.drives[f.target], "exception_code", int(f.value)),
    "alarm": lambda fx, f: fx.drives[f.target].arm_alarm(int(f.value)),
    "latency": lambda fx, f: _set(fx.drives[f.target], "latency_ms", (50.0, max(50.0, f.value))),
    "stuck": _stuck,
    "corrupt": lambda fx, f: _set(_link(fx, f), "corrupt_rate", f.value),
    "drop": lambda fx, f: _set(_link(fx, f), "drop_rate", f.value),
    "usb_latency": lambda fx, f: _set(_link(fx, f), "hold_ms", f.value),
    "disconnect": lambda fx, f: _link(fx, f).pull(None),
    "replug": lambda fx, f: _link(fx, f).pull(f.value),
    "dropout": _dropout,
    "sync_jump": _sync_jump,
    "reset_during_write": lambda fx, f: _set(_firmware(fx, f), "reset_on_write", True),
    "slow_commit": lambda fx, f: _set(_firmware(fx, f), "commit_s", f.value),
    "bad_crc": lambda fx, f: _set(_firmware(fx, f), "bad_crc", True),
    "readback_mismatch": lambda fx, f: _set(_firmware(fx, f), "readback_mismatch", True),
    "power_loss_commit": lambda fx, f: _set(_firmware(fx, f), "power_loss_on_commit", True),
    "magnetised_table": _magnetised_table,
    "stall": lambda fx, f: fx.clock.stall(f.value / 1000.0),
    "estop": _estop,
    "guard_open": _input("guard", False),
    "curtain_break": _input("light_curtain", False),
    "start_press": _start_press,
}


def apply(fx: SimulatedFixture, f: FaultSpec) -> None:
    HANDLERS[f.kind](fx, f)
