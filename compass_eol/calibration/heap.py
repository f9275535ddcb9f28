"""Where the fit's temporaries live: glibc's malloc, tuned once per process.

Each Levenberg-Marquardt iteration allocates and frees arrays of about 1 MB
per pose (mode responses, filter blocks). glibc serves an allocation above
its mmap threshold with a fresh mmap, whose pages fault in zeroed every time,
and it moves that threshold up only after freeing a large mmapped block. So
the fit's speed depended on what the process happened to do before: the same
fit took 0.23 s after one CSV reader and 0.31 s after another (0.46 s with the
threshold held at its 128 KiB start). Fixing the threshold at 8 MiB keeps those
temporaries on the heap, where freed memory is reused; blocks above it (the
16,384-row blocks of an hours-long dataset) are still mapped and returned.
"""

from __future__ import annotations

import functools
import os

MMAP_THRESHOLD_BYTES = 8 << 20
TRIM_THRESHOLD_BYTES = 16 << 20
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3      # glibc's mallopt parameters (malloc.h)


@functools.cache
def keep_temporaries_on_heap() -> bool:
    """Set glibc's mmap and trim thresholds, unless the environment already sets them (MALLOC_*_ variables
    win) or the C library is not glibc. Returns whether they were set."""
    if any(k in os.environ for k in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")):
        return False
    try:
        import ctypes
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) and mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))
