"""The panel's composition: an opened station (stations/compose.py) served as the operator panel: its
state machine, access rules and app, as ``compass-eol panel`` and the test harness both build it."""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
from pathlib import Path

from compass_eol.common.errors import InputError

TOKEN_ENV = "COMPASS_EOL_PANEL_TOKEN"


def config_token(st) -> tuple[str | None, str]:
    """The configured token and where it came from (never the token itself in the second)."""
    from .access import AccessError, read_token_file
    if os.environ.get(TOKEN_ENV):
        return os.environ[TOKEN_ENV], f"${TOKEN_ENV}"
    if st.panel.token_file:
        f = Path(st.panel.token_file)
        f = f if f.is_absolute() else Path(st.path).parent / f
        try:
            return read_token_file(str(f)), f"{st.path}: panel.token_file"
        except AccessError as e:
            raise AccessError(f"{st.path}: panel.token_file: {e}") from None
    return None, ""


def tls_files(st) -> tuple[str, str] | None:
    """The panel's TLS certificate and key (station config, relative to its folder), or None: HTTP."""
    if not st.panel.tls_cert:
        return None
    base = Path(st.path).parent
    files = []
    for key, name in (("tls_cert", st.panel.tls_cert), ("tls_key", st.panel.tls_key)):
        f = Path(name) if Path(name).is_absolute() else base / name
        if not f.is_file():
            raise InputError(f"{st.path}: panel.{key}: {f}: no such file")
        files.append(str(f))
    return files[0], files[1]


def build_panel(opened, bind: str = "127.0.0.1:8080", operator: str = "", mode: str = "production",
                first_seed: int | None = None):
    """Everything the panel serves for ``opened`` (an OpenStation): (app, control, access)."""
    from compass_eol.stations.names import check_operator

    from .access import Access, parse_bind
    from .app import create_app
    from .control import PanelControl
    from .events import Hub
    from .runview import Sim

    host, port = parse_bind(bind)
    check_operator(operator)
    st = opened.config
    token, _ = config_token(st)
    sim = opened.simulator
    control = PanelControl(opened, Hub(), Sim(sim, _next_seed(st, first_seed)) if sim else None, operator, mode)
    access = Access.for_bind(host, port, token, control.csrf, st.panel.hostnames, tls_files(st) is not None,
                             st.station_id)
    return create_app(control, access, lifespan=_lifespan(control)), control, access


def _next_seed(st, first_seed: int | None) -> int:
    """The seed of the next simulated unit placed after the ones the simulator starts with."""
    seeds = [u.seed for u in st.sim.units] if st.sim.units else [st.sim.unit_seed]
    return (first_seed if first_seed is not None else max(seeds)) + 1


def token_file(st) -> Path:
    """Where a generated token is kept for this station: readable by its owner only."""
    return st.data_dir / "panel" / f"token-{st.station_id}"


def _lifespan(control):
    @contextlib.asynccontextmanager
    async def lifespan(app):
        await control.refresh_counters()
        await control.desk.start()          # the stage and the run marker read; the idle watch (panel/truth.py)
        lease = asyncio.create_task(control.watch_lease(), name="panel-control-lease")
        try:
            yield
        finally:
            lease.cancel()
        if not control.hub.closed:
            await control.shutdown("the panel stopped")
    return lifespan


def panel_url(access, port: int, with_token: bool) -> str:
    host = access.host
    if host in ("0.0.0.0", "::"):
        host = socket.gethostname()
    elif ":" in host:
        host = f"[{host}]"
    scheme = "https" if access.tls else "http"
    return f"{scheme}://{host}:{port}/" + (f"?token={access.token}" if with_token and access.token else "")
