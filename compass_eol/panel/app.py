"""The panel's HTTP side (Starlette): the page, its files, the event stream, the operator's actions, reports.

Every route goes through :class:`Guard` (Host, token, CSRF, security
headers). The page is one HTML file with the CSRF value filled in; its CSS
and JavaScript are served from the package (no CDN, no build step). State
goes to viewers as server-sent events: a full snapshot on connect (and on a
reconnect, or when a viewer fell behind), then changes.
"""

from __future__ import annotations

import asyncio
import html
import json
import math
import re
from pathlib import Path

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, RedirectResponse, Response, \
    StreamingResponse
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from compass_eol.recipes.recipe import PICTURE_TYPES
from compass_eol.results.record import UNIDENTIFIED
from compass_eol.stations.names import BadNameError, check_name

from .access import STALE_CSRF, Access
from .control import PanelControl, Refused
from .seat import SeatRefused
from .technician import Caller
from .events import dumps, stream

STATIC = Path(__file__).with_name("static")
#: Seconds between keep-alive comments on an idle event stream (a dead viewer is noticed on the next).
KEEPALIVE_S = 10.0
_RUN_FOLDER = re.compile(r"\d{8}T\d{6}Z-[0-9a-f]{8}")
PAGE_CSP = "default-src 'self'; img-src 'self' data:; object-src 'none'; frame-ancestors 'none'; base-uri 'none'"
#: A report is shown as a document: its own inline styles and SVG, never a script.
REPORT_CSP = "default-src 'none'; style-src 'unsafe-inline'; img-src data:; frame-ancestors 'none'"
#: Over TLS a browser that once reached the panel never again tries it over plain HTTP (a year; no
#: includeSubDomains: the station's name says nothing about other hosts under it).
HSTS = b"max-age=31536000"


class Guard:
    """ASGI middleware: Host and token on every request, CSRF on POSTs, security headers on answers."""

    def __init__(self, app, access: Access):
        self.app, self.access = app, access

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        refuse = self._refusal(scope, headers)
        if refuse is not None:
            return await refuse(scope, receive, send)

        async def send_with_headers(msg):
            if msg["type"] == "http.response.start":
                have = {k.lower() for k, _ in msg.get("headers", [])}
                extra = [(b"x-content-type-options", b"nosniff"), (b"referrer-policy", b"no-referrer"),
                         (b"x-frame-options", b"DENY"), (b"cache-control", b"no-store")]
                if self.access.tls:
                    extra.append((b"strict-transport-security", HSTS))
                if b"content-security-policy" not in have:
                    extra.append((b"content-security-policy", PAGE_CSP.encode()))
                msg["headers"] = list(msg.get("headers", [])) + [h for h in extra if h[0] not in have]
            await send(msg)
        await self.app(scope, receive, send_with_headers)

    def _refusal(self, scope, headers) -> Response | None:
        a = self.access
        if not a.host_ok(headers.get("host", "")):
            return PlainTextResponse("421: this panel does not answer to that host name (panel.hostnames in "
                                     "the station config lists the names it answers)\n", 421)
        port = (scope.get("server") or ("", 0))[1]        # the port it listens on (its cookie's name)
        ok, from_query = a.token_ok(headers, scope.get("query_string", b"").decode("latin-1"), port)
        if not ok:
            return PlainTextResponse("401: this panel needs its access token (open the URL printed at start)\n",
                                     401, headers={"WWW-Authenticate": 'Bearer realm="compass-eol panel"'})
        if from_query:
            r = RedirectResponse(scope["path"], 303)
            r.headers["set-cookie"] = a.cookie_header(port)
            return r
        if scope["method"] == "POST":
            why = a.csrf_ok(headers, scope.get("scheme", "http"))
            if why:                     # "session": the page fetches /api/session again (a restarted panel)
                return JSONResponse({"error": why, **({"session": True} if why == STALE_CSRF else {})}, 403)
        elif scope["method"] not in ("GET", "HEAD"):
            return PlainTextResponse("method not allowed\n", 405)
        return None


