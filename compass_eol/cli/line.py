"""``compass-eol line``: the line dashboard, read only, from the line's PostgreSQL database (docs/line.md)."""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

from .common import UsageError, apart, integer, output, path

URL_ENV = "COMPASS_EOL_LINE_STORE"
TOKEN_ENV = "COMPASS_EOL_LINE_TOKEN"


def add_parser(sub) -> None:
    p = sub.add_parser("line", help="serve the line dashboard: every station's state, yields, Pareto, charts, "
                       "golden checks and units, from the line database (read only)",
                       epilog="Exit status: 0 stopped (Ctrl-C, SIGTERM), 2 bad input (--bind, --hostname, --shifts, "
                       "token, URL), 3 the line database could not be reached at start.")
    p.add_argument("--line-store", default=os.environ.get(URL_ENV),
                   help=f"the line's postgresql:// URL (default ${URL_ENV}; keep a password in ~/.pgpass or "
                   "PGPASSWORD, not here)")
    p.add_argument("--bind", default="127.0.0.1:8090", metavar="HOST:PORT",
                   help="where to listen (default 127.0.0.1:8090; any other host needs the token; port 0: any)")
    p.add_argument("--hostname", action="append", type=hostname, default=[], metavar="NAME",
                   help="a name (or address) the dashboard is opened by, e.g. a wall screen's "
                   "http://line-board.plant:8090 (repeatable; a public bind also answers this machine's names and "
                   "its interfaces' addresses)")
    p.add_argument("--token-file", type=path, help=f"the access token (default ${TOKEN_ENV}; generated for a "
                   "public bind and written to a file only you can read)")
    p.add_argument("--shifts", default="06:00,14:00,22:00", help="the shifts' local start hours (default "
                   "06:00,14:00,22:00)")
    p.add_argument("--hours", type=integer(1, 168), default=24, help="the window of the yields and the Pareto, "
                   "hours (default 24, 1 to 168)")
    p.add_argument("--url-file", type=output, help="write the dashboard's URL here once it listens (0600; removed "
                   "when it stops)")
    p.set_defaults(func=cmd_line)


def cmd_line(args) -> int:
    from compass_eol.panel.access import AccessError, parse_bind
    from compass_eol.results.line import Shifts
    if not args.line_store or not args.line_store.startswith(("postgresql://", "postgres://")):
        raise UsageError(f"--line-store: expected the line's postgresql:// URL (or ${URL_ENV})")
    shifts = Shifts.parse(args.shifts)
    apart([("--url-file", args.url_file)], [("--token-file", args.token_file, "the token this command reads")])
    try:
        host, port = parse_bind(args.bind)
        token = _token(args)
    except AccessError as e:
        raise UsageError(str(e)) from None
    return serve(args.line_store, host, port, token, shifts, args.hours, args.url_file, tuple(args.hostname))


#: A host name or an IP address as a Host header names it (no port, no scheme, no path).
_HOSTNAME = re.compile(r"[A-Za-z0-9]([A-Za-z0-9.-]{0,252})|\[?[0-9A-Fa-f:.]{2,45}\]?")


def hostname(text: str) -> str:
    """--hostname NAME: a DNS name or an IP address, as a browser puts it in the Host header."""
    if not _HOSTNAME.fullmatch(text):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a host name or an IP address (no port, scheme or "
                                         "path), e.g. line-board.plant")
    return text.strip("[]").lower()


def _token(args) -> str | None:
    from compass_eol.panel.access import AccessError, read_token_file
    if os.environ.get(TOKEN_ENV):
        return os.environ[TOKEN_ENV]
    try:
        return read_token_file(str(args.token_file)) if args.token_file else None
    except AccessError as e:
        raise AccessError(f"--token-file {e}") from None


def serve(url: str, host: str, port: int, token: str | None, shifts, hours: int, url_file: Path | None,
          hostnames: tuple[str, ...] = ()) -> int:
    import contextlib
    import secrets

    from compass_eol.common.fileio import remove_written
    from compass_eol.panel.access import Access
    from compass_eol.panel.dashboard import LineBoard
    from compass_eol.panel.lineapp import create_line_app
    from compass_eol.panel.server import PanelServer, bind_socket
    from compass_eol.results.store import PostgresStore, check_url
    check_url(url)                      # a port that is none is bad input, not a line database that is down
    PostgresStore(url).close()          # reachable, and its schema current, before anything listens
    board = LineBoard(url, shifts, hours)
    # a public bind answers this machine's names and, bound to every address, each address of its
    # interfaces (access.py, as the operator panel does), and the --hostname names
    access = Access.for_bind(host, port, token, secrets.token_urlsafe(24), hostnames=hostnames)

    @contextlib.asynccontextmanager
    async def lifespan(app):
        board.start()
        yield
        await board.shutdown("the dashboard stopped")
    app = create_line_app(board, access, lifespan)
    sock = bind_socket(access.host, access.port)
    where, url_written = _write_access_files(access, sock.getsockname()[1], url_file, token is None)
    try:
        print(f"compass-eol line: open {_url(access, sock.getsockname()[1], False)}"
              + (f" with the token in {where} (not shown; open the URL with ?token=<token> once)" if access.token
                 else "") + "; Ctrl-C stops", file=sys.stderr, flush=True)
        PanelServer(app, board).run(sockets=[sock])
    finally:
        remove_written(url_file, url_written)          # never a device or a file put there since
    return 0


def _url(access, port: int, with_token: bool) -> str:
    from compass_eol.panel.build import panel_url
    return panel_url(access, port, with_token)


def _write_access_files(access, port: int, url_file: Path | None, generated: bool) -> tuple[str, object]:
    """A generated token to a file only this user can read; the --url-file (0600, the URL with the token).
    Returns where the token is and the URL file written (to remove it)."""
    from compass_eol.common.fileio import atomic_write_text
    where = ""
    if access.token and generated:
        base = Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state") / "compass-eol"
        base.mkdir(parents=True, exist_ok=True)
        where = str(base / "line-token")
        atomic_write_text(where, access.token + "\n", mode=0o600)
    elif access.token:
        where = f"${TOKEN_ENV}" if os.environ.get(TOKEN_ENV) else "--token-file"
    written = None
    if url_file is not None:
        written = atomic_write_text(url_file, _url(access, port, True) + "\n", mode=0o600)
    return where, written
