"""Space kept on the data disk for the records of a run that fills it.

A disk that fills during a run (another program's log, the raw streams of a long recipe) would leave a
unit that holds a newly committed block with no record of it. So every cycle starts with
``DATA_DIR/.reserve``, a file of ``results.disk_reserve_mb`` whose blocks are really allocated
(``posix_fallocate``), and as much again free beside it; a disk that cannot give both refuses the
cycle before any motion, naming the disk. A write of the record phase that finds the disk full
releases the reserve, and the record (then the note for the next start) is written into that space;
the next cycle allocates it again, or refuses to start while the disk is still full.
"""

from __future__ import annotations

import errno
import os
import shutil
from pathlib import Path

from compass_eol.results.store import StoreError

NAME = ".reserve"
#: What "the disk is full" looks like to a write: no space left, or the user's quota used up.
FULL = (errno.ENOSPC, errno.EDQUOT)


class DataDiskFull(StoreError):
    """The data disk cannot keep the reserve and the run's files: the station cannot store a run (an ERROR
    before motion, exit 3); the message names the disk."""


def disk_full(e: BaseException) -> bool:
    """Whether ``e`` (or what caused it) is a write that found the disk full."""
    while e is not None:
        if isinstance(e, OSError) and e.errno in FULL:
            return True
        e = e.__cause__ or e.__context__
    return False


class DiskReserve:
    def __init__(self, data_dir: Path, size_bytes: int):
        self.data_dir = Path(data_dir)
        self.size = int(size_bytes)
        self.path = self.data_dir / NAME

    def ensure(self) -> None:
        """The reserve allocated, and as much again free for the run's files; DataDiskFull otherwise."""
        if self.size <= 0:
            return
        self.data_dir.mkdir(parents=True, exist_ok=True)
        try:
            held = self.path.stat().st_blocks * 512 if self.path.is_file() else 0
            if held < self.size:
                self._allocate()
        except OSError as e:
            if not disk_full(e):
                raise
            self.path.unlink(missing_ok=True)
            raise self._full() from None
        if shutil.disk_usage(self.data_dir).free < self.size:
            raise self._full()

    def _allocate(self) -> None:
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT, 0o600)
        try:
            os.posix_fallocate(fd, 0, self.size)
            os.fsync(fd)
        finally:
            os.close(fd)

    def _full(self) -> DataDiskFull:
        free = shutil.disk_usage(self.data_dir).free
        return DataDiskFull(f"the data disk of {self.data_dir} is full: {free // 1024} kB free, a "
                            f"run needs {2 * self.size // 1024} kB ({self.size // (1 << 20)} MB kept for its "
                            "record, results.disk_reserve_mb, and as much for its files); free some space")

    def release(self) -> bool:
        """Give the reserve's space back for the record; False if there was none to give."""
        try:
            self.path.unlink()
            return True
        except FileNotFoundError:
            return False
