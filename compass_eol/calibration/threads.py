"""One BLAS thread: for the fit where the fit runs, and for the whole process of a station or a simulator.

The fit's linear algebra is on 39 x 39 matrices and (n, 39) products: extra BLAS threads buy nothing
there, and on a loaded host (two CPU-bound jobs per core) they cost 10-20x in contention. The limit is
set with threadpoolctl around the fit itself, so no caller (the offline command, the station's fit
phase, its workers, the panel, the benches) depends on an environment variable set before numpy was
imported, and a caller's own BLAS setting is back in force once the fit returns.

A station and a simulated fixture do the rest of their arithmetic on small blocks too, a few times a
second per stream (the simulated firmware's recursion is a 64 x 64 complex product a tick), and there
OpenBLAS's threads only spin: one quick run, station and simulator in one process beside a loaded host,
took 7-9 CPU-seconds with the library's default threads and 2.3-2.5 with one. So ``one_blas_thread_here``
limits the process they run in, for its life, when either starts (docs/stations.md).
"""

from __future__ import annotations

import functools

from threadpoolctl import threadpool_limits


def one_blas_thread(fn):
    @functools.wraps(fn)
    def limited(*args, **kwargs):
        with threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)
    return limited


def one_blas_thread_here() -> None:
    """Limit every BLAS library loaded in this process to one thread from now on (see the module's note)."""
    threadpool_limits(limits=1, user_api="blas")
