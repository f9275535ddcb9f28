"""The fit worker processes of a multi-slot fixture: N units' fits, data files and reports side by side.

Started in a thread as a cycle begins (the forkserver's preload takes about a second), so the workers come
up while the fixture moves and the fit phase does not wait for interpreters to start; kept for the next
cycle. Without workers (a one-unit station, or workers that did not start) every job runs in a thread of
this process (stations/offloop.py), with the same ``wait(timeout_s)``.
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import multiprocessing as mp
import os
from collections.abc import Callable

from .offloop import Job, OffLoopTimeout, Pending, off_loop

#: Environment variables that set the BLAS thread count of a fit worker process.
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: The fit workers' start-up, at most (the forkserver imports the fit and the report once).
POOL_START_S = 60.0


class FitWorkers:
    def __init__(self, note: Callable[[str], None]):
        #: Where a worker problem that changes nothing but speed is said (the operator's progress notes).
        self.note = note
        self._pool: cf.ProcessPoolExecutor | None = None
        self._size = 0
        #: The workers' start-up, until it is awaited.
        self._starting: asyncio.Future | None = None

    @property
    def in_processes(self) -> bool:
        """Whether jobs run in worker processes rather than threads."""
        return self._pool is not None

    def begin(self, n_units: int) -> None:
        """Start (or keep) workers for ``n_units`` beside the cycle's first phases."""
        self._starting = asyncio.ensure_future(off_loop("starting the fit workers", POOL_START_S, self._start,
                                                        n_units))

    async def ready(self) -> None:
        """Wait for the workers a cycle began starting; if they did not start, jobs run in threads."""
        task, self._starting = self._starting, None
        if task is None:
            return
        try:
            await task
        except Exception as e:
            self.note(f"the fit worker processes did not start ({e}): fitting in this process")

    def _start(self, n_units: int) -> None:
        """As many workers as the units or the cores, from a clean interpreter each (not a fork of threads)."""
        n = max(1, min(n_units, os.cpu_count() or 1))
        if self._pool is not None and self._size >= n:
            return
        self.close()
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(["compass_eol.stations.fitworker"])
        # one BLAS thread per worker: N workers each spinning a core's worth of BLAS threads on the same
        # cores run 3-4x slower than one thread each (8 fits on 2 cores: 4.7 s against 1.4 s)
        saved = {k: os.environ.get(k) for k in BLAS_THREADS}
        os.environ.update({k: "1" for k in BLAS_THREADS})
        try:
            from .fitjob import lower_priority
            self._pool = cf.ProcessPoolExecutor(n, mp_context=ctx, initializer=lower_priority)
            self._size = n
            for _ in range(n):              # the forkserver and the workers start now, with that setting
                self._pool.submit(int)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v

    def submit(self, what: str, fn, *args) -> Pending:
        """Start ``fn(*args)`` in a worker process (or a thread); await its ``wait(timeout_s)`` later."""
        if self._pool is None:
            return Job(what, fn, *args)
        return _PoolJob(what, asyncio.wrap_future(self._pool.submit(fn, *args)))

    async def run(self, what: str, timeout_s: float, fn, *args):
        """``fn(*args)`` in a worker process when there are workers, else in a thread; bounded."""
        return await self.submit(what, fn, *args).wait(timeout_s)

    def close(self) -> None:
        """Stop the workers (the station process is done with units, or one died)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class _PoolJob:
    """A job in the fit workers, awaited like an off_loop Job."""

    def __init__(self, what: str, fut: asyncio.Future):
        self.what, self.future = what, fut

    async def wait(self, timeout_s: float):
        done, _ = await asyncio.wait({self.future}, timeout=timeout_s)
        if not done:
            raise OffLoopTimeout(f"{self.what}: no answer within {timeout_s:g} s")
        return self.future.result()
