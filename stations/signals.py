"""SIGINT, SIGTERM and SIGHUP during a run: the run is cancelled (ABORTED), never the process killed.

While the phases run, a signal cancels the run's task; the phase runner turns
that into ABORTED and the controller makes the fixture safe. From
:meth:`SignalGuard.protect` on (safe state, record) further signals are only
noted: the safe state and the record are bounded and finish by themselves.
The previous handlers are restored on exit, so the loop's prompt behaves as
before the run.
"""

from __future__ import annotations

import asyncio
import signal

SIGNALS = tuple(s for s in (getattr(signal, n, None) for n in ("SIGINT", "SIGTERM", "SIGHUP")) if s is not None)


class SignalGuard:
    def __init__(self, task: asyncio.Task):
        self.task = task
        self.loop = asyncio.get_running_loop()
        self.received: list[str] = []
        self.protected = False
        self._old: dict[int, object] = {}

    def _on_signal(self, signum, _frame) -> None:
        self.received.append(signal.Signals(signum).name)
        if not self.protected:
            self.loop.call_soon_threadsafe(self.task.cancel)

    def __enter__(self):
        for s in SIGNALS:
            try:
                self._old[s] = signal.signal(s, self._on_signal)
            except ValueError:          # not the main thread: the caller handles interruption itself
                break
        return self

    def protect(self) -> None:
        self.protected = True

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        return False

    @property
    def reason(self) -> str:
        return f"{self.received[0]} received" if self.received else ""
