"""``compass-eol demo``: one full cycle of the main job on the simulated station (``make demo``)."""

from __future__ import annotations

from pathlib import Path

from .common import EXIT_DEVICE, UNIT_KINDS, named, program
from .run import RunOptions, execute


def cmd_demo(args) -> int:
    """One full cycle of the main job on the simulated station: the operator's view."""
    print(f"compass-eol demo: simulated fixture (station {args.station}), recipe {args.recipe}, one simulated "
          "compass; calibration, write-back and verification.", flush=True)
    from compass_eol.stations.compose import SimOptions

    code = execute(
        RunOptions(
            args.station,
            args.recipe,
            data_dir=args.data_dir,
            sim=SimOptions(unit_kind=args.unit_kind),
            wait_prompts=False,
        ),
        args.stop,
    )
    print(f"operator panel (a shift of units from the browser): {program()} panel --station {args.station} "
          f"--recipe {args.recipe}, then open http://127.0.0.1:8080/", flush=True)
    return code


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="one full station cycle on the simulated fixture (what `make demo` runs)")
    p.add_argument("--station", type=named, default="sim",
                   help="station config: a shipped name or a path (default: sim)")
    p.add_argument("--recipe", type=named, default="five_pose",
                   help="recipe: a shipped name or a path (default: five_pose)")
    p.add_argument("--data-dir", type=Path, help="default: the station's (data/ in this folder)")
    p.add_argument("--unit-kind", choices=UNIT_KINDS)
    p.set_defaults(func=cmd_demo, takes_stop=True, bug_status=EXIT_DEVICE)
