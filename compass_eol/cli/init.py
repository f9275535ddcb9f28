"""``compass-eol init DIR``: the shipped station configs and recipes copied into a folder to edit."""

from __future__ import annotations

import contextlib
import shutil
import sys

from compass_eol.common.errors import WriteError
from compass_eol.common.shipped import shipped

from .common import EXIT_OK, UsageError, path, program

#: What is copied, and the subfolder it goes to.
SHIPPED = (("compass_eol.stations", "", "stations"), ("compass_eol.recipes", "", "recipes"),
           ("compass_eol.recipes", "pictures", "recipes/pictures"), ("compass_eol.fixture", "profiles", "profiles"))


def cmd_init(args) -> int:
    """Copy every shipped file into DIR, refusing to overwrite any file already there (nothing is copied
    then): a station's edited config is never replaced by the shipped one."""
    if str(args.dir) == "-":            # stdin/stdout everywhere else: not a folder's name by accident
        raise UsageError("init -: a folder to copy into is needed, not a stream (./- names a folder called -)")
    plan = []
    for package, folder, sub in SHIPPED:
        suffix = "" if folder == "pictures" else ".toml"
        for _, src in sorted(shipped(package, folder, suffix).items()):
            plan.append((src, args.dir / sub / src.name))
    clash = [str(dst) for _, dst in plan if dst.exists() or dst.is_symlink()]
    if clash:
        raise UsageError(f"{clash[0]}: already exists; nothing copied ({len(clash)} file(s) would be replaced)")
    _copy(plan)
    for _, dst in plan:                 # only once every file is in place: a stdout that fails halfway
        print(dst)                      # (`> /dev/full`) leaves a whole copy, not a half one
    print(f"compass-eol init: {len(plan)} files in {args.dir}; run one with: {program()} run --station "
          f"{args.dir / 'stations' / 'sim.toml'} --recipe {args.dir / 'recipes' / 'five_pose.toml'}",
          file=sys.stderr)
    return EXIT_OK


def _copy(plan) -> None:
    """Every file, or none: a copy that fails (a full disk, a folder it may not write) removes what this
    call created, files and folders, and names the file it failed on (WriteError, exit 2)."""
    made: list = []
    try:
        for src, dst in plan:
            missing = [d for d in (dst.parent, *dst.parent.parents) if not d.exists()]
            dst.parent.mkdir(parents=True, exist_ok=True)
            made += reversed(missing)
            shutil.copyfile(src, dst)
            made.append(dst)
    except OSError as e:
        for p in reversed(made):
            with contextlib.suppress(OSError):
                p.rmdir() if p.is_dir() else p.unlink()
        raise WriteError(dst, e) from None


def add_parser(sub) -> None:
    p = sub.add_parser("init", help="copy the shipped station configs, recipes and drive profiles into DIR "
                       "to edit (never over an existing file)")
    p.add_argument("dir", type=path, help="the folder to copy into (created if missing; not empty text)")
    p.set_defaults(func=cmd_init)
