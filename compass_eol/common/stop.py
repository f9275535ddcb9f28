"""A process asked to stop: SIGINT, SIGTERM and SIGHUP owned by one object from the first moment of a
command to its last (the station's use: stations/signals.py).

The handler never raises where the program happens to be (opening a fixture, writing a record): it
notes the request and passes it to what is attached (``Station.stop``: the cycle in progress aborted
with the fixture made safe, no other started); only a wait for the operator (:meth:`StopRequest.prompt`)
is ended by an exception. A command that does not take stop requests releases them
(:meth:`StopRequest.release`): the signals get their usual meaning back, and one that came while the program loaded is
delivered then.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Callable

SIGNALS = tuple(s for s in (getattr(signal, n, None) for n in ("SIGINT", "SIGTERM", "SIGHUP")) if s is not None)


class StopRequested(Exception):
    """A stop request that ended a prompt (the station was idle and safe)."""


class StopRequest:
    """SIGINT, SIGTERM and SIGHUP for as long as it is entered: each asks the process to stop. What the
    request reaches is attached: ``on_stop(reason)`` (``Station.stop``: the cycle in progress is aborted,
    safe state first, and no other starts), and inside :meth:`prompt` a :class:`StopRequested` ends the
    wait. Anywhere else the handler only notes the request: the code checks :attr:`requested` where it
    may stop (before motion, between units), so no exception lands in the middle of opening a fixture or
    writing a record."""

    def __init__(self, on_stop: Callable[[str], object] | None = None):
        self.on_stop = on_stop
        #: Why the process was asked to stop, in order ("SIGTERM received").
        self.reasons: list[str] = []
        self._waiting = False
        self._old: dict[int, object] = {}
        #: The signals received, in order.
        self.signums: list[int] = []

    @property
    def requested(self) -> bool:
        return bool(self.reasons)

    @property
    def reason(self) -> str:
        return self.reasons[0] if self.reasons else ""

    def attach(self, on_stop: Callable[[str], object] | None) -> None:
        """What a request reaches from now on (None: nothing; a request already made reaches it at once)."""
        self.on_stop = on_stop
        if on_stop is not None and self.reasons:
            on_stop(self.reasons[0])

    def ask(self, reason: str) -> None:
        self.reasons.append(reason)
        if self.on_stop is not None:
            self.on_stop(reason)
        if self._waiting:
            self._waiting = False
            raise StopRequested(reason)

    def _on_signal(self, signum, _frame) -> None:
        self.signums.append(signum)
        self.ask(f"{signal.Signals(signum).name} received")

    def release(self) -> None:
        """The signals back to what they were; one that came meanwhile is delivered now (a command that
        does not take stop requests acts on it as it always would)."""
        self._restore()
        if self.signums:
            signal.raise_signal(self.signums[0])

    @contextlib.contextmanager
    def prompt(self):
        """A wait for the operator that a stop request ends (StopRequested), also one made before it."""
        if self.reasons:
            raise StopRequested(self.reasons[0])
        self._waiting = True
        try:
            yield
        finally:
            self._waiting = False

    def __enter__(self):
        for s in SIGNALS:
            try:
                self._old[s] = signal.signal(s, self._on_signal)
            except ValueError:          # not the main thread: the caller handles interruption itself
                break
        return self

    def _restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()

    def __exit__(self, *exc):
        self._restore()
        return False
