"""``manway serve``: run the console with uvicorn."""

from __future__ import annotations

import uvicorn

from server.app import create_app
from server.settings import Settings


def serve(host: str | None = None, port: int | None = None, viser_port: int | None = None) -> int:
    overrides = {k: v for k, v in (("host", host), ("port", port), ("viser_port", viser_port)) if v is not None}
    settings = Settings(**overrides)
    print(f"Manway console: http://{settings.host}:{settings.port}/", flush=True)
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info")
    return 0
