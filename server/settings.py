"""Deployment settings, read from the environment (prefix ``MANWAY_``) with embedded defaults.

Nothing else is needed to start: the run log is a SQLite file in the working directory, the
console listens on loopback, and a bearer token is generated at start when none is set.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="MANWAY_")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    viser_port: int = Field(8080, ge=1, le=65535)  # the next free port is taken if busy
    viewer: bool = True  # serve the live 3D view (viser)
    realtime_factor: float = Field(1.0, ge=0.0, le=100.0)  # sim s per wall s; 0 = as fast as possible
    lockstep: bool = False  # time advances only while the task waits: reproducible runs (campaigns)
    seed: int | None = None  # scenario seed at start-up (None: the nominal layout)
    db_path: str = "manway_runs.sqlite3"
    token: str | None = None  # bearer token for command routes; generated at start if unset
    # who may read state and telemetry without a token: "loopback" clients only, "all", or "none"
    open_reads: Literal["loopback", "all", "none"] = "loopback"
    cors_origins: list[str] = []  # extra browser origins allowed by CORS (same origin always works)
    ws_origins: list[str] | None = None  # allowed WebSocket Origin headers; None: the console's own URL
    max_body_bytes: int = Field(1_000_000, ge=1024)  # larger request bodies get 413
    telemetry_hz: float = Field(50.0, gt=0.0, le=500.0)
    collision_margin_m: float = Field(0.01, ge=0.0, le=0.2)
    heartbeat_timeout_s: float = Field(0.5, gt=0.0, le=10.0)  # a silent command socket halts its motion
    # PERCEIVE: "hybrid" (network + PnP + ICP, needs the trained network), "dope", or "icp"
    # (the paper's ICP-alone baseline)
    perception_method: Literal["hybrid", "dope", "icp"] = "hybrid"
    # the twin's scene: the clean testbed, or with the distractor set (twin/distractors.py:
    # tools, cables, a second structure laid out from the seed, and the occluders)
    scene: Literal["nominal", "distractors"] = "nominal"

    def allowed_ws_origins(self) -> set[str]:
        if self.ws_origins is not None:
            return set(self.ws_origins)
        hosts = {self.host, "127.0.0.1", "localhost"} if self.host in ("127.0.0.1", "localhost", "0.0.0.0") \
            else {self.host}
        return {f"http://{h}:{self.port}" for h in hosts} | set(self.cors_origins)
