"""What every command shares: its usage error, the exit statuses, the simulated station's flags."""

from __future__ import annotations

from .exits import EXIT_ABORTED, EXIT_BAD_INPUT, EXIT_DEVICE, EXIT_FAIL, EXIT_INTERRUPTED, EXIT_OK  # noqa: F401

from compass_eol.sim.unit import UNIT_KINDS  # noqa: E402,F401  (one catalogue: the simulator's)


class UsageError(ValueError):
    """A command-line value that is wrong for its flag."""


def time_scale(text: str) -> float:
    """``--time-scale``: a number (its range is checked with the other simulator options, in one line)."""
    return float(text)


def sim_options(args):
    """The simulated station's overrides (stations.compose.SimOptions) from --time-scale, --unit-kind and
    --unit-seed."""
    from compass_eol.stations.compose import SimOptions
    try:
        return SimOptions(getattr(args, "time_scale", None), getattr(args, "unit_kind", None),
                          getattr(args, "unit_seed", None))
    except ValueError as e:
        raise UsageError(f"--time-scale {e}") from None


def log_args(p) -> None:
    from pathlib import Path

    from compass_eol.stations.logs import LEVELS
    p.add_argument("--log-level", choices=LEVELS, type=str.lower, default=None,
                   help="log at this level and above (default: warning to stderr, info to --log-file)")
    p.add_argument("--log-file", type=Path, help="append the log to this file (rotated at 10 MB, 5 kept)")
