"""The ASGI app: one factory, so tests build it in-process with a temporary database.

    app = create_app(ServerConfig(db=tmp / "games.sqlite", admin_token=secrets.token_urlsafe(24),
                                  partners=(load_partner("scripted"),)))
    uvicorn.run(app, host="127.0.0.1", port=8000)        # what eval/play_server.py does

Routes. The page: ``/`` (play), ``/replay?game=N`` (replay view), ``/admin`` (games list; sign in once with the
``/admin?token=...`` URL the server prints, which sets an HttpOnly cookie), ``/static/*`` (every asset ships in
the package: no CDN, no build step), ``/favicon.ico``. JSON: ``GET /api/menu`` (partners and layouts by name;
not on a blinded server, e.g. a study's), ``GET /api/palette`` (the colours of :mod:`jaxcook.env.render`, so
page and GIFs match), ``POST /api/play`` (start a game from the menu, returns a session token), ``GET
/api/games/N/replay`` and ``/gif`` (the admin, or a session that played game N, via ``Authorization: Bearer
<token>``), ``GET /api/admin/games`` ``/stats`` ``/games/N/jsonl`` (admin). The websocket ``/ws``: a hello
with the session token, then keys (:mod:`jaxcook.web.messages`). The tick loops run in the app's lifespan.

Every response carries :data:`~jaxcook.web.http.SECURITY_HEADERS` (errors of the middleware too: a foreign
Host's 400, a 500) and cross-site requests are refused (:class:`~jaxcook.web.http.RequestGuard`). The handlers
are module-level functions that find their server as ``request.app.state.server``; an
:class:`~jaxcook.web.extension.Extension` (a study) adds its own routes, tables and hooks. :func:`serve` runs an
app with uvicorn so that a stopping server ends its games first (the final "over" to every player, then close
code 1012), before uvicorn closes the connections.
"""

from __future__ import annotations

import contextlib
import hmac
import ipaddress
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import uvicorn
from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.middleware import Middleware
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import Request
from starlette.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse, Response
from starlette.routing import BaseRoute, Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket

from jaxcook.web.export import ExportError, game_ids, replay_data, write_gif, write_jsonl
from jaxcook.web.extension import Extension
from jaxcook.web.games import GameConfigError
from jaxcook.web.http import (
    ADMIN_COOKIE,
    RequestGuard,
    SecurityHeaders,
    bearer_token,
    error_response,
    is_admin,
    read_body,
)
from jaxcook.web.messages import MessageError, parse_play_request
from jaxcook.web.server import PlayError, PlayServer, ServerConfig, log, origin_of
from jaxcook.web.storage import open_readonly

STATIC = Path(__file__).resolve().parent / "static"
#: the Host headers a loopback-bound server accepts (DNS-rebinding pages get 400)
LOOPBACK_NAMES = ["127.0.0.1", "localhost", "::1", "[::1]"]


class _App(Starlette):
    """Starlette with :class:`SecurityHeaders` outside everything, its own error middleware included."""

    def build_middleware_stack(self):
        return SecurityHeaders(super().build_middleware_stack())


class GracefulServer(uvicorn.Server):
    """uvicorn's server, but on shutdown the play server ends its games first: each player is sent the game's
    final "over" and then closed with 1012 (uvicorn would otherwise close every websocket with 1012 before
    the app hears that it stops, and nobody would be told that their game ended)."""

    async def shutdown(self, sockets=None):
        play = getattr(getattr(self.config.app, "state", None), "server", None)
        if isinstance(play, PlayServer) and play.started:
            try:
                await play.end_games()
            except Exception:
                log.exception("ending the games at shutdown failed")
        await super().shutdown(sockets)


def serve(app, **config) -> None:
    """``uvicorn.run(app, **config)`` with :class:`GracefulServer` (what the scripts run)."""
    GracefulServer(uvicorn.Config(app, **config)).run()


