"""One BLAS thread for the fit, set where the fit runs.

The fit's linear algebra is on 39 x 39 matrices and (n, 39) products: extra BLAS threads buy nothing
there, and on a loaded host (two CPU-bound jobs per core) they cost 10-20x in contention. The limit is
set with threadpoolctl around the fit itself, so no caller (the offline command, the station's fit
phase, its workers, the panel, the benches) depends on an environment variable set before numpy was
imported, and a caller's own BLAS setting is back in force once the fit returns.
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
