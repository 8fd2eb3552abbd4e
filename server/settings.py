"""Deployment settings, read from the environment (prefix ``MANWAY_``) with embedded defaults.

Nothing else is needed to start: the run log is a SQLite file in the working directory, the
console listens on loopback, and a bearer token is generated at start when none is set.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="MANWAY_")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    # the 3D view's own viser server, on loopback only (browsers use the console's /viser/);
    # 0: any free port, else this one or the next free one
    viser_port: int = Field(0, ge=0, le=65535)
    # the stop line (server/stopline): POST /estop on a port and in a process of its own, on the
    # console's host; None: the console's port + 1, 0: not served
    stop_port: int | None = Field(None, ge=0, le=65535)
    # the console's scheduling priority, set at start before any thread (a negative nice needs
    # root or CAP_SYS_NICE; refused, it stays as it was and says so): the robot's controller
    # before the machine's other work. 0: unchanged
    nice: int = Field(0, ge=-20, le=19)
    viewer: bool = True  # serve the live 3D view (viser)
    viewer_max_clients: int = Field(8, ge=1, le=256)  # browsers on /viser at once; more get close 1013
    realtime_factor: float = Field(1.0, ge=0.0, le=100.0)  # sim s per wall s; 0: flat out (at rest: real time)
    lockstep: bool = False  # time advances only while the task waits: reproducible runs (campaigns)
    seed: int | None = None  # scenario seed at start-up (None: the nominal layout)
    db_path: str = "manway_runs.sqlite3"
    # the run log's HMAC key (server/logchain.py): this value, else the key file (default:
    # db_path + ".key", created with mode 0600 at first start); keep it off the log's disk
    log_key: SecretStr | None = None
    log_key_file: str | None = None
    token: str | None = None  # bearer token for command routes; generated at start if unset
    # who may read state and telemetry without a token: "loopback" clients only, "all", or "none"
    open_reads: Literal["loopback", "all", "none"] = "loopback"
    # names a client may call the console by (the Host header; DNS rebinding): None means
    # localhost, the bound host name and this machine's name; IP addresses are always accepted
    allowed_hosts: list[str] | None = None
    cors_origins: list[str] = []  # extra browser origins allowed by CORS (same origin always works)
    # WebSocket Origin headers allowed besides the page's own (scheme://Host, whatever port the
    # browser reached the console on); None: also the console's bound URL and CORS origins
    ws_origins: list[str] | None = None
    max_body_bytes: int = Field(1_000_000, ge=1024)  # larger request bodies get 413
    telemetry_hz: float = Field(50.0, gt=0.0, le=500.0)
    telemetry_max_clients: int = Field(32, ge=1, le=1024)  # without the token; as many again with it
    telemetry_max_per_client: int = Field(8, ge=1, le=1024)  # without the token, from one address
    # work without the token (server/api/limits.py), per client address and in all: HTTP
    # requests in progress (a pipelined one waits its turn inside its connection), long polls
    # of /api/events; more get 429 with Retry-After. The e-stop is never counted nor refused
    reads_per_client: int = Field(16, ge=1, le=10_000)
    reads_total: int = Field(128, ge=1, le=100_000)
    long_polls_per_client: int = Field(4, ge=1, le=10_000)
    long_polls_total: int = Field(32, ge=1, le=100_000)
    ws_max_msgs_per_s: float = Field(50.0, gt=0.0, le=10_000.0)  # per command socket; e-stops never count
    # the server's doors: a connection must finish a request's headers within header_timeout_s
    # (silent and trickling connections are closed) and a body within body_timeout_s (408);
    # at most max_connections open at once (more are closed at accept)
    header_timeout_s: float = Field(10.0, gt=0.0, le=300.0)
    body_timeout_s: float = Field(10.0, gt=0.0, le=300.0)
    max_connections: int = Field(4096, ge=16, le=1_000_000)
    ws_ping_interval_s: float = Field(5.0, gt=0.0, le=300.0)  # a WebSocket that misses a pong this long is closed
    collision_margin_m: float = Field(0.01, ge=0.0, le=0.2)
    heartbeat_timeout_s: float = Field(0.5, gt=0.0, le=10.0)  # a silent command socket halts its motion
    # PERCEIVE: "hybrid" (network + PnP + ICP, needs the trained network), "dope", or "icp"
    # (the paper's ICP-alone baseline)
    perception_method: Literal["hybrid", "dope", "icp"] = "hybrid"
    # the twin's scene: the clean testbed, or with the distractor set (twin/distractors.py:
    # tools, cables, a second structure laid out from the seed, and the occluders)
    scene: Literal["nominal", "distractors"] = "nominal"
    # the twin built as-built (fault campaigns, tests): its man-way's diameter and its front
    # wall's thickness [m]; None: the design's. The console's prior stays the design: what it
    # knows of the plant it measures (twin/plant_model.py)
    plant_manway_diameter_m: float | None = Field(None, ge=0.30, le=0.55)
    plant_wall_thickness_m: float | None = Field(None, ge=0.05, le=0.20)
    # the site (twin/site.py): a site file's path or a shipped site's name (twin/sites/); None:
    # the testbed's committed scene. The twin is built from it and the plant model's prior is
    # its design; the console shows its name and each run's log records its file's sha256
    site: str | None = None
    site_manway: str | None = None  # the site's man-way the job is at (None: the site file's job.manway)

    def stop_line_port(self) -> int | None:
        """The stop line's port, or None when it is not served."""
        if self.stop_port == 0:
            return None
        return self.stop_port if self.stop_port is not None else (self.port + 1 if self.port < 65535 else None)

    def allowed_host_names(self) -> set[str]:
        if self.allowed_hosts is not None:
            return {h.lower() for h in self.allowed_hosts}
        import socket

        names = {"localhost", socket.gethostname().lower(), socket.getfqdn().lower()}
        return names | ({self.host.lower()} if self.host not in ("0.0.0.0", "::") else set())

    def allowed_ws_origins(self) -> set[str]:
        if self.ws_origins is not None:
            return set(self.ws_origins)
        hosts = {self.host, "127.0.0.1", "localhost"} if self.host in ("127.0.0.1", "localhost", "0.0.0.0") \
            else {self.host}
        return {f"http://{h}:{self.port}" for h in hosts} | set(self.cors_origins)
