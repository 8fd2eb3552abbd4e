"""Who may do what: a bearer token on every command route, open reads on loopback only,
a request-size limit, the WebSocket Origin check, and the Host check (every port, HTTP
and WebSocket alike: a name the console is not known by is refused, so a page that
rebinds its DNS name to this machine reaches nothing).

Tokens are compared in constant time (``secrets.compare_digest``). With
``open_reads="loopback"`` (the default) read-only routes answer loopback clients without a
token and need it from anywhere else.
"""

from __future__ import annotations

import asyncio
import ipaddress
import json
import secrets
import time
from typing import Annotated

from fastapi import Depends, HTTPException, Request, WebSocket
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.types import ASGIApp, Message, Receive, Scope, Send

LOOPBACK = {"127.0.0.1", "::1", "localhost"}
_bearer = HTTPBearer(auto_error=False, description="the console's token (printed at start, or MANWAY_TOKEN)")


def token_ok(expected: str, given: str | None) -> bool:
    return given is not None and secrets.compare_digest(given.encode(), expected.encode())


async def require_token(request: Request,
                  cred: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]) -> None:
    """Dependency of every command route: 401 unless ``Authorization: Bearer <token>``.
    (``async``: it runs on the event loop, so an e-stop never queues for the thread pool.)"""
    if cred is None or not token_ok(request.app.state.token, cred.credentials):
        raise HTTPException(401, "a valid bearer token is required for commands",
                            headers={"WWW-Authenticate": "Bearer"})


def reads_open(settings, client_host: str | None) -> bool:
    if settings.open_reads == "all":
        return True
    return settings.open_reads == "loopback" and client_host in LOOPBACK


async def require_read(request: Request,
                 cred: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]) -> None:
    """Dependency of read-only routes: open to loopback clients (by settings), else the token."""
    host = request.client.host if request.client else None
    if reads_open(request.app.state.settings, host):
        return
    if cred is None or not token_ok(request.app.state.token, cred.credentials):
        raise HTTPException(401, "reads from outside loopback need the bearer token",
                            headers={"WWW-Authenticate": "Bearer"})


def document_access(app, settings, routers) -> None:
    """Make the OpenAPI schema say what :func:`require_read` does: a read takes the token
    but, with ``open_reads`` "loopback" or "all", may also go without it (``security: [{},
    {HTTPBearer}]``); commands always need it. Without this every read was declared
    bearer-only, which a fuzzer rightly reports as a read that ignores its auth."""
    from fastapi.openapi.utils import get_openapi
    from fastapi.routing import APIRoute

    reads = {(r.path_format, m.lower()) for router in routers for r in router.routes if isinstance(r, APIRoute)
             if any(d.dependency is require_read for d in [*router.dependencies, *r.dependencies]) for m in r.methods}

    def openapi() -> dict:
        if app.openapi_schema is None:
            schema = get_openapi(title=app.title, version=app.version, description=app.description,
                                 routes=app.routes)
            if settings.open_reads != "none":
                for path, ops in schema.get("paths", {}).items():
                    for method, op in ops.items():
                        if (path, method) in reads and "security" in op:
                            op["security"] = [{}, *op["security"]]
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi


def ws_token(ws: WebSocket) -> str | None:
    auth = ws.headers.get("authorization", "")
    if auth.lower().startswith("bearer "):
        return auth[7:].strip()
    return ws.query_params.get("token")


def origin_ok(settings, origin: str | None, host: str | None = None) -> bool:
    """Non-browser clients send no Origin; a browser's must be the console's own (the scheme
    and the ``Host`` header the request came with, so a remapped or proxied port works) or
    one the settings allow. ``Host`` itself is checked against the console's names first
    (:class:`HostCheck`), so a rebound name cannot make a foreign page same-origin."""
    if origin is None or origin in settings.allowed_ws_origins():
        return True
    return bool(host) and origin.lower() in (f"http://{host}".lower(), f"https://{host}".lower())


def host_ok(names: set[str], host_header: str | None) -> bool:
    """``host_header`` (``name[:port]``) is an IP address or one of ``names``."""
    if not host_header:
        return False
    host = host_header.strip()
    if host.startswith("["):  # [v6]:port
        name = host[1:host.find("]")] if "]" in host else host
    else:
        name = host.rsplit(":", 1)[0] if host.count(":") == 1 else host
    try:
        ipaddress.ip_address(name)
        return True  # a literal address cannot be rebound to another name
    except ValueError:
        return name.lower().rstrip(".") in names


