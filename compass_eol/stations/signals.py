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
The handlers are :class:`StopRequest`'s, the one owner of SIGINT, SIGTERM and
SIGHUP in a station process: ``run`` installs one for the whole command (a
stop ends the loop: the cycle in progress is aborted, no other starts, a
prompt ends); a Station whose ``signals`` is True installs one for each run
(library use); the panel's server handles signals itself and calls
:meth:`RunGuard.request` through ``Station.abort``.
"""

from __future__ import annotations

import asyncio

from compass_eol.common.stop import SIGNALS, StopRequest, StopRequested  # noqa: F401  (the station's signals)

#: Seconds between sends of a cancel the run has not yet taken.
RECANCEL_S = 0.2


class RunGuard:
    def __init__(self, task: asyncio.Task):
        self.task = task
        self.loop = asyncio.get_running_loop()
        #: Why the run was asked to end, in order ("SIGTERM received", "Abort pressed on the panel").
        self.received: list[str] = []
        self.protected = False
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

    def protect(self) -> None:
        self._before_safe = list(self.received)
        self.protected = True

    @property
    def late(self) -> list[str]:
        """The requests that came once the safe state had begun: noted in the record, they end no phase."""
        return self.received[len(self._before_safe):] if self.protected else []

    @property
    def reason(self) -> str:
        return self.received[0] if self.received else ""
