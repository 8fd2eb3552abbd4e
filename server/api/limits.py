"""Bounded work without the token (issue #28 item 2): per client address and in all, HTTP
requests in progress and long polls of ``/api/events``; beyond a cap the answer is 429
with ``Retry-After`` and nothing runs. (Read-only telemetry sockets have their caps in
:mod:`server.api.telemetry`, closed 1013.)

A request with the console's token is never counted (the operator is not a stranger), nor
is the e-stop, with or without it: ``POST /api/estop`` is never refused here. Pipelining
is bounded by uvicorn itself: a connection's next request is not read until the one in
progress is answered, so what a client has in progress is at most one per connection, and
this cap bounds it across its connections.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager

from starlette.types import ASGIApp, Receive, Scope, Send

from manway.server.api.errors import error_body
from manway.server.api.security import token_ok

NEVER_COUNTED = {"/api/estop"}
RETRY_AFTER_S = 1


class TooBusy(Exception):
    """A cap is reached: 429 with ``detail``."""

    def __init__(self, detail: str):
        super().__init__(detail)
        self.detail = detail


class Caps:
    """A per-key and a total count with their caps (single-threaded: the event loop)."""

    def __init__(self, what: str, per_client: int, total: int, setting: str):
        self.what, self.per_client, self.total, self.setting = what, per_client, total, setting
        self.by_client: Counter[str] = Counter()
        self.n = 0

    @contextmanager
    def hold(self, client: str) -> Iterator[None]:
        if self.by_client[client] >= self.per_client:
            raise TooBusy(f"{self.by_client[client]} {self.what} from {client} already in progress without the token "
                          f"(MANWAY_{self.setting}_PER_CLIENT={self.per_client}); retry later")
        if self.n >= self.total:
            raise TooBusy(f"{self.n} {self.what} already in progress without the token "
                          f"(MANWAY_{self.setting}_TOTAL={self.total}); retry later")
        self.by_client[client] += 1
        self.n += 1
        try:
            yield
        finally:
            self.n -= 1
            self.by_client[client] -= 1
            if self.by_client[client] <= 0:
                del self.by_client[client]


def has_token(scope: Scope, token: str) -> bool:
    for k, v in scope.get("headers", ()):
        if k == b"authorization":
            text = v.decode("latin-1")
            return text[:7].lower() == "bearer " and token_ok(token, text[7:].strip())
    return False


def client_of(scope: Scope) -> str:
    c = scope.get("client")
    return c[0] if c else "?"


async def too_busy(send: Send, detail: str) -> None:
    body = json.dumps(error_body(429, "rate_limited", detail)).encode()
    await send({"type": "http.response.start", "status": 429,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                            (b"retry-after", str(RETRY_AFTER_S).encode())]})
    await send({"type": "http.response.body", "body": body})


class ReadLimits:
    """ASGI middleware: HTTP requests without the token, in progress, per client and in all
    (``reads_per_client``, ``reads_total``); the e-stop and requests with the token pass."""

    def __init__(self, app: ASGIApp, caps: Caps, token: str):
        self.app, self.caps, self.token = app, caps, token

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["path"] in NEVER_COUNTED or has_token(scope, self.token):
            return await self.app(scope, receive, send)
        try:
            held = self.caps.hold(client_of(scope))
            held.__enter__()
        except TooBusy as e:
            return await too_busy(send, e.detail)
        try:
            await self.app(scope, receive, send)
        finally:
            held.__exit__(None, None, None)
