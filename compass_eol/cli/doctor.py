"""``compass-eol doctor``: is the station ready, one line per line, device, store and clock."""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

from .common import EXIT_DEVICE, EXIT_OK, log_args, named


def cmd_doctor(args) -> int:
    """Is the station ready: one line per line, device, store and clock (operations/doctor.py)."""
    from compass_eol.stations.compose import open_station
    from compass_eol.operations.doctor import as_json, diagnose

    with open_station(args.station, None, endpoints=args.endpoints) as opened:
        checks = diagnose(opened.config, opened.fixture, opened.time_scale)
    if args.json:
        print(json.dumps(as_json(checks), indent=1))
    else:
        for c in checks:
            print(c.line())
    bad = [c for c in checks if not c.ok]
    verdict = f"compass-eol doctor: {'ready' if not bad else f'NOT READY: {len(bad)} of {len(checks)} checks failed'}"
    print(verdict, file=sys.stderr)
    logging.getLogger("compass_eol.operations.doctor").info("%s", verdict)     # the log file says it too
    return EXIT_OK if not bad else EXIT_DEVICE


def add_parser(sub) -> None:
    p = sub.add_parser("doctor", help="is the station ready: every line, drive, reference, compass slot, store "
                       "and the clock, one line each (bring-up, and after a fault); exit 0 ready, 3 not")
    p.add_argument(
        "--station",
        type=named,
        required=True,
        help="station config: a shipped name (sim, sim4) or a path; a [sim] table: its simulator",
    )
    p.add_argument("--endpoints", type=Path, help="a running `compass-eol sim`'s endpoints file")
    p.add_argument("--json", action="store_true", help="the checks as JSON on stdout")
    log_args(p)
    p.set_defaults(func=cmd_doctor)
