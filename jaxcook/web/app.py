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

Every response carries :data:`SECURITY_HEADERS` (errors of the middleware too: a foreign Host's 400, a 500).
:class:`RequestGuard` refuses cross-site requests: a state-changing request (POST, PUT, PATCH, DELETE) or a
websocket whose ``Origin`` is not this site's (the Host it was sent to, or one of ``ServerConfig.public_origins``)
or, without an Origin, whose ``Sec-Fetch-Site`` says another site sent it (403); and a POST to ``/api/`` whose
body is not ``application/json`` (415: a page elsewhere can send ``text/plain`` without asking first, JSON it
cannot). :func:`serve` runs an app with uvicorn so that a stopping server ends its games first (the final
"over" to every player, then close code 1012), before uvicorn closes the connections.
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
from starlette.datastructures import Headers
from starlette.middleware import Middleware
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import ClientDisconnect, Request
from starlette.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse, Response
from starlette.routing import BaseRoute, Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketClose

from jaxcook.web.export import ExportError, game_ids, replay_data, write_gif, write_jsonl
from jaxcook.web.games import GameConfigError
from jaxcook.web.messages import MAX_BODY_BYTES, MessageError, parse_play_request
from jaxcook.web.server import PlayError, PlayServer, ServerConfig, log, origin_of
from jaxcook.web.storage import open_readonly

STATIC = Path(__file__).resolve().parent / "static"
#: the Host headers a loopback-bound server accepts (DNS-rebinding pages get 400)
LOOPBACK_NAMES = ["127.0.0.1", "localhost", "::1", "[::1]"]
ADMIN_COOKIE = "jaxcook_admin"
#: the page loads only its own scripts, styles and websocket (no inline script, no third-party origin)
SECURITY_HEADERS = [
    (b"content-security-policy", b"default-src 'self'; img-src 'self' data: blob:; connect-src 'self'; "
                                 b"frame-ancestors 'none'; base-uri 'none'; form-action 'self'"),
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
    (b"x-frame-options", b"DENY"),
    (b"cache-control", b"no-store"),
]


#: methods that change something: refused when another site sends them
UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})