def is_loopback(host: str) -> bool:
    """Whether binding ``host`` keeps the server to this machine."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


# ------------------------------------------------------------------------------------------- handlers

def _server(request: Request) -> PlayServer:
    return request.app.state.server


def _admin(request: Request) -> bool:
    return is_admin(request, _server(request).config.admin_token)


def _may_see(request: Request, gid: int) -> bool:
    """The admin, or a session that played game ``gid`` and may watch its replays."""
    if _admin(request):
        return True
    session = _server(request).session(bearer_token(request))
    return session is not None and session.may_replay and gid in session.games


async def index(request: Request) -> Response:
    return FileResponse(STATIC / "index.html")


async def replay_page(request: Request) -> Response:
    return FileResponse(STATIC / "replay.html")


async def admin_page(request: Request) -> Response:
    """The games list; ``?token=`` signs in once (an HttpOnly cookie) and redirects."""
    token = request.query_params.get("token")
    if token is not None:
        if not hmac.compare_digest(token.encode(), _server(request).config.admin_token.encode()):
            return HTMLResponse("<p>Wrong admin token.</p>", status_code=403)
        resp = RedirectResponse("/admin", status_code=303)
        resp.set_cookie(ADMIN_COOKIE, token, httponly=True, samesite="strict", path="/")
        return resp
    if not _admin(request):
        return HTMLResponse("<p>Sign in with the one-time admin URL the server printed when it started.</p>",
                            status_code=403)
    return FileResponse(STATIC / "admin.html")


async def menu(request: Request) -> Response:
    return JSONResponse(_server(request).menu())


async def favicon(request: Request) -> Response:
    return FileResponse(STATIC / "favicon.svg", media_type="image/svg+xml")


async def palette(request: Request) -> Response:
    return JSONResponse(_server(request).palette())


async def play(request: Request) -> Response:
    """``POST /api/play``: start a game from the menu; the session token, the game and the seat."""
    body = await read_body(request)
    if isinstance(body, Response):
        return body
    try:
        req = parse_play_request(body)
        session, game = await _server(request).play(req)
    except (MessageError, GameConfigError) as e:
        return error_response(str(e), 400)
    except PlayError as e:
        return error_response(str(e), e.status)
    return JSONResponse({"token": session.token, "game": game.id, "seat": session.seat, "status": game.status})


async def replay(request: Request) -> Response:
    gid = request.path_params["gid"]
    if not _may_see(request, gid):
        return error_response("not allowed: the admin, or a session that played this game", 403)
    try:
        return JSONResponse(await run_in_threadpool(replay_data, _server(request).config.db, gid))
    except ExportError as e:
        return error_response(str(e), 404)


async def _file_of(write, suffix: str) -> bytes:
    """What ``write(path)`` writes to a temporary file (run off the event loop), the file removed."""
    fd, tmp = tempfile.mkstemp(suffix=suffix)
    os.close(fd)
    try:
        await run_in_threadpool(write, tmp)
        return Path(tmp).read_bytes()
    finally:
        os.unlink(tmp)


async def gif(request: Request) -> Response:
    gid = request.path_params["gid"]
    if not _may_see(request, gid):
        return error_response("not allowed: the admin, or a session that played this game", 403)
    db = _server(request).config.db
    try:
        data = await _file_of(lambda tmp: write_gif(db, gid, tmp, 32), ".gif")
    except ExportError as e:
        return error_response(str(e), 404)
    return Response(data, media_type="image/gif")


def _games_table(db: Path) -> list[dict]:
    con = open_readonly(db)
    try:
        return [dict(r) for r in con.execute(
            "SELECT id, layout, seat0, seat1, participant0, participant1, status, created, started, ended, "
            "steps, score, end_reason FROM games ORDER BY id DESC LIMIT 1000")]
    finally:
        con.close()


async def admin_games(request: Request) -> Response:
    if not _admin(request):
        return error_response("admin only", 403)
    return JSONResponse({"games": await run_in_threadpool(_games_table, _server(request).config.db)})


async def admin_stats(request: Request) -> Response:
    if not _admin(request):
        return error_response("admin only", 403)
    server = _server(request)
    if request.query_params.get("reset") == "1":
        server.reset_stats()
    return JSONResponse(server.stats())


async def admin_jsonl(request: Request) -> Response:
    if not _admin(request):
        return error_response("admin only", 403)
    gid, db = request.path_params["gid"], _server(request).config.db
    if gid not in await run_in_threadpool(game_ids, db, None, 0):
        return error_response(f"no game {gid}", 404)
    data = await _file_of(lambda tmp: write_jsonl(db, tmp, [gid]), ".jsonl")
    return Response(data, media_type="application/x-ndjson")


async def websocket(ws: WebSocket) -> None:
    await ws.app.state.server.handle_websocket(ws)


#: the play page's routes (left out on a blinded server: they name the partners)
PAGE_ROUTES = (Route("/", index), Route("/api/menu", menu))
#: every server's routes
ROUTES = (
    Route("/replay", replay_page), Route("/admin", admin_page), Route("/favicon.ico", favicon),
    Route("/api/palette", palette), Route("/api/play", play, methods=["POST"]),
    Route("/api/games/{gid:int}/replay", replay), Route("/api/games/{gid:int}/gif", gif),
    Route("/api/admin/games", admin_games), Route("/api/admin/stats", admin_stats),
    Route("/api/admin/games/{gid:int}/jsonl", admin_jsonl),
    WebSocketRoute("/ws", websocket),
    Mount("/static", StaticFiles(directory=STATIC), name="static"),
)


def create_app(config: ServerConfig | PlayServer, routes: Sequence[BaseRoute] = (),
               allowed_hosts: Sequence[str] | None = None, blind: bool = False,
               extensions: Sequence[Extension] = ()) -> Starlette:
    """The Starlette app of one :class:`PlayServer` (built from ``config`` if given a config).

    ``extensions`` (:class:`~jaxcook.web.extension.Extension`, a study) and ``routes`` are mounted before the
    play server's own routes, the extensions' hooks and tables registered on the server; ``allowed_hosts``
    restricts the Host header (the script passes the loopback names when it binds to loopback, which stops
    DNS-rebinding pages from reaching the API); the host names of ``config.public_origins`` are allowed
    besides. ``blind``: serve nothing that names a partner to anyone but the admin (no menu, no play page):
    a blinded study's server."""
    server = config if isinstance(config, PlayServer) else PlayServer(config)
    extra = list(routes)
    kept = {}
    for ext in extensions:
        server.extend(ext)
        extra += list(ext.routes())
        if ext.name is not None:
            kept[ext.name] = ext

    @contextlib.asynccontextmanager
    async def lifespan(app):
        await server.start()
        try:
            yield
        finally:
            await server.stop()

    public = server.config.public_origins
    hosts = list(allowed_hosts or []) + [origin_of(o)[1] for o in public]
    middleware = [Middleware(RequestGuard, public_origins=public)]
    if hosts:
        middleware.insert(0, Middleware(TrustedHostMiddleware, allowed_hosts=list(dict.fromkeys(hosts))))
    app = _App(routes=extra + ([] if blind else list(PAGE_ROUTES)) + list(ROUTES), middleware=middleware,
               lifespan=lifespan)
    app.state.server = server
    app.state.extensions = kept
    return app
