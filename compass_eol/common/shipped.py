"""Files shipped inside the package (station configs, recipes, drive profiles), found by name.

``--station sim`` and ``--recipe five_pose`` work from any folder and from an
installed wheel; a path (anything with a ``/``, ending in ``.toml``, or an
existing file) always takes precedence over a name.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def shipped(package: str, folder: str = "", suffix: str = ".toml") -> dict[str, Path]:
    """The files of ``package`` (e.g. ``compass_eol.recipes``, or its ``folder``) ending in ``suffix``, by name
    without it."""
    root = resources.files(package)
    root = root / folder if folder else root
    return {Path(f.name).stem: Path(str(f)) for f in root.iterdir() if f.name.endswith(suffix) and f.is_file()}


def resolve(arg: str | Path, package: str, folder: str = "") -> Path:
    """``arg`` as a path if it looks like one or names an existing file, else the shipped file of that name;
    an unknown name comes back as a path, so the loader's "no such ..." names it."""
    text = str(arg)
    path = Path(arg)
    if "/" in text or text.endswith(".toml") or path.exists():
        return path
    return shipped(package, folder).get(text, path)


def missing(path: Path, what: str, package: str, folder: str = "") -> str:
    """The line for a file that is not there, with the names shipped: "x: no such recipe (shipped: fast, ...)"."""
    return f"{path}: no such {what} (shipped: {', '.join(sorted(shipped(package, folder)))})"
