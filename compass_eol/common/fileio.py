"""Files in and out as a Unix tool treats them.

Out: ``-`` is stdout; a regular file (or a missing one) is replaced atomically (a temporary file in the
target folder, fsync, rename), so readers see the old file or the whole new one; a symlink is followed
and its target replaced, so the link stays a link; a device, FIFO or socket (/dev/null, a pipe) is
written as it is and never replaced.

In: ``-`` is stdin; a FIFO is read as it comes; a device (/dev/zero) is refused at once; whatever is
read is bounded by a limit the caller names, so a wrong path never reads without end.
"""

from __future__ import annotations

import contextlib
import os
import stat
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

STDIO = "-"


class InputError(ValueError):
    """An input file cannot be read as one: the message names the file and the reason."""


def is_stdio(path) -> bool:
    return str(path) == STDIO


def atomic_write_text(path: str | os.PathLike, text: str, mode: int = 0o644) -> None:
    """Write ``text`` to ``path`` (see the module's rules); on any failure ``path`` is untouched. ``mode``
    0o600 for a secret: the file never exists with wider permissions, not even for a moment."""
    if is_stdio(path):
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    path = Path(path)
    try:
        st = os.stat(path)                      # follows a symlink to what it names
    except FileNotFoundError:
        st = None
    if st is not None and not stat.S_ISREG(st.st_mode):
        with open(path, "w", encoding="utf-8", newline="") as f:    # /dev/null, a FIFO: write, never replace
            f.write(text)
        return
    if path.is_symlink():
        path = Path(os.path.realpath(path))     # replace what the link names; the link stays a link
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    try:
        os.fchmod(fd, mode)             # mkstemp makes 0600; results are shared (0644), secrets are not
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def summary_stream(output):
    """Where a command's one-line summary goes: stdout, unless its result is written there (``-``)."""
    return sys.stderr if is_stdio(output) else sys.stdout


def check_readable(path: str | os.PathLike, limit_bytes: int, what: str = "file") -> Path:
    """``path`` as a regular file of at most ``limit_bytes``; InputError naming it otherwise."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputError(f"{path}: no such {what}") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read: {e.strerror or e}") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"{path}: is a directory, not {_a(what)}")
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{path}: is a device or socket, not {_a(what)}")
    if st.st_size > limit_bytes:
        raise InputError(f"{path}: {st.st_size} bytes, more than the {what} may hold ({limit_bytes} bytes)")
    return path


def read_text(path: str | os.PathLike, limit_bytes: int, what: str = "file") -> str:
    """The whole text of a small input (a config, a recipe, a parameters file), bounded; ``-`` is stdin."""
    with input_file(path, limit_bytes, what) as p:
        try:
            return p.read_text(encoding="utf-8")
        except UnicodeDecodeError as e:
            raise InputError(f"{_name(path)}: not UTF-8 text (byte {e.start})") from None
        except OSError as e:
            raise InputError(f"{_name(path)}: cannot read: {e.strerror or e}") from None


@contextlib.contextmanager
def input_file(path: str | os.PathLike, limit_bytes: int, what: str = "file") -> Iterator[Path]:
    """A regular file to read ``path`` from: itself, or for stdin and a FIFO a temporary copy of at most
    ``limit_bytes`` (removed afterwards), so readers that size their work from the file can."""
    if not is_stdio(path):
        try:
            st = os.stat(path)
        except OSError:
            st = None
        if st is None or not stat.S_ISFIFO(st.st_mode):
            yield check_readable(path, limit_bytes, what)
            return
    src = sys.stdin.buffer if is_stdio(path) else open(path, "rb")
    with tempfile.NamedTemporaryFile(prefix="compass-eol-input-", suffix=Path(str(path)).suffix or ".tmp") as tmp:
        try:
            copied = _copy_bounded(src, tmp, limit_bytes)
        finally:
            if not is_stdio(path):
                src.close()
        if copied > limit_bytes:
            raise InputError(f"{_name(path)}: more than the {what} may hold ({limit_bytes} bytes)")
        tmp.flush()
        yield Path(tmp.name)


def _copy_bounded(src, dst, limit_bytes: int) -> int:
    n = 0
    while n <= limit_bytes and (chunk := src.read(min(1 << 20, limit_bytes + 1 - n))):
        dst.write(chunk)
        n += len(chunk)
    return n


def _a(what: str) -> str:
    return ("an " if what[:1] in "aeiou" else "a ") + what


def _name(path) -> str:
    return "<stdin>" if is_stdio(path) else str(path)

