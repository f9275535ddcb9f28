"""The panel's server: uvicorn on a socket bound here, with the station's own signal handling.

SIGINT, SIGTERM and SIGHUP stop the server, but a unit that is running is
aborted first through the station's own path (safe state, record), and only
then do the event streams end and the server exit. The server never kills a
run and never re-raises the signal after it (uvicorn's default would end the
process by SIGTERM before the record is written).
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import socket
import threading

import uvicorn

from compass_eol.common.errors import UsageError, in_words
from compass_eol.stations.signals import SIGNALS

from .control import PanelControl


def bind_socket(host: str, port: int) -> socket.socket:
    """A listening TCP socket (IPv6 when the host is one); port 0 is chosen by the system."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
        sock.listen(128)
    except OSError as e:
        sock.close()
        raise UsageError(f"--bind {host}:{port}: {in_words(e)}") from e
    sock.set_inheritable(True)
    return sock


class PanelServer(uvicorn.Server):
    def __init__(self, app, control: PanelControl, tls: tuple[str, str] | None = None):
        cert, key = tls or (None, None)
        super().__init__(uvicorn.Config(app, log_level="warning", access_log=False, lifespan="on",
                                        timeout_graceful_shutdown=5, ws="none", ssl_certfile=cert,
                                        ssl_keyfile=key))
        self.control = control
        self.stopping = ""
        self._loop: asyncio.AbstractEventLoop | None = None

    async def serve(self, sockets=None) -> None:
        self._loop = asyncio.get_running_loop()
        await super().serve(sockets)

    def stop_threadsafe(self, reason: str, timeout_s: float = 120.0) -> None:
        """:meth:`stop` from another thread (a panel served in a thread: tests, screenshots)."""
        if self._loop is not None and not self.should_exit:
            asyncio.run_coroutine_threadsafe(self.stop(reason), self._loop).result(timeout_s)

    @contextlib.contextmanager
    def capture_signals(self):
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        old = {s: signal.signal(s, self._on_signal) for s in SIGNALS}
        try:
            yield
        finally:
            for s, h in old.items():
                signal.signal(s, h)

    def _on_signal(self, signum, _frame) -> None:
        if self.stopping or self._loop is None:
            return                      # already stopping: the safe state and the record finish by themselves
        self.stopping = f"{signal.Signals(signum).name} received"
        self._loop.call_soon_threadsafe(lambda: asyncio.ensure_future(self.stop(self.stopping)))

    async def stop(self, reason: str) -> None:
        """Abort a running unit (safe state, record), end the event streams, then let uvicorn exit."""
        try:
            await self.control.shutdown(reason)
        finally:
            self.should_exit = True
