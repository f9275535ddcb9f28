"""``compass-eol panel``: the operator panel for one station and recipe (docs/panel.md)."""

from __future__ import annotations

import contextlib
import os
import socket
import sys
from pathlib import Path

TOKEN_ENV = "COMPASS_EOL_PANEL_TOKEN"
UNIT_KINDS = ("good", "strong_hard_iron", "slow_sensor", "noisy", "dead_axis")


def add_parser(sub) -> None:
    p = sub.add_parser("panel", help="serve the operator panel: the station's cycles run from a browser",
                       epilog="Exit status: 0 stopped (Ctrl-C, SIGTERM: a running unit is aborted and made "
                       "safe first), 2 bad input (config, recipe, --bind, token), 3 a device failed at start.")
    p.add_argument("--station", required=True, type=Path, help="station config (stations/sim.toml: simulated)")
    p.add_argument("--recipe", required=True, type=Path, help="recipe file, e.g. recipes/five_pose.toml")
    p.add_argument("--bind", default="127.0.0.1:8080", metavar="HOST:PORT",
                   help="where to listen (default 127.0.0.1:8080; any other host needs the token; port 0: any)")
    p.add_argument("--operator", default=os.environ.get("COMPASS_EOL_OPERATOR", ""),
                   help="operator id shown and recorded (default $COMPASS_EOL_OPERATOR; changeable on the page)")
    p.add_argument("--engineering", action="store_true",
                   help="run a recipe the station does not accept in production: every unit marked ENGINEERING, "
                   "never in yield")
    p.add_argument("--url-file", type=Path, help="write the panel's URL here once it listens (for scripts)")
    p.add_argument("--endpoints", type=Path, help="a running `compass-eol sim`'s endpoints file")
    p.add_argument("--data-dir", type=Path, help="override the station's data directory")
    p.add_argument("--time-scale", type=float, help="simulated station: fixture clock speed-up")
    p.add_argument("--unit-kind", choices=UNIT_KINDS, help="simulated station: kind of the units placed")
    p.add_argument("--unit-seed", type=int, help="simulated station: the first unit (each next unit is the next seed)")
    from stations.logs import add_arguments
    add_arguments(p)
    p.set_defaults(func=cmd_panel)


def add_screenshots_parser(sub) -> None:
    p = sub.add_parser("screenshots", help="photograph the panel in each state (headless Chromium, simulated "
                       "station) for docs/panel.md")
    p.add_argument("--out", type=Path, default=Path("docs/panel"), help="folder for the PNGs (default docs/panel)")
    p.add_argument("--update", type=Path, metavar="FILE", help="rewrite the gallery section of FILE (docs/panel.md)")
    p.set_defaults(func=cmd_screenshots)


def cmd_screenshots(args) -> int:
    from . import screenshots
    from .browser import BrowserMissing
    try:
        shots = screenshots.run(args.out, progress=lambda m: print(m, file=sys.stderr, flush=True))
    except (BrowserMissing, RuntimeError) as e:     # no browser here, or the panel never reached a state
        print(f"compass-eol: error: {e}", file=sys.stderr)
        return 3
    if args.update:
        screenshots.update_doc(args.update, screenshots.gallery(shots, args.out, args.update))
    print(f"{len(shots)} screenshots in {args.out}")
    return 0


def _token(st) -> tuple[str | None, str]:
    """The configured token and where it came from (never the token itself in the second)."""
    from .access import read_token_file
    if os.environ.get(TOKEN_ENV):
        return os.environ[TOKEN_ENV], f"${TOKEN_ENV}"
    if st.panel.token_file:
        f = Path(st.panel.token_file)
        f = f if f.is_absolute() else Path(st.path).parent / f
        return read_token_file(str(f)), f"{st.path}: panel.token_file"
    return None, ""


def build(args):
    """Everything the panel serves, from the command's arguments: (app, control, access, sim)."""
    from stations.cli import _station_and_fixture
    from stations.config import load_station
    from stations.controller import Station
    from stations.names import check_operator

    from .access import Access, parse_bind
    from .app import create_app
    from .control import PanelControl, Sim
    from .events import Hub

    host, port = parse_bind(args.bind)
    check_operator(args.operator)
    cfg = load_station(args.station)
    if cfg.fixture.multi:
        raise ValueError(f"{args.station}: a station of {len(cfg.fixture.slots)} slots: the panel runs one-unit "
                         "stations; run it with compass-eol run --slot ...")
    token, _ = _token(cfg)
    st, recipe, fixture, scale, sim = _station_and_fixture(args)
    station = Station(st, recipe, fixture, scale, operator=args.operator, signals=False)
    station.fixture_slipped = sim.slipped_s if sim is not None else None
    seed = (args.unit_seed if args.unit_seed is not None else st.sim.unit_seed) + 1 if sim else 0
    control = PanelControl(station, Hub(), Sim(sim, seed) if sim else None, args.operator,
                           "engineering" if getattr(args, "engineering", False) else "production")
    access = Access.for_bind(host, port, token, control.csrf)
    return create_app(control, access, lifespan=_lifespan(control, args.url_file)), control, access, sim


def _lifespan(control, url_file: Path | None):
    @contextlib.asynccontextmanager
    async def lifespan(app):
        await control.refresh_counters()
        yield
        if not control.hub.closed:
            await control.shutdown("the panel stopped")
        if url_file is not None:
            url_file.unlink(missing_ok=True)
    return lifespan


def panel_url(access, port: int, with_token: bool) -> str:
    host = access.host
    if host in ("0.0.0.0", "::"):
        host = socket.gethostname()
    elif ":" in host:
        host = f"[{host}]"
    return f"http://{host}:{port}/" + (f"?token={access.token}" if with_token and access.token else "")


def cmd_panel(args) -> int:
    from calibration.fileio import atomic_write_text

    from .server import PanelServer, bind_socket

    for k in ("endpoints", "data_dir", "time_scale", "unit_kind", "unit_seed"):
        setattr(args, k, getattr(args, k, None))
    app, control, access, sim = build(args)
    try:
        sock = bind_socket(access.host, access.port)
        port = sock.getsockname()[1]
        generated = access.token is not None and not _token(control.cfg)[0]
        url = panel_url(access, port, generated)
        where = _token(control.cfg)[1]
        r = control.recipe
        print(f"compass-eol panel: station {control.cfg.station_id}, recipe {r.name} {r.version}; open {url}"
              + (f" (token from {where}, not shown)" if where and access.token else "")
              + "; Ctrl-C stops (a running unit is aborted and made safe first)", file=sys.stderr, flush=True)
        if args.url_file:
            atomic_write_text(args.url_file, url + "\n")
        PanelServer(app, control).run(sockets=[sock])
    finally:
        if sim is not None:
            sim.stop()
    return 0
