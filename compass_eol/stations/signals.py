"""What ends a run early: SIGINT, SIGTERM, SIGHUP, or an abort asked for in software (the panel's button).

While the phases run, a signal or :meth:`RunGuard.request` cancels the run's
task; the phase runner turns that into ABORTED and the controller makes the
fixture safe: one path for Ctrl-C and for the panel's Abort. A request is never
lost: the cancel is sent again every RECANCEL_S until the phases end (Python
3.11's ``wait_for`` can swallow a cancel that lands as its inner call
completes), and a run that received one before the safe state is ABORTED
whatever its phases did (:meth:`RunGuard.aborted`). From
:meth:`RunGuard.protect` on (safe state, record) further requests are only
noted: the safe state and the record are bounded and finish by themselves.
With ``signals`` the guard installs its own handlers for the run and restores
the previous ones on exit, so the loop's prompt behaves as before the run; a
process that handles signals itself (the panel's server) passes False and
calls :meth:`request`.
"""

from __future__ import annotations

import asyncio
import signal

#: Seconds between sends of a cancel the run has not yet taken.
RECANCEL_S = 0.2
SIGNALS = tuple(s for s in (getattr(signal, n, None) for n in ("SIGINT", "SIGTERM", "SIGHUP")) if s is not None)


class RunGuard:
    def __init__(self, task: asyncio.Task, signals: bool = True):
        self.task = task
        self.loop = asyncio.get_running_loop()
        self.signals = signals
        #: Why the run was asked to end, in order ("SIGTERM received", "Abort pressed on the panel").
        self.received: list[str] = []
        self.protected = False
        self._old: dict[int, object] = {}
        self._before_safe: list[str] = []

    def request(self, reason: str) -> bool:
        """Ask the run to end (thread- and signal-safe); False once the safe state has begun."""
        self.received.append(reason)
        if self.protected:
            return False
        self.loop.call_soon_threadsafe(self._cancel)
        return True

    def _cancel(self) -> None:
        """Cancel the run's task, and again shortly, until the phases have ended (protect)."""
        if self.protected or self.task.done():
            return
        self.task.cancel()
        self.loop.call_later(RECANCEL_S, self._cancel)

    @property
    def aborted(self) -> bool:
        """An end was asked for before the safe state began: the run is ABORTED, whatever its phases did."""
        return bool(self._before_safe)

    def _on_signal(self, signum, _frame) -> None:
        self.request(f"{signal.Signals(signum).name} received")

    def __enter__(self):
        for s in SIGNALS if self.signals else ():
            try:
                self._old[s] = signal.signal(s, self._on_signal)
            except ValueError:          # not the main thread: the caller handles interruption itself
                break
        return self

    def protect(self) -> None:
        self._before_safe = list(self.received)
        self.protected = True

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        return False

    @property
    def reason(self) -> str:
        return self.received[0] if self.received else ""


#: The name the command line's code has used since issue 9.
SignalGuard = RunGuard
