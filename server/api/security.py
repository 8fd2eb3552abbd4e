"""Who may do what: a bearer token on every command route, open reads on loopback only,
a request-size limit, and the WebSocket Origin check.

Tokens are compared in constant time (``secrets.compare_digest``). With
``open_reads="loopback"`` (the default) read-only routes answer loopback clients without a
token and need it from anywhere else.
"""

from __future__ import annotations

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


def ws_token(ws: WebSocket) -> str | None:
    auth = ws.headers.get("authorization", "")
    if auth.lower().startswith("bearer "):
        return auth[7:].strip()
    return ws.query_params.get("token")


def origin_ok(settings, origin: str | None) -> bool:
    """Non-browser clients send no Origin; a browser's must be one the settings allow."""
    return origin is None or origin in settings.allowed_ws_origins()


class BodyLimit:
    """ASGI middleware: a request body over ``max_bytes`` gets 413 (declared or streamed)."""

    def __init__(self, app: ASGIApp, max_bytes: int):
        self.app, self.max_bytes = app, max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        declared = headers.get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.max_bytes:
            return await _too_large(send, self.max_bytes)
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > self.max_bytes:  # streamed past the limit: FastAPI answers this one
                    raise HTTPException(413, f"request body larger than {self.max_bytes} bytes")
            return msg

        await self.app(scope, limited, send)


async def _too_large(send: Send, max_bytes: int) -> None:
    import json

    from server.api.errors import error_body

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
