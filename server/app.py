"""The FastAPI application: a lifespan that builds the console (twin, loop, log, machine),
thin routers, one error handler, and the security middleware."""

from __future__ import annotations

import secrets
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from server import errors, routes, routes_view  # noqa: F401  (routes_view adds the view reads)
from server.components import load_components
from server.console import Console
from server.security import BodyLimit, Timing
from server.settings import Settings
from server.telemetry import Broadcaster, command_ws, telemetry_ws

STATIC = Path(__file__).resolve().parents[1] / "static"


def create_app(settings: Settings | None = None, handlers=None) -> FastAPI:
    """The console app. ``handlers`` replaces the phase table (``server.phases.HANDLERS``)."""
    settings = settings or Settings()
    token = settings.token or secrets.token_urlsafe(24)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        console = Console(settings, load_components(settings.perception_method), handlers)
        console.start()
        app.state.console = console
        app.state.broadcaster = Broadcaster(console, settings.telemetry_hz)
        app.state.broadcaster.start()
        app.state.viewer = None
        if settings.viewer:
            from server.viewer import TwinViewer
            from server.viewer_feed import ViewerFeed

            app.state.viewer = TwinViewer(console.sim, host=settings.host, port=settings.viser_port)
            app.state.viewer.start()
            app.state.viewer_feed = ViewerFeed(app.state.viewer, console)
            app.state.viewer_feed.start()
        try:
            yield
        finally:
            if app.state.viewer is not None:
                app.state.viewer_feed.stop()
                app.state.viewer.stop()
            await app.state.broadcaster.stop()
            console.close()

    app = FastAPI(title="Manway operator console", version="0.1.0", lifespan=lifespan,
                  description="REST and WebSocket API of the Manway digital-twin console. Command routes need "
                              "`Authorization: Bearer <token>`; motion commands take an `Idempotency-Key`. "
                              "Errors: 422 invalid or unsafe command, 409 not allowed in this state, "
                              "404 no such record, 503 component not installed, 401 no token, 413 body too large.")
    app.state.settings = settings
    app.state.token = token
    errors.install(app)
    app.include_router(routes.health)
    app.include_router(routes.read)
    app.include_router(routes.command)
    app.add_api_websocket_route("/ws/telemetry", telemetry_ws)
    app.add_api_websocket_route("/ws/command", command_ws)

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html")

    app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["GET", "POST"],
                       allow_headers=["Authorization", "Content-Type", "Idempotency-Key"])
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(Timing, sink=lambda: app.state.console.rest_latency_ms)
    return app
