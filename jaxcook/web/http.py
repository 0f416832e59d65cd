"""HTTP at the edge: the security headers on every response, the cross-site guard, and the request helpers
every handler (the play server's and an extension's) uses: JSON errors, bearer tokens, the admin check, a
bounded body.

:class:`RequestGuard` refuses cross-site requests: a state-changing request (POST, PUT, PATCH, DELETE) or a
websocket whose ``Origin`` is not this site's (the Host it was sent to, or one of ``ServerConfig.public_origins``)
or, without an Origin, whose ``Sec-Fetch-Site`` says another site sent it (403); and a POST to ``/api/`` whose
body is not ``application/json`` (415: a page elsewhere can send ``text/plain`` without asking first, JSON it
cannot).
"""

from __future__ import annotations

import hmac
from collections.abc import Sequence

from starlette.datastructures import Headers
from starlette.requests import ClientDisconnect, Request
from starlette.responses import JSONResponse, Response
from starlette.websockets import WebSocketClose

from jaxcook.web.messages import MAX_BODY_BYTES
from jaxcook.web.server import log, origin_of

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


def error_response(message: str, status: int = 400) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status)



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
                return error_response(f"request body over {limit} bytes", 413)
    except ClientDisconnect:  # the client gave up: nothing to answer
        return Response(status_code=400)
    return body
