"""The Docker image installs and starts the console exactly as ``make run`` does."""

import json
import re
from pathlib import Path

from manway.server.settings import Settings

ROOT = Path(__file__).resolve().parents[2]


def test_image_uses_make_setup_and_the_make_run_command():
    docker = (ROOT / "docker" / "Dockerfile").read_text()
    make = (ROOT / "Makefile").read_text()
    run = re.search(r"^run: setup\n\t(.+)$", make, re.M).group(1)
    assert run == "$(VENV)/bin/manway serve"
    assert re.search(r"^RUN make setup\b", docker, re.M)
    cmd = json.loads(re.search(r"^CMD (\[.*\])$", docker, re.M).group(1))
    assert " ".join(cmd) == run.replace("$(VENV)", ".venv")


def test_compose_health_check_and_settings_exist(client):
    compose = (ROOT / "docker" / "compose.yaml").read_text()
    assert "http://127.0.0.1:8000/api/health" in compose
    assert client.get("/api/health").status_code == 200
    names = set(re.findall(r"^\s+(MANWAY_[A-Z_]+):", compose, re.M))
    assert names and {n[len("MANWAY_"):].lower() for n in names} <= set(Settings.model_fields)
