"""The FastAPI application: a lifespan that builds the twin and runs its loop, thin routes."""

from __future__ import annotations

from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.responses import FileResponse

from server.settings import Settings
from server.sim import SimLoop
from twin.twin import Twin

STATIC = Path(__file__).resolve().parents[1] / "static"


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        twin = Twin()
        twin.reset(seed=settings.seed)
        loop = SimLoop(twin, settings.realtime_factor)
        loop.start()
        app.state.sim = loop
        app.state.settings = settings
        try:
            yield
        finally:
            loop.stop()
            twin.close()

    app = FastAPI(title="Manway operator console", version="0.1.0", lifespan=lifespan)

    @app.get("/api/health")
    def health() -> dict:
        return {"status": "ok"}

    @app.get("/api/state")
    def state(request: Request) -> dict:
        sim: SimLoop = request.app.state.sim
        with sim.lock:
            return sim.twin.state().to_dict()

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html")

    return app
