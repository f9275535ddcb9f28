"""Fitted parameters (calibration.model.ArxParams) as the unit's parameter block (fixture.protocol)."""

from __future__ import annotations

from compass_eol.calibration.model import ArxParams
from compass_eol.fixture.protocol.eol_commands import ParamBlock


def to_block(params: ArxParams) -> ParamBlock:
    acc = params.accel
    return ParamBlock(params.sample_rate_hz, tuple(params.a), tuple(params.b), params.c,
                      None if acc is None else acc.A, None if acc is None else acc.c)
