"""Blocking work off the event loop, with a bound on how long the loop waits for it.

Each call runs in its own daemon thread, so a device or database that hangs
costs the caller ``timeout_s`` and never blocks the loop (or the safe state)
or the process's exit; the thread is never killed, it ends when its call
returns. The returned :class:`Job` can be awaited again later, bounded:
the station waits for an in-flight commit this way after an interruption.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from typing import Any, Protocol

from compass_eol.common.errors import DeviceError


class Pending(Protocol):
    """Work started earlier and awaited later, bounded: a Job here, or one in a fit worker process."""

    async def wait(self, timeout_s: float) -> Any: ...


class OffLoopTimeout(DeviceError, TimeoutError):
    """The blocking call did not return in time (it may still be running)."""


class Job:
    def __init__(self, what: str, fn: Callable[..., Any], *args):
        self.what = what
        loop = asyncio.get_running_loop()
        self.future: asyncio.Future = loop.create_future()
        self.done = threading.Event()

        def work():
            try:
                res, exc = fn(*args), None
            except BaseException as e:      # handed to the awaiting task, never lost in the thread
                res, exc = None, e
            self.done.set()
            try:
                loop.call_soon_threadsafe(self._settle, res, exc)
            except RuntimeError:            # the loop has closed: nobody waits any more
                pass

        self.thread = threading.Thread(target=work, name=f"offloop: {what}", daemon=True)
        self.thread.start()

    def _settle(self, res, exc) -> None:
        if not self.future.done():
            if exc is None:
                self.future.set_result(res)
            else:
                self.future.set_exception(exc)

    async def wait(self, timeout_s: float):
        """The call's result or exception; OffLoopTimeout if it is still running after ``timeout_s``.
        (asyncio.wait, not wait_for: the call's own TimeoutError must not read as this one, and a
        cancelled waiter must not cancel the future another waiter may still want.)"""
        done, _ = await asyncio.wait({self.future}, timeout=timeout_s)
        if not done:
            raise OffLoopTimeout(f"{self.what}: no answer within {timeout_s:g} s")
        return self.future.result()


async def off_loop(what: str, timeout_s: float, fn: Callable[..., Any], *args):
    """``fn(*args)`` in a thread; its result, or OffLoopTimeout after ``timeout_s``."""
    return await Job(what, fn, *args).wait(timeout_s)
