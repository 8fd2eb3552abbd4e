"""The FastAPI application: a lifespan that builds the console (twin, loop, log, machine),
one router per resource (:mod:`server.api.routes`), one error handler, and the security
middleware."""

from __future__ import annotations

import asyncio
import secrets
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline

from manway.server.api import errors, viewer_proxy
from manway.server.api.command_ws import command_ws
from manway.server.api.event_wait import EventSignal
from manway.server.api.idempotency import Idempotency
from manway.server.api.limits import Caps, ReadLimits
from manway.server.api.routes import ROUTERS
from manway.server.api.security import BodyLimit, HostCheck, SecurityHeaders, Timing, document_access
from manway.server.api.telemetry import Broadcaster, telemetry_ws
from manway.server.settings import Settings
from manway.server.task.components import load_components
from manway.server.task.console import Console
from manway.server.view.camera import CameraImages
from manway.server.view.overview import OverviewImages
from manway.static import STATIC_DIR

STATIC = STATIC_DIR  # the page, found through its package (installed or in a checkout)


def create_app(settings: Settings | None = None, handlers=None) -> FastAPI:
    """The console app. ``handlers`` replaces the phase table (``server.task.phases.HANDLERS``)."""
    settings = settings or Settings()
    token = settings.token or secrets.token_urlsafe(24)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        comps = load_components(settings.perception_method, settings.site, settings.site_manway)
        console = Console(settings, comps, handlers)
        console.start()
        app.state.console = console
        line_port = settings.stop_line_port()
        if line_port is not None:  # the stop on its own path (server/stopline)
            from manway.server.stopline.supervisor import StopLine

            line = StopLine(settings.host, line_port, token, console.on_line_stop,
                            hosts=sorted(settings.allowed_host_names()),
                            origins=sorted(settings.allowed_ws_origins()), console_port=settings.port,
                            on_event=console.push_event)
            try:
                line.start()
            except RuntimeError:
                line.close()
                console.close()
                raise
            console.attach_stop_line(line)
        app.state.idempotency = Idempotency(console.log)
        app.state.idempotency.context = lambda body: errors.with_context(body, console)
        app.state.event_signal = EventSignal(asyncio.get_running_loop())
        console.listeners.append(app.state.event_signal.notify)
        app.state.camera = CameraImages(console.sim)
        app.state.overview = OverviewImages(console.sim)
        app.state.broadcaster = Broadcaster(console, settings.telemetry_hz)
        app.state.broadcaster.start()
        app.state.viewer = None
        app.state.viewer_relays = set()
        if settings.viewer:
            from manway.server.view.feed import ViewerFeed
            from manway.server.view.viewer import TwinViewer

            app.state.viewer = TwinViewer(console.sim, port=settings.viser_port)  # loopback, proxied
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
            app.state.overview.close()
            console.close()
            if console.stop_line is not None:
                console.stop_line.close()

    from manway.server.api.schemas import ErrorOut

    # /docs and /redoc with their assets served from the package (fastapi-offline), not a CDN:
    # they work on an air-gapped plant network
    app = FastAPIOffline(title="Manway operator console", version="0.1.0", lifespan=lifespan,
                  generate_unique_id_function=lambda route: route.name,  # operationId: the route's function
                  # any route: a Host the console is not known by, or a body that is not JSON text
                  responses={400: {"model": ErrorOut, "description": "unknown Host, or a body that is not text"}},
                  description="REST and WebSocket API of the Manway digital-twin console. Command routes (POST) "
                              "need `Authorization: Bearer <token>`; reads are open on loopback. Moves of the arm "
                              "and the base, the policy and navigation need an `Idempotency-Key`; starting phases "
                              "and the gripper take one optionally. Every error answers `ErrorOut` "
                              "`{status, error, detail, errors}`: 422 invalid or unsafe command (validation: "
                              "`errors` per field), 409 not allowed in this state (nothing changed), 404 no such "
                              "record, 503 component not installed, 401 no token, 413 body too large, 400 "
                              "unknown Host or a body that is not text. Poses say their frame (world or "
                              "compartment); units are in every field's name or "
                              "description.")
    app.state.settings = settings
    app.state.token = token
    errors.install(app)
    for router in ROUTERS:
        app.include_router(router)
    app.add_api_websocket_route("/ws/telemetry", telemetry_ws)
    app.add_api_websocket_route("/ws/command", command_ws)
    app.add_api_websocket_route(viewer_proxy.PATH, viewer_proxy.viser_ws)  # the 3D view, same origin

    app.mount("/static", StaticFiles(directory=STATIC), name="static")
    for page in (viewer_proxy.PAGE, viewer_proxy.PAGE + "index.html"):  # the page itself, with the view script
        app.add_api_route(page, viewer_proxy.client_index, include_in_schema=False)
    app.add_api_route(viewer_proxy.PAGE + "app.{digest}.js", viewer_proxy.client_app, include_in_schema=False)
    app.mount(viewer_proxy.PAGE, viewer_proxy.client_files(), name="viser")

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html")

    app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["GET", "POST"],
                       allow_headers=["Authorization", "Content-Type", "Idempotency-Key", "X-Manway-Station",
                                      "X-Manway-Client"])
    app.state.read_caps = Caps("requests", settings.reads_per_client, settings.reads_total, "READS")
    app.state.long_poll_caps = Caps("long polls", settings.long_polls_per_client, settings.long_polls_total,
                                    "LONG_POLLS")
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes, timeout_s=settings.body_timeout_s)
    app.add_middleware(Timing, sink=lambda: app.state.console.rest_latency_ms)
    app.add_middleware(SecurityHeaders)
    app.add_middleware(HostCheck, names=settings.allowed_host_names())
    # outermost: a stranger's request beyond the caps costs as little as it can (429 at once)
    app.add_middleware(ReadLimits, caps=app.state.read_caps, token=token)
    document_access(app, settings, ROUTERS)
    return app
