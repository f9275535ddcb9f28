"""PostgreSQL for tests: the machine's server at 127.0.0.1:5432, a fresh schema per test, and a
TCP proxy the tests can take down and bring back (a database that goes away, for real)."""

from __future__ import annotations

import os
import socket
import threading
import uuid

import pytest

PG_HOST, PG_PORT = "127.0.0.1", int(os.environ.get("COMPASS_EOL_PG_PORT", "5432"))
PG_BASE = os.environ.get("COMPASS_EOL_PG_URL", f"postgresql://root@{PG_HOST}:{PG_PORT}/test")


def require_service(why: str) -> None:
    """Skip with the reason; under CI (CI=true) fail instead: a test whose service is missing never skips there."""
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(f"CI: required service missing: {why}")
    pytest.skip(why)


def pg_available() -> str | None:
    """None if the server answers, else why not."""
    try:
        import psycopg
        with psycopg.connect(PG_BASE, connect_timeout=3):
            return None
    except Exception as e:              # any failure means: skip, and say why
        return f"PostgreSQL at {PG_BASE} is not reachable: {str(e).strip().splitlines()[0]}"


@pytest.fixture
def pg_url():
    """A URL whose search_path is a new, empty schema (dropped after the test)."""
    why = pg_available()
    if why:
        require_service(why)
    import psycopg
    schema = f"t_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(PG_BASE, autocommit=True) as c:
        c.execute(f"CREATE SCHEMA {schema}")
    yield f"{PG_BASE}?options=-csearch_path%3D{schema}", schema
    with psycopg.connect(PG_BASE, autocommit=True) as c:
        c.execute(f"DROP SCHEMA {schema} CASCADE")


class TcpProxy:
    """Forwards 127.0.0.1:port to the database; ``down()`` drops every connection and stops listening."""

    def __init__(self, target=(PG_HOST, PG_PORT)):
        self.target = target
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        self.port = s.getsockname()[1]
        s.close()
        self._lsock = None
        self._conns: list[socket.socket] = []
        self._lock = threading.Lock()
        #: While set, connections stay open but nothing is forwarded: a database that went silent.
        self.silent = threading.Event()

    def up(self) -> None:
        ls = socket.socket()
        ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        ls.bind(("127.0.0.1", self.port))
        ls.listen(16)
        self._lsock = ls
        threading.Thread(target=self._accept, args=(ls,), daemon=True).start()

    def down(self) -> None:
        with self._lock:
            if self._lsock is not None:
                try:
                    self._lsock.shutdown(socket.SHUT_RDWR)   # wakes the blocked accept(); close alone does not
                except OSError:
                    pass
                self._lsock.close()
                self._lsock = None
            for c in self._conns:
                try:
                    c.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                c.close()
            self._conns.clear()

    def url(self, base_url: str) -> str:
        return base_url.replace(f"{PG_HOST}:{PG_PORT}", f"127.0.0.1:{self.port}")

    def _accept(self, ls) -> None:
        while True:
            try:
                client, _ = ls.accept()
            except OSError:
                return
            try:
                server = socket.create_connection(self.target, timeout=3)
                server.settimeout(None)     # the 3 s were for connecting; an idle connection stays up
            except OSError:
                client.close()
                continue
            with self._lock:
                self._conns += [client, server]
            for a, b in ((client, server), (server, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, a, b) -> None:
        try:
            while data := a.recv(65536):
                if not self.silent.is_set():
                    b.sendall(data)
        except OSError:
            pass
        finally:
            for s in (a, b):
                try:
                    s.close()
                except OSError:
                    pass