class SecurityHeaders:
    """Pure ASGI middleware adding :data:`SECURITY_HEADERS` to every HTTP response (the app puts it outside
    every other middleware, so the errors they answer with carry the headers too)."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                names = {k.lower() for k, _ in message.get("headers", [])}
                message["headers"] = list(message.get("headers", [])) + [
                    (k, v) for k, v in SECURITY_HEADERS if k not in names]
            await send(message)

        return await self.app(scope, receive, send_with_headers)


class RequestGuard:
    """Pure ASGI middleware refusing cross-site requests (see the module docstring). ``public_origins``: the
    origins the site is served under (behind a proxy the Host header alone may not say it)."""

    def __init__(self, app, public_origins: Sequence[str] = ()):
        self.app = app
        self.origins = {origin_of(o) for o in public_origins}
        self.public_hosts = {o[1] for o in self.origins}

    def foreign(self, headers: Headers) -> str | None:
        """Why a request came from another site, or None."""
        origin = headers.get("origin")
        if origin is not None:
            o = origin_of(origin)
            if o is not None and o in self.origins:
                return None
            host = headers.get("host", "")
            # a public name is reached by its public origins only (not over plain http, nor another port)
            if o is not None and host and o[1] not in self.public_hosts:
                mine = origin_of(f"{o[0]}://{host}")
                if mine is not None and mine == o:
                    return None
            return f"cross-site request refused: Origin {origin[:100]!r} is not this site"
        site = headers.get("sec-fetch-site")
        if site in ("cross-site", "same-site"):
            return f"cross-site request refused (Sec-Fetch-Site: {site})"
        return None

    async def __call__(self, scope, receive, send):
        kind = scope["type"]
        if kind == "websocket" or (kind == "http" and scope["method"] in UNSAFE_METHODS):
            headers = Headers(scope=scope)
            why = self.foreign(headers)
            if why is not None:
                log.warning("%s %s: %s", scope.get("method", "websocket"), scope.get("path"), why)
                if kind == "websocket":  # before the handshake completes: the client gets HTTP 403
                    return await WebSocketClose(code=1008, reason="cross-site")(scope, receive, send)
                return await error_response(why, 403)(scope, receive, send)
            if kind == "http" and scope["path"].startswith("/api/"):
                media = headers.get("content-type", "").split(";")[0].strip().lower()
                if media != "application/json":
                    return await error_response(f"expected a JSON body (Content-Type: application/json), got "
                                                f"{media[:60] or 'none'!r}", 415)(scope, receive, send)
        return await self.app(scope, receive, send)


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


def error_response(message: str, status: int = 400) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status)


_error = error_response


def bearer_token(request: Request) -> str | None:
    """The ``Authorization: Bearer <token>`` of a request, if any."""
    auth = request.headers.get("authorization", "")
    return auth[7:].strip() if auth.lower().startswith("bearer ") else None


def is_admin(request: Request, admin_token: str) -> bool:
    """Whether the request carries the admin token (the sign-in cookie, or as a bearer token)."""
    token = request.cookies.get(ADMIN_COOKIE) or bearer_token(request)
    return bool(token) and hmac.compare_digest(token.encode(), admin_token.encode())


async def read_body(request: Request, limit: int = MAX_BODY_BYTES) -> bytes | Response:
    """The request body, or an error response when it is over ``limit`` bytes (read no further) or the
    client went away."""
    body = b""
    try:
        async for chunk in request.stream():
            body += chunk
            if len(body) > limit:
                return _error(f"request body over {limit} bytes", 413)
    except ClientDisconnect:  # the client gave up: nothing to answer
        return Response(status_code=400)
    return body


def create_app(config: ServerConfig | PlayServer, routes: Sequence[BaseRoute] = (),
               allowed_hosts: Sequence[str] | None = None, blind: bool = False) -> Starlette:
    """The Starlette app of one :class:`PlayServer` (built from ``config`` if given a config).

    ``routes`` are added before the play server's own (a study mounts its pages here); ``allowed_hosts``
    restricts the Host header (the script passes the loopback names when it binds to loopback, which stops
    DNS-rebinding pages from reaching the API); the host names of ``config.public_origins`` are allowed
    besides. ``blind``: serve nothing that names a partner to anyone but the admin (no menu, no play page):
    a blinded study's server."""
    server = config if isinstance(config, PlayServer) else PlayServer(config)

    def admin(request: Request) -> bool:
        return is_admin(request, server.config.admin_token)

    def may_see(request: Request, gid: int) -> bool:
        if admin(request):
            return True
        session = server.session(bearer_token(request))
        return session is not None and session.may_replay and gid in session.games

    async def index(request: Request) -> Response:
        return FileResponse(STATIC / "index.html")

    async def replay_page(request: Request) -> Response:
        return FileResponse(STATIC / "replay.html")

    async def admin_page(request: Request) -> Response:
        token = request.query_params.get("token")
        if token is not None:
            if not hmac.compare_digest(token.encode(), server.config.admin_token.encode()):
                return HTMLResponse("<p>Wrong admin token.</p>", status_code=403)
            resp = RedirectResponse("/admin", status_code=303)
            resp.set_cookie(ADMIN_COOKIE, token, httponly=True, samesite="strict", path="/")
            return resp
        if not admin(request):
            return HTMLResponse("<p>Sign in with the one-time admin URL the server printed when it started.</p>",
                                status_code=403)
        return FileResponse(STATIC / "admin.html")

    async def menu(request: Request) -> Response:
        return JSONResponse(server.menu())

    async def favicon(request: Request) -> Response:
        return FileResponse(STATIC / "favicon.svg", media_type="image/svg+xml")

    async def palette(request: Request) -> Response:
        return JSONResponse(server.palette())

    async def play(request: Request) -> Response:
        body = await read_body(request)
        if isinstance(body, Response):
            return body
        try:
            req = parse_play_request(body)
            session, game = await server.play(req)
        except MessageError as e:
            return _error(str(e), 400)
        except PlayError as e:
            return _error(str(e), e.status)
        except GameConfigError as e:
            return _error(str(e), 400)
        return JSONResponse({"token": session.token, "game": game.id, "seat": session.seat,
                             "status": game.status})

    async def replay(request: Request) -> Response:
        gid = request.path_params["gid"]
        if not may_see(request, gid):
            return _error("not allowed: the admin, or a session that played this game", 403)
        try:
            return JSONResponse(await run_in_threadpool(replay_data, server.config.db, gid))
        except ExportError as e:
            return _error(str(e), 404)

    async def gif(request: Request) -> Response:
        gid = request.path_params["gid"]
        if not may_see(request, gid):
            return _error("not allowed: the admin, or a session that played this game", 403)
        fd, tmp = tempfile.mkstemp(suffix=".gif")
        os.close(fd)
        try:
            await run_in_threadpool(write_gif, server.config.db, gid, tmp, 32)
            data = Path(tmp).read_bytes()
        except ExportError as e:
            return _error(str(e), 404)
        finally:
            os.unlink(tmp)
        return Response(data, media_type="image/gif")

    async def admin_games(request: Request) -> Response:
        if not admin(request):
            return _error("admin only", 403)

        def rows():
            con = open_readonly(server.config.db)
            try:
                return [dict(r) for r in con.execute(
                    "SELECT id, layout, seat0, seat1, participant0, participant1, status, created, started, ended, "
                    "steps, score, end_reason FROM games ORDER BY id DESC LIMIT 1000")]
            finally:
                con.close()

        return JSONResponse({"games": await run_in_threadpool(rows)})

    async def admin_stats(request: Request) -> Response:
        if not admin(request):
            return _error("admin only", 403)
        if request.query_params.get("reset") == "1":
            server.reset_stats()
        return JSONResponse(server.stats())

    async def admin_jsonl(request: Request) -> Response:
        if not admin(request):
            return _error("admin only", 403)
        gid = request.path_params["gid"]
        if gid not in await run_in_threadpool(game_ids, server.config.db, None, 0):
            return _error(f"no game {gid}", 404)
        fd, tmp = tempfile.mkstemp(suffix=".jsonl")
        os.close(fd)
        try:
            await run_in_threadpool(write_jsonl, server.config.db, tmp, [gid])
            data = Path(tmp).read_bytes()
        finally:
            os.unlink(tmp)
        return Response(data, media_type="application/x-ndjson")

    async def websocket(ws: WebSocket) -> None:
        await server.handle_websocket(ws)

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
    page_routes = [] if blind else [Route("/", index), Route("/api/menu", menu)]
    app = _App(
        routes=list(routes) + page_routes + [
            Route("/replay", replay_page), Route("/admin", admin_page), Route("/favicon.ico", favicon),
            Route("/api/palette", palette), Route("/api/play", play, methods=["POST"]),
            Route("/api/games/{gid:int}/replay", replay), Route("/api/games/{gid:int}/gif", gif),
            Route("/api/admin/games", admin_games), Route("/api/admin/stats", admin_stats),
            Route("/api/admin/games/{gid:int}/jsonl", admin_jsonl),
            WebSocketRoute("/ws", websocket),
            Mount("/static", StaticFiles(directory=STATIC), name="static"),
        ],
        middleware=middleware, lifespan=lifespan)
    app.state.server = server
    return app
