"""Deployment settings, read from the environment (prefix ``MANWAY_``) with embedded defaults."""

from __future__ import annotations

from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="MANWAY_")

    host: str = "127.0.0.1"
    port: int = 8000
    viser_port: int = 8080
    realtime_factor: float = 1.0  # simulated seconds per wall second; 0 = as fast as possible
    seed: int | None = None  # scenario seed at start-up (None: the nominal layout)
    db_path: str = "manway_runs.sqlite3"
    token: str | None = None  # bearer token for command routes; generated at start if unset
