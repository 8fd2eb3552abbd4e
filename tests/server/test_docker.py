"""The image's recipe and its health check. `make docker-check` (tools/docker_check.sh) builds
and runs the image itself where a Docker engine is; these hold without one."""

import os
import re
import subprocess
import sys
from pathlib import Path, PurePosixPath

import yaml

from manway.server.settings import Settings
from tests.server.conftest import InProcessServer, free_port

ROOT = Path(__file__).resolve().parents[2]
DOCKERFILE = (ROOT / "docker" / "Dockerfile").read_text()


def image_env() -> dict[str, str]:
    env: dict[str, str] = {}
    for block in re.findall(r"^ENV ((?:.*\\\n)*.*)$", DOCKERFILE, re.M):
        env.update(re.findall(r"(\w+)=(\S+)", block.replace("\\\n", " ")))
    return env


def test_the_base_is_an_argument_and_the_console_runs_unprivileged_from_a_regular_install():
    first = DOCKERFILE.index("\nFROM ")
    assert re.search(r"^ARG BASE_IMAGE=\S+", DOCKERFILE[:first], re.M)
    assert re.findall(r"^FROM (\S+)", DOCKERFILE, re.M) == ["${BASE_IMAGE}", "${BASE_IMAGE}"]
    users = re.findall(r"^USER (\S+)", DOCKERFILE, re.M)
    assert users and users[-1].split(":")[0] not in ("root", "0")
    installs = re.findall(r"pip install[^\n]*", DOCKERFILE)
    assert not any(" -e " in i or "[dev]" in i or "make setup" in i for i in installs), installs
    # torch only from the staged CPU wheel, open3d as open3d-cpu; the build refuses CUDA builds
    assert any("/tmp/wheels/torch-*+cpu-*.whl" in i for i in installs)
    assert any('"open3d-cpu==$O3D"' in i for i in installs) and any("--no-deps /src" in i for i in installs)
    assert "torch.version.cuda is not None" in DOCKERFILE and "^(nvidia-|open3d )" in DOCKERFILE


def test_the_logs_key_lives_on_another_volume_than_the_log():
    env = image_env()
    db, key = PurePosixPath(env["MANWAY_DB_PATH"]), PurePosixPath(env["MANWAY_LOG_KEY_FILE"])
    volumes = {PurePosixPath(v) for v in re.findall(r'"(/[^"]+)"', re.search(r"^VOLUME (.*)$", DOCKERFILE, re.M)[1])}
    assert db.parent in volumes and key.parent in volumes and db.parent != key.parent
    assert not key.is_relative_to(db.parent)
    compose = yaml.safe_load((ROOT / "docker" / "compose.yaml").read_text())["services"]["console"]
    mounts = dict(m.split(":")[::-1] for m in compose["volumes"])
    assert mounts[str(db.parent)] != mounts[str(key.parent)]


def test_compose_settings_exist_and_pin_no_port_in_the_websocket_origins():
    compose = yaml.safe_load((ROOT / "docker" / "compose.yaml").read_text())["services"]["console"]
    names = set(compose["environment"]) | {k for k in image_env() if k.startswith("MANWAY_")}
    assert {n[len("MANWAY_"):].lower() for n in names} <= set(Settings.model_fields)
    assert "MANWAY_WS_ORIGINS" not in compose["environment"]  # the page's own origin is accepted on any port
    assert compose["read_only"] is True


def test_the_health_check_works_from_any_folder_and_follows_the_port(tmp_path):
    check = ROOT / "docker" / "healthcheck.py"
    env = {k: v for k, v in os.environ.items() if not k.startswith("MANWAY_")}
    srv = InProcessServer(tmp_path)
    try:
        port = srv.url.rsplit(":", 1)[1]
        up = subprocess.run([sys.executable, str(check)], cwd=tmp_path, env={**env, "MANWAY_PORT": port,
                            "MANWAY_HOST": "0.0.0.0"}, capture_output=True, text=True, timeout=30)
        assert up.returncode == 0, up.stderr
    finally:
        srv.close()
    down = subprocess.run([sys.executable, str(check)], cwd="/", env={**env, "MANWAY_PORT": str(free_port())},
                          capture_output=True, text=True, timeout=30)
    assert down.returncode == 1 and "/api/health" in down.stderr
