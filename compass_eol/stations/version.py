"""The installed software's version, for records and --version (a light import)."""


def software_version() -> str:
    try:
        from importlib.metadata import version
        return version("compass-eol")
    except Exception:                   # not installed (running from a checkout)
        return "unknown"


def software_revision() -> str:
    """The version and, when running from a git checkout, its commit (``+dirty`` with local changes):
    what exactly made a verdict. Bounded: git gets 2 s, and its absence is no error."""
    import subprocess
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]         # the checkout holding compass_eol/
    rev = software_version()
    if not (root / ".git").exists():
        return rev
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                              text=True, timeout=2).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=2).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return rev
    return f"{rev} ({head}{'+dirty' if dirty else ''})" if head else rev
