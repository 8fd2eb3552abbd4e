"""``python -m tests.server.sweep_serve PORT``: ``manway serve`` with the sweep phase table
(``tests/server/sweep.py``), so a test can kill -9 a live console mid-phase, or fuzz one
whose phases finish at once. ``SWEEP_SLOW=INSERT`` makes that phase's moves slow.
Settings from the environment, as ``manway serve``."""

import os
import sys

import uvicorn

from manway.server.api.main import create_app
from manway.server.api.serve import uvicorn_config
from manway.server.settings import Settings
from tests.server.sweep import SPEED, SWEEP

if __name__ == "__main__":
    for phase in filter(None, os.environ.get("SWEEP_SLOW", "").split(",")):
        SPEED[phase] = 0.03
    settings = Settings(port=int(sys.argv[1]))
    uvicorn.Server(uvicorn_config(create_app(settings, handlers=SWEEP), settings, log_level="warning")).run()
