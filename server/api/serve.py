"""``manway serve``: run the console with uvicorn."""

from __future__ import annotations

import sys

import uvicorn

from server.api.main import create_app
from server.settings import Settings


def uvicorn_config(app, settings: Settings, log_level: str = "info") -> uvicorn.Config:
    """The server's limits: WebSocket frames up to 1 MiB (larger: close 1009), 32 queued
    messages per socket, at most 200 concurrent connections and requests."""
    return uvicorn.Config(app, host=settings.host, port=settings.port, log_level=log_level,
                          ws_max_size=1 << 20, ws_max_queue=32, limit_concurrency=200)


def serve(host: str | None = None, port: int | None = None, viser_port: int | None = None) -> int:
    overrides = {k: v for k, v in (("host", host), ("port", port), ("viser_port", viser_port)) if v is not None}
    settings = Settings(**overrides)
    sys.setswitchinterval(0.001)  # hand the GIL over faster: an e-stop never waits 5 ms for it
    app = create_app(settings)
    generated = "" if settings.token else " (generated; set MANWAY_TOKEN to fix it)"
    print(f"Manway console: http://{settings.host}:{settings.port}/", flush=True)
    print(f"Command token{generated}: {app.state.token}", flush=True)
    uvicorn.Server(uvicorn_config(app, settings)).run()
    return 0
