"""The line dashboard's HTTP side: the page, the board as JSON and as server-sent events, a unit's
history and a run's report from the line database. Read only: GET and HEAD, nothing else (the panel's
Guard refuses any other method, and there is no route for one)."""

from __future__ import annotations

import html
import re

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse, PlainTextResponse, Response, StreamingResponse
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from compass_eol.stations.names import BadNameError, check_name
from compass_eol.stations.offloop import off_loop

from .access import Access
from .app import KEEPALIVE_S, REPORT_CSP, STATIC, Guard, _finite_doc
from .dashboard import LineBoard
from .events import stream

#: A run id as the stations write them (a uuid), or a unique prefix of one: letters, digits and '-'.
_RUN_ID = re.compile(r"[0-9A-Za-z][0-9A-Za-z-]{3,63}")
#: Wall seconds a report may take to draw (its plots) from the database.
REPORT_TIMEOUT_S = 60.0


def create_line_app(board: LineBoard, access: Access, lifespan=None) -> Starlette:
    async def page(request: Request) -> Response:
        text = (STATIC / "line.html").read_text(encoding="utf-8")
        return Response(text.replace("{{csrf}}", html.escape(access.csrf, quote=True)),
                        media_type="text/html; charset=utf-8")

    async def state(request: Request) -> Response:
        return JSONResponse(_finite_doc(board.board))

    def on_loop(fn):
        """A coroutine endpoint (Starlette would run a plain function, a lambda, in a worker thread)."""
        async def endpoint(request: Request) -> Response:
            return await fn(request, board)
        return endpoint

    routes = [
        Route("/", page),
        Route("/api/board", state),
        Route("/api/events", on_loop(_events)),
        Route("/api/unit/{serial}", on_loop(_unit)),
        Route("/report/{run_id}", on_loop(_report)),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ]
    return Guard(Starlette(routes=routes, lifespan=lifespan), access)


async def _events(request: Request, board: LineBoard) -> Response:
    return StreamingResponse(stream(board.hub, "board", lambda: board.board, KEEPALIVE_S),
                             media_type="text/event-stream", headers={"X-Accel-Buffering": "no"})


async def _unit(request: Request, board: LineBoard) -> Response:
    """A serial's runs on the line, oldest first (the serial checked before it reaches the database)."""
    serial = request.path_params["serial"]
    try:
        check_name(serial, "serial")
    except BadNameError as e:
        return JSONResponse({"error": str(e)}, 400)
    try:
        runs = await off_loop("reading a unit's history", REPORT_TIMEOUT_S, board.query,
                              lambda store: store.history(serial))
    except Exception as e:
        return JSONResponse({"error": f"the line database: {str(e).splitlines()[0]}"}, 503)
    if not runs:
        return JSONResponse({"error": f"no runs of serial {serial} on this line"}, 404)
    return JSONResponse({"serial": serial, "runs": runs})


async def _report(request: Request, board: LineBoard) -> Response:
    """A run's report drawn from its record in the line database (never from files on this machine)."""
    run_id = request.path_params["run_id"]
    if not _RUN_ID.fullmatch(run_id):
        return PlainTextResponse("no such run\n", 404)

    def fetch(store):
        doc = store.record(run_id)
        return (doc, store.history_dirs(doc["serial"])) if doc is not None else (None, [])

    def draw(doc, runs) -> str:             # off the board's connection: the plots take a while
        from compass_eol.results.report import html_report
        return html_report(doc, [{**h, "href": f"/report/{h['run_id']}"} for h in runs], from_files=False)
    try:
        doc, runs = await off_loop("reading a run", REPORT_TIMEOUT_S, board.query, fetch)
        text = await off_loop("drawing a report", REPORT_TIMEOUT_S, draw, doc, runs) if doc is not None else None
    except Exception as e:
        return PlainTextResponse(f"the line database: {str(e).splitlines()[0]}\n", 503)
    if text is None:
        return PlainTextResponse("no such run\n", 404)
    return Response(text, media_type="text/html; charset=utf-8", headers={"content-security-policy": REPORT_CSP})