class HostCheck:
    """ASGI middleware: a request or WebSocket whose Host header is not one of the console's
    names gets 400 (HTTP) or a refused handshake (403), before anything else sees it; so
    does one with no Host or several (a foreign name first and the console's after it must
    not pass on whichever one a later reader happens to take)."""

    def __init__(self, app: ASGIApp, names: set[str]):
        self.app, self.names = app, names

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        hosts = [v for k, v in scope.get("headers") or [] if k.lower() == b"host"]
        if len(hosts) == 1 and host_ok(self.names, hosts[0].decode("latin-1")):
            return await self.app(scope, receive, send)
        if scope["type"] == "websocket":
            await receive()  # websocket.connect
            return await send({"type": "websocket.close", "code": 1008})
        from manway.server.api.errors import error_body

        detail = ("unknown Host: this console answers to its own names only (MANWAY_ALLOWED_HOSTS)"
                  if len(hosts) <= 1 else f"exactly one Host header expected, got {len(hosts)}")
        body = json.dumps(error_body(400, "bad_host", detail)).encode()
        await send({"type": "http.response.start", "status": 400,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})


class SecurityHeaders:
    """ASGI middleware: pages may be framed by the console's own pages only, content types
    are not sniffed, and no Referer leaves (the page's URL may carry the token); the API
    docs may load nothing from another origin."""

    HEADERS = [(b"x-frame-options", b"SAMEORIGIN"), (b"content-security-policy", b"frame-ancestors 'self'"),
               (b"x-content-type-options", b"nosniff"), (b"referrer-policy", b"no-referrer")]

    # the API docs load nothing from elsewhere (an air-gapped plant network): their assets are
    # the console's own (fastapi-offline); Redoc's footer logo from its CDN is not even asked for
    DOCS = ("/docs", "/redoc")
    DOCS_HEADERS = [*HEADERS[:1], (b"content-security-policy", b"default-src 'self' 'unsafe-inline' data: blob:; "
                                                               b"frame-ancestors 'self'"), *HEADERS[2:]]

    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)

        headers = self.DOCS_HEADERS if scope["path"] in self.DOCS else self.HEADERS

        async def with_headers(msg: Message) -> None:
            if msg["type"] == "http.response.start":
                msg = {**msg, "headers": [*msg.get("headers", []), *headers]}
            await send(msg)

        await self.app(scope, receive, with_headers)


class BodyLimit:
    """ASGI middleware: a request body over ``max_bytes`` gets 413 (declared or streamed),
    and one that has not arrived within ``timeout_s`` of the last part 408."""

    def __init__(self, app: ASGIApp, max_bytes: int, timeout_s: float = 10.0):
        self.app, self.max_bytes, self.timeout_s = app, max_bytes, timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        declared = headers.get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.max_bytes:
            return await _too_large(send, self.max_bytes)
        seen, complete = 0, False

        async def limited() -> Message:
            nonlocal seen, complete
            if complete:
                return await receive()
            try:
                msg = await asyncio.wait_for(receive(), self.timeout_s)
            except TimeoutError:
                raise HTTPException(408, f"the request body did not arrive within {self.timeout_s:g} s") from None
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                complete = not msg.get("more_body", False)
                if seen > self.max_bytes:  # streamed past the limit: FastAPI answers this one
                    raise HTTPException(413, f"request body larger than {self.max_bytes} bytes")
            else:
                complete = True
            return msg

        await self.app(scope, limited, send)


async def _too_large(send: Send, max_bytes: int) -> None:
    import json

    from manway.server.api.errors import error_body

    body = json.dumps(error_body(413, "too_large", f"request body larger than {max_bytes} bytes")).encode()
    await send({"type": "http.response.start", "status": 413,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})


class Timing:
    """ASGI middleware: wall time of every /api request into ``sink`` [ms]."""

    def __init__(self, app: ASGIApp, sink):
        self.app, self.sink = app, sink

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        t0 = time.perf_counter()
        scope.setdefault("state", {})["t_received"] = t0
        if scope["type"] != "http" or not scope["path"].startswith("/api/"):
            return await self.app(scope, receive, send)
        try:
            await self.app(scope, receive, send)
        finally:
            self.sink().append((time.perf_counter() - t0) * 1000.0)
