"""``compass-eol panel`` and ``screenshots``: the operator panel for one station and recipe (docs/panel.md)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from .common import (SEED_MAX, UNIT_KINDS, UsageError, apart, folder, log_args, named, output, path, seed, sim_options,
                     time_scale)


def add_parser(sub) -> None:
    p = sub.add_parser("panel", help="serve the operator panel: the station's cycles run from a browser",
                       epilog="Exit status: 0 stopped (Ctrl-C, SIGTERM: a running unit is aborted and made "
                       "safe first), 2 bad input (config, recipe, --bind, token), 3 a device failed at start.")
    p.add_argument("--station", type=named, required=True, help="station config: a shipped name (sim) or a path")
    p.add_argument("--recipe", type=named, required=True,
                   help="recipe: a shipped name (five_pose, fast, quick) or a path")
    p.add_argument("--bind", default="127.0.0.1:8080", metavar="HOST:PORT",
                   help="where to listen (default 127.0.0.1:8080; any other host needs the token; port 0: any)")
    p.add_argument("--operator", default=os.environ.get("COMPASS_EOL_OPERATOR", ""),
                   help="operator id shown and recorded (default $COMPASS_EOL_OPERATOR; changeable on the page)")
    p.add_argument("--engineering", action="store_true",
                   help="run a recipe the station does not accept in production: every unit marked ENGINEERING, "
                   "never in yield")
    p.add_argument("--url-file", type=output, help="write the panel's URL here once it listens (for scripts; "
                   "removed when the panel stops)")
    p.add_argument("--endpoints", type=path, help="a running `compass-eol sim`'s endpoints file")
    p.add_argument("--data-dir", type=path, help="override the station's data directory")
    p.add_argument("--time-scale", type=time_scale, help="simulated station: fixture clock speed-up")
    p.add_argument("--unit-kind", choices=UNIT_KINDS, help="simulated station: kind of the units placed")
    p.add_argument("--unit-seed", type=seed, help=f"simulated station: the first unit (0 to {SEED_MAX}; each next "
                   "unit is the next seed)")
    log_args(p)
    p.set_defaults(func=cmd_panel)
    add_screenshots_parser(sub)


def add_screenshots_parser(sub) -> None:
    p = sub.add_parser("screenshots", help="photograph the panel in each state (headless Chromium, simulated "
                       "station) for docs/panel.md")
    p.add_argument("--out", type=folder, default=Path("docs/panel"), help="folder for the PNGs (default docs/panel)")
    p.add_argument("--update", type=output, metavar="FILE", help="rewrite the gallery section of FILE (docs/panel.md)")
    p.set_defaults(func=cmd_screenshots)


def cmd_screenshots(args) -> int:
    from compass_eol.panel import screenshots
    from compass_eol.panel.browser import BrowserMissing
    try:
        shots = screenshots.run(args.out, progress=lambda m: print(m, file=sys.stderr, flush=True))
    except (BrowserMissing, RuntimeError) as e:     # no browser here, or the panel never reached a state
        print(f"compass-eol: error: {e}", file=sys.stderr)
        return 3
    if args.update:
        screenshots.update_doc(args.update, screenshots.gallery(shots, args.out, args.update))
    print(f"{len(shots)} screenshots in {args.out}")
    return 0


def cmd_panel(args) -> int:
    from compass_eol.common.fileio import remove_written
    from compass_eol.panel.build import build_panel, config_token, tls_files
    from compass_eol.panel.down import read_pin
    from compass_eol.panel.server import PanelServer, bind_socket
    from compass_eol.stations.compose import open_station
    from compass_eol.stations.config import load_station

    from compass_eol.panel.access import is_loopback, parse_bind
    if args.url_file is not None and str(args.url_file) == "-" and not is_loopback(parse_bind(args.bind)[0]):
        raise UsageError("--url-file -: the URL carries the panel's token, which is never printed; give a file")
    cfg = load_station(args.station)
    tls = tls_files(cfg)
    config_token(cfg)               # a token or PIN file that cannot be one: one line before anything starts
    from compass_eol.common.shipped import resolve
    apart([("--url-file", args.url_file), ("--log-file", args.log_file)],
          [("--endpoints", args.endpoints, "the endpoints file this command reads"),
           ("--station", resolve(args.station, "compass_eol.stations"), "the station config this command reads"),
           ("--recipe", resolve(args.recipe, "compass_eol.recipes"), "the recipe this command reads")])
    read_pin(cfg)
    with open_station(cfg, args.recipe, endpoints=args.endpoints, data_dir=args.data_dir,
                      sim=sim_options(args)) as opened:
        app, control, access = build_panel(opened, args.bind, args.operator,
                                           "engineering" if args.engineering else "production",
                                           first_seed=args.unit_seed)
        sock = bind_socket(access.host, access.port)
        port = sock.getsockname()[1]
        where, url_written = _write_access_files(control.cfg, access, port, args.url_file)
        try:
            print(_banner(control, access, port, where), file=sys.stderr, flush=True)
            PanelServer(app, control, tls).run(sockets=[sock])
        finally:
            remove_written(args.url_file, url_written)      # never a device or a file put there since
    return 0


def _banner(control, access, port: int, where: str) -> str:
    """Where the panel is and where its token is (never the token)."""
    from compass_eol.panel.build import panel_url
    r = control.recipe
    return (f"compass-eol panel: station {control.cfg.station_id}, recipe {r.name} {r.version}; open "
            f"{panel_url(access, port, False)}" + (f" with the token in {where} (not shown; open the URL with "
            "?token=<token> once)" if access.token else "")
            + "; Ctrl-C stops (a running unit is aborted and made safe first)")


def _write_access_files(cfg, access, port: int, url_file: Path | None) -> tuple[str, object]:
    """A generated token to a file only this user can read, the --url-file (0600, the whole URL for a
    kiosk); returns where the token is ("" without one) and the URL file written (to remove it)."""
    from compass_eol.common.fileio import atomic_write_text
    from compass_eol.panel.build import config_token, panel_url, token_file
    _, where = config_token(cfg)
    if access.token and not where:
        where = str(token_file(cfg))
        Path(where).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(where, access.token + "\n", mode=0o600)
    written = None
    if url_file is not None:
        written = atomic_write_text(url_file, panel_url(access, port, True) + "\n", mode=0o600)
    return where, written