def create_app(control: PanelControl, access: Access, lifespan=None) -> Starlette:
    """Every endpoint is a coroutine: Starlette would run a plain function in a worker thread, and the
    panel's state belongs to the event loop. The routes are the documented API (docs/api.md)."""
    def on_loop(fn):
        async def endpoint(request: Request) -> Response:
            out = fn(request)
            return await out if asyncio.iscoroutine(out) else out
        return endpoint

    def act(action):
        """A control action: the controlling screen's key from X-Control-Key, then the action."""
        return on_loop(lambda r: _act(r, lambda b: action(r.headers.get("x-control-key", ""), b)))

    def tech(action):
        """A technician's action: the session key from X-Technician-Key, and who asks (for the record)."""
        return on_loop(lambda r: _act(r, lambda b: action(r.headers.get("x-technician-key", ""), _caller(r))))

    c = control
    routes = [
        Route("/", on_loop(lambda r: _page(c))),
        # without the live points unless asked: a client polling this must not load the station's loop
        Route("/api/state", on_loop(lambda r: JSONResponse(_finite_doc(c.snapshot(
            live=r.query_params.get("live") == "1"))))),
        Route("/api/session", on_loop(lambda r: JSONResponse({"csrf": c.csrf}))),
        Route("/api/units", on_loop(lambda r: JSONResponse((c.counters or {}).get("history", [])))),
        Route("/api/events", on_loop(lambda r: _events(r, c))),
        Route("/api/control/claim", on_loop(lambda r: _act(r, lambda b: c.claim(
            _text(b, "operator", ""), _text(b, "screen", ""), _flag(b, "takeover")))), methods=["POST"]),
        Route("/api/control/renew", act(lambda k, b: c.renew(k)), methods=["POST"]),
        Route("/api/control/release", act(lambda k, b: c.release(k)), methods=["POST"]),
        Route("/api/arm", act(lambda k, b: c.arm(k, _units(b, c.slots), _opt(b, "operator"))), methods=["POST"]),
        Route("/api/start", act(lambda k, b: c.start(k, _held(_no_serials(b)))), methods=["POST"]),
        Route("/api/confirm", act(lambda k, b: c.confirm(k, _int(b, "step"), _number(b, "held_s"))),
              methods=["POST"]),
        Route("/api/cancel", act(lambda k, b: c.cancel(k)), methods=["POST"]),
        Route("/api/abort", act(lambda k, b: c.abort(k)), methods=["POST"]),
        Route("/api/next", act(lambda k, b: c.next_unit(k, _held(b))), methods=["POST"]),
        Route("/api/queue", act(lambda k, b: c.queue(k, _text(b, "serial"))), methods=["POST"]),
        Route("/api/recover", act(lambda k, b: c.recover(k, _number(b, "held_s"))), methods=["POST"]),
        Route("/api/shift/reset", act(lambda k, b: c.reset_shift(k)), methods=["POST"]),
        Route("/api/technician/sign-in", on_loop(lambda r: _act(r, lambda b: c.desk.sign_in(_text(b, "pin"),
                                                                                             _caller(r)))),
              methods=["POST"]),
        Route("/api/technician/sign-out", tech(c.desk.sign_out), methods=["POST"]),
        Route("/api/technician/reset-alarms", tech(c.desk.reset_alarms), methods=["POST"]),
        Route("/api/technician/check", tech(c.desk.check), methods=["POST"]),
        Route("/runs/{serial}/{run}/report.html", on_loop(lambda r: _report(r, c))),
        Route("/recipe/picture/{index:int}", on_loop(lambda r: _picture(r, c))),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ]
    return Guard(Starlette(routes=routes, lifespan=lifespan), access)


def _finite_doc(doc: dict) -> dict:
    return json.loads(dumps(doc))


def _page(control: PanelControl) -> Response:
    text = (STATIC / "index.html").read_text(encoding="utf-8")
    text = text.replace("{{csrf}}", html.escape(control.csrf, quote=True))
    return Response(text, media_type="text/html; charset=utf-8")


async def _events(request: Request, control: PanelControl) -> Response:
    return StreamingResponse(stream(control.hub, "state", control.snapshot, KEEPALIVE_S),
                             media_type="text/event-stream", headers={"X-Accel-Buffering": "no"})


#: The largest request body an action takes: a serial per slot and a few fields are well under 1 KiB.
MAX_BODY_BYTES = 64 * 1024


async def _body(request: Request):
    """The request's JSON, read no further than MAX_BODY_BYTES (a 150 MB body is refused at its first 64 KiB,
    never held in memory), or the refusing Response: 413 too large, 400 not JSON (nested too deep too)."""
    size, chunks = 0, []
    async for chunk in request.stream():
        size += len(chunk)
        if size > MAX_BODY_BYTES:
            return JSONResponse({"error": f"the body is over {MAX_BODY_BYTES // 1024} KiB"}, 413)
        chunks.append(chunk)
    try:
        return json.loads(b"".join(chunks))
    except (ValueError, RecursionError):        # RecursionError: {"a":{"a":... nested past Python's stack
        return JSONResponse({"error": "the body is not JSON"}, 400)


