"""A panel served from a thread of this process, on the simulated station: for tests and screenshots.

The same build as ``compass-eol panel`` (panel/build.py), bound to an
ephemeral loopback port; the simulator object stays reachable, so a caller
can place units, inject faults and look at the axes.
"""

from __future__ import annotations

import threading
import time
import urllib.request
from pathlib import Path

from compass_eol.stations.compose import SimOptions, open_station

from .build import build_panel, panel_url
from .control import HOLD_S
from .server import PanelServer, bind_socket


class PanelThread:
    def __init__(self, station: Path, recipe: Path, data_dir: Path, time_scale: float = 20.0,
                 operator: str = "", unit_kind: str | None = None, unit_seed: int | None = None,
                 bind: str = "127.0.0.1:0", engineering: bool = False):
        self.opened = open_station(station, recipe, data_dir=Path(data_dir),
                                   sim=SimOptions(time_scale, unit_kind, unit_seed))
        try:
            self.app, self.control, self.access = build_panel(self.opened, bind, operator,
                                                              "engineering" if engineering else "production",
                                                              first_seed=unit_seed)
        except BaseException:
            self.opened.close()
            raise
        self.sim = self.opened.simulator
        self.sock = bind_socket(self.access.host, self.access.port)
        self.url = panel_url(self.access, self.sock.getsockname()[1], False)
        self.server = PanelServer(self.app, self.control)
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.sock]}, name="panel")

    def __enter__(self) -> PanelThread:
        self.thread.start()
        deadline = time.monotonic() + 30.0
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                self.close()
                raise RuntimeError("the panel did not start")
            time.sleep(0.01)
        return self

    def on_loop(self, fn, timeout_s: float = 30.0):
        """``fn()`` on the panel's event loop, its result (what the panel itself would call there: a test puts
        the station down this way without running a unit into a fault)."""
        import asyncio

        async def call():
            return fn()
        return asyncio.run_coroutine_threadsafe(call(), self.server._loop).result(timeout_s)

    def get(self, path: str) -> bytes:
        with urllib.request.urlopen(self.url.rstrip("/") + path, timeout=10) as r:
            return r.read()

    def close(self, reason: str = "the test ended") -> None:
        try:
            self.server.stop_threadsafe(reason)
        finally:
            self.thread.join(60.0)
            self.opened.close()

    def __exit__(self, *exc) -> None:
        self.close()


class ApiClient:
    """The documented HTTP API (docs/api.md) as a line controller would use it: the CSRF value from
    /api/session, then control claimed, its key on every action. ``call`` answers (status, JSON)."""

    def __init__(self, url: str, token: str | None = None):
        self.url, self.token = url.rstrip("/"), token
        self.key = ""
        self.technician = ""
        self.csrf = self.call("/api/session")[1]["csrf"]

    def call(self, path: str, body: dict | None = None, timeout_s: float = 30.0) -> tuple[int, dict]:
        import json
        import urllib.error
        headers = {"Content-Type": "application/json", "X-CSRF-Token": getattr(self, "csrf", ""),
                   "X-Control-Key": self.key, "X-Technician-Key": self.technician}
        if self.token:
            headers["Authorization"] = f"Bearer {self.token}"
        req = urllib.request.Request(self.url + path, None if body is None else json.dumps(body).encode(), headers,
                                     method="GET" if body is None else "POST")
        try:
            with urllib.request.urlopen(req, timeout=timeout_s) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read() or b"{}")

    def claim(self, operator: str, screen: str = "test", takeover: bool = False) -> int:
        status, doc = self.call("/api/control/claim", {"operator": operator, "screen": screen, "takeover": takeover})
        self.key = doc.get("key", self.key)
        return status

    def state(self) -> dict:
        return self.call("/api/state")[1]

    def held(self, path: str, body: dict | None = None, timeout_s: float = 30.0) -> tuple[int, dict]:
        """A held act (/api/confirm, /api/start, /api/next) as the page sends it, F2 held HOLD_S, sent
        again while the screen has only just come up; bounded so that a broken panel fails."""
        deadline = time.monotonic() + timeout_s
        while True:
            code, doc = self.call(path, {"held_s": HOLD_S, **(body or {})})
            if code != 409 or "only just come up" not in doc.get("error", "") or time.monotonic() > deadline:
                return code, doc
            time.sleep(0.1)

    def start_unit(self, serial: str | None) -> tuple[int, dict]:
        """A unit of a recipe without steps: its serial armed (None: read from the unit), then started by
        the held start act. Answers the first refusal, or the start's answer."""
        code, doc = self.call("/api/arm", {"serial": serial})
        return (code, doc) if code != 200 else self.held("/api/start")

    def wait(self, cond, what: str, timeout_s: float = 180.0) -> dict:
        """Poll the state until ``cond(state)``; bounded so that a broken panel fails instead of hanging."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            s = self.state()
            if cond(s):
                return s
            time.sleep(0.1)
        raise AssertionError(f"the panel never reached {what}; it is {s['state']}: {s.get('down') or s['units']}")
