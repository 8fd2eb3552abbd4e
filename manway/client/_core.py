"""What the sync and the async client share: one call built from its route, one answer read."""

from __future__ import annotations

import uuid
from dataclasses import dataclass, field
from typing import Any

import httpx
from pydantic import BaseModel

from manway.client.errors import error_for
from manway.client.routes import ROUTES, Route

DEFAULT_URL = "http://127.0.0.1:8000"
# a phase started with wait=true answers when it ends: minutes of simulated work
DEFAULT_TIMEOUT = httpx.Timeout(30.0, read=660.0)


@dataclass(frozen=True)
class Call:
    """One request: its route, the body, the query and path parameters, the key."""

    route: Route
    body: BaseModel | None = None
    query: dict[str, Any] = field(default_factory=dict)
    path: dict[str, Any] = field(default_factory=dict)
    key: str | None = None

    def request(self) -> dict[str, Any]:
        """httpx's ``request()`` arguments. The body carries only what differs from its
        model's defaults (the server's own, as declared in its schema)."""
        r = self.route
        headers = {}
        if r.key == "required" or (r.key == "optional" and self.key):
            headers["Idempotency-Key"] = self.key or f"manway-client-{uuid.uuid4()}"
        kw: dict[str, Any] = {"method": r.method, "url": r.path.format(**self.path), "headers": headers}
        query = {k: v for k, v in self.query.items() if v is not None}
        if query:
            kw["params"] = {k: (str(v).lower() if isinstance(v, bool) else v) for k, v in query.items()}
        if self.body is not None:
            kw["json"] = self.body.model_dump(mode="json", exclude_defaults=True)
        return kw


def call(name: str, body: BaseModel | None = None, *, key: str | None = None, path: dict | None = None,
         **query: Any) -> Call:
    return Call(ROUTES[name], body, query, path or {}, key)


def read(route: Route, response: httpx.Response) -> Any:
    """The answer as its typed record (bytes for an image), or the typed error raised."""
    if response.status_code >= 400:
        raise error_for(response)
    if route.adapter is None:
        return response.content
    return route.adapter.validate_json(response.content)


def headers(token: str | None, station: str | None = None) -> dict[str, str]:
    """The token, and who this client is: a script, and its station's name when given."""
    out = {"X-Manway-Client": "script"}
    if token:
        out["Authorization"] = f"Bearer {token}"
    if station:
        out["X-Manway-Station"] = station
    return out