async def _act(request: Request, action) -> Response:
    body = await _body(request)
    if isinstance(body, Response):
        return body
    if not isinstance(body, dict):
        return JSONResponse({"error": "the body is not a JSON object"}, 400)
    try:
        out = action(body)
        if asyncio.iscoroutine(out):
            out = await out
    except SeatRefused as e:            # a refusal may say when to try again (a technician's sign-in)
        return JSONResponse({"error": str(e), **getattr(e, "doc", {})}, e.status, headers=getattr(e, "headers", None))
    return JSONResponse({"ok": True, **(out if isinstance(out, dict) else {})})


def _caller(request: Request) -> Caller:
    """Who asks, for the technician's record: the remote address and the screen's own name (X-Screen, one
    printable line of up to 40 characters; anything else is left out)."""
    screen = request.headers.get("x-screen", "").strip()
    return Caller(request.client.host if request.client else "unknown",
                  screen if len(screen) <= 40 and screen.isprintable() else "")


def _text(body: dict, key: str, default: str | None = None) -> str:
    """Text up to 1024 characters (a longer serial is refused whole by its own check, never cut)."""
    v = body.get(key, default)
    if not isinstance(v, str) or len(v) > 1024:
        raise Refused(400, f"{key}: expected text")
    return v


def _flag(body: dict, key: str) -> bool:
    v = body.get(key, False)
    if not isinstance(v, bool):
        raise Refused(400, f"{key}: expected true or false")
    return v


def _number(body: dict, key: str) -> float:
    v = body.get(key)
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
        raise Refused(400, f"{key}: expected a number")
    return float(v)


def _held(body: dict) -> float | None:
    """How long the page's key or button was held (None: not given, a line controller's call)."""
    return _number(body, "held_s") if "held_s" in body else None


def _no_serials(body: dict) -> dict:
    """The start takes no serial: it starts the armed units, so a stale request cannot start others."""
    if "units" in body or "serial" in body:
        raise Refused(400, "the serials go to /api/arm; /api/start starts the armed units and takes only held_s")
    return body


def _units(body: dict, slots: list[int]) -> dict[int, str | None]:
    """{"units": {"1": "SN1", "3": null}} (null: read from the unit; a slot left out is empty), or
    {"serial": "SN1"} for the first slot."""
    if "units" not in body:
        return {slots[0]: _text(body, "serial") if body.get("serial") is not None else None}
    units = body["units"]
    if not isinstance(units, dict):
        raise Refused(400, "units: expected an object of slot number to serial")
    out = {}
    for k, v in units.items():
        if not (isinstance(k, str) and k.isdigit() and len(k) <= 3) or not (v is None or isinstance(v, str)) or \
                (isinstance(v, str) and len(v) > 1024):
            raise Refused(400, f"units: {k!r}: expected a slot number and a serial (or null)")
        out[int(k)] = v
    return out


def _opt(body: dict, key: str) -> str | None:
    return _text(body, key) if key in body else None


def _int(body: dict, key: str) -> int:
    v = body.get(key)
    if not isinstance(v, int) or isinstance(v, bool):
        raise Refused(400, f"{key}: expected a whole number")
    return v


def _report(request: Request, control: PanelControl) -> Response:
    """A run's report from the data directory: the two path parts checked before they touch the disk."""
    serial, run = request.path_params["serial"], request.path_params["run"]
    try:
        if serial != UNIDENTIFIED:
            check_name(serial, "serial")
    except BadNameError:
        return PlainTextResponse("no such report\n", 404)
    if not _RUN_FOLDER.fullmatch(run):
        return PlainTextResponse("no such report\n", 404)
    base = control.cfg.data_dir.resolve()
    path = (base / serial / run / "report.html").resolve()
    if not path.is_relative_to(base) or not path.is_file():
        return PlainTextResponse("no such report\n", 404)
    return FileResponse(path, media_type="text/html; charset=utf-8",
                        headers={"content-security-policy": REPORT_CSP})


def _picture(request: Request, control: PanelControl) -> Response:
    i = request.path_params["index"]
    prompts = control.recipe.prompts
    if not 0 <= i < len(prompts) or not prompts[i].picture:
        return PlainTextResponse("no such picture\n", 404)
    p = Path(prompts[i].picture)
    return FileResponse(p, media_type=PICTURE_TYPES[p.suffix.lower()],
                        headers={"content-security-policy": "default-src 'none'; style-src 'unsafe-inline'"})
