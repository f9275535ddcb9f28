"""``compass-eol init DIR``: the shipped station configs and recipes copied into a folder to edit."""

from __future__ import annotations

import shutil
import sys

from compass_eol.common.shipped import shipped

from .common import EXIT_OK, UsageError, path, program

#: What is copied, and the subfolder it goes to.
SHIPPED = (("compass_eol.stations", "", "stations"), ("compass_eol.recipes", "", "recipes"),
           ("compass_eol.recipes", "pictures", "recipes/pictures"), ("compass_eol.fixture", "profiles", "profiles"))


def cmd_init(args) -> int:
    """Copy every shipped file into DIR, refusing to overwrite any file already there (nothing is copied
    then): a station's edited config is never replaced by the shipped one."""
    plan = []
    for package, folder, sub in SHIPPED:
        suffix = "" if folder == "pictures" else ".toml"
        for _, src in sorted(shipped(package, folder, suffix).items()):
            plan.append((src, args.dir / sub / src.name))
    clash = [str(dst) for _, dst in plan if dst.exists() or dst.is_symlink()]
    if clash:
        raise UsageError(f"{clash[0]}: already exists; nothing copied ({len(clash)} file(s) would be replaced)")
    for src, dst in plan:
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)
        print(dst)
    print(f"compass-eol init: {len(plan)} files in {args.dir}; run one with: {program()} run --station "
          f"{args.dir / 'stations' / 'sim.toml'} --recipe {args.dir / 'recipes' / 'five_pose.toml'}",
          file=sys.stderr)
    return EXIT_OK


def add_parser(sub) -> None:
    p = sub.add_parser("init", help="copy the shipped station configs, recipes and drive profiles into DIR "
                       "to edit (never over an existing file)")
    p.add_argument("dir", type=path, help="the folder to copy into (created if missing; not empty text)")
    p.set_defaults(func=cmd_init)
