"""Fixtures: the real console app (real twin, real loop, a SQLite log in a temp folder)."""

from __future__ import annotations

from unittest.mock import ANY

import pytest
from fastapi.testclient import TestClient

from manway.server.api.main import create_app
from manway.server.settings import Settings
from manway.twin.model import keyframe_arm_q

TOKEN = "test-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
STILL = {"v_m_s": 0.0, "omega_rad_s": 0.0}  # the base at rest
HOME_Q = keyframe_arm_q("home").tolist()  # [rad], from the MJCF


def settings(tmp_path, **kw) -> Settings:
    base = dict(realtime_factor=0.0, token=TOKEN, db_path=str(tmp_path / "runs.sqlite3"), viewer=False,
                stop_port=0,  # the stop line where a test asks for it (tests/server/stopline)
                allowed_hosts=["testserver", "localhost"])  # TestClient's Host
    return Settings(**{**base, **kw})


def client_for(app) -> TestClient:
    return TestClient(app, client=("127.0.0.1", 50000))


def err(status: int, kind: str, detail: str) -> dict:
    """The one error body, without per-field errors (``server.api.schemas.ErrorOut``); a 409
    also says the task's state and who holds command (any values: tests/server/api/test_command.py
    checks them)."""
    extra = {"task_state": ANY, "in_command": ANY} if status == 409 else {}
    return {"status": status, "error": kind, "detail": detail, "errors": [], **extra}


def cmd(key: str | None = None) -> dict:
    """Headers of a command: the token and, for motion commands, an idempotency key."""
    return {**AUTH, **({"Idempotency-Key": key} if key else {})}


@pytest.fixture
def client(request, tmp_path):
    """A console of its own: a fresh twin, loop and run log. A test marked
    ``shared_console`` (a refusal or a read, many of them parametrized) gets instead the
    module's one console, started once (the start-up is most of such a test's time) and
    brought back to rest through its own API before and after the test
    (:func:`reset_console`); its run log and idempotency keys are the module's."""
    if request.node.get_closest_marker("shared_console"):
        c = request.getfixturevalue("_module_console")
        reset_console(c)
        yield c
        reset_console(c)
        return
    with client_for(create_app(settings(tmp_path))) as c:
        yield c


@pytest.fixture(scope="module")
def _module_console(tmp_path_factory):
    with client_for(create_app(settings(tmp_path_factory.mktemp("shared")))) as c:
        yield c


def reset_console(c: TestClient) -> dict:
    """Bring a console back to rest as an operator would, and check it is there: a running
    task aborted, an e-stop released, the task reset to IDLE, the holds off, the scene
    reset to the nominal layout (the arm at home, the dam on its stand, the vacuum off)."""
    import uuid

    def post(path, **kw):
        return c.post(path, headers=cmd(uuid.uuid4().hex), **kw)

    t = c.get("/api/task").json()
    if t["busy"]:
        post("/api/task/abort")
        wait_state(c, lambda t: not t["busy"])
    if c.get("/api/state").json()["stopped"] or t["state"] != "IDLE":
        post("/api/reset")
    post("/api/task/holds", json={"after_perceive": False, "before_insert": False}).raise_for_status()
    post("/api/scene/reset", json={"seed": None}).raise_for_status()
    s = wait_still(c)
    t = c.get("/api/task").json()
    at_rest = (t["state"] == "IDLE" and not t["busy"] and t["hold"] is None and not s["stopped"]
               and not s["vacuum_on"] and s["dam_state"] == "on_stand" and s["scenario_seed"] is None
               and max(abs(a - b) for a, b in zip(s["q_ref"], HOME_Q, strict=True)) < 1e-9)
    assert at_rest, f"the shared console did not come back to rest: {t['state']}, {s}"
    return s


LIVE = ("server_time", "situation", "recoveries", "recoveries_planning", "allowed")  # views of the moment


def run_phase(c: TestClient, name: str, key: str) -> dict:
    """One phase by REST, waited for (``POST /api/task/phases/{name}?wait=true``): its answer."""
    r = c.post(f"/api/task/phases/{name}", params={"wait": True}, headers=cmd(key))
    assert r.status_code == 200, r.text
    return r.json()


def task_record(c: TestClient) -> dict:
    """GET /api/task without its live readings: what a refused command must not change."""
    return {k: v for k, v in c.get("/api/task").json().items() if k not in LIVE}


@pytest.fixture
def sweep_client(tmp_path):
    """The app with the sweep phase table (tests/server/sweep.py): real verified moves."""
    from tests.server.sweep import SPEED, SWEEP

    SPEED.clear()
    with client_for(create_app(settings(tmp_path), handlers=SWEEP)) as c:
        yield c


def wait_state(c: TestClient, pred, timeout_s: float = 20.0) -> dict:
    import time

    t0 = time.time()
    while time.time() - t0 < timeout_s:
        t = c.get("/api/task").json()
        if pred(t):
            return t
        time.sleep(0.01)
    raise AssertionError(f"task state never matched; last {t}")


def wait_still(c: TestClient, timeout_s: float = 20.0) -> dict:
    import time

    t0 = time.time()
    while time.time() - t0 < timeout_s:
        s = c.get("/api/state").json()
        if not s["arm_moving"] and max(abs(v) for v in s["base_twist"].values()) < 1e-6:
            return s
        time.sleep(0.01)
    raise AssertionError("the robot never came to rest")


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(tmp_path, module: str = "manway.cli", **env):
    """``manway serve`` (or ``module``, e.g. ``tests.server.sweep_serve``) in a subprocess on
    a free loopback port; returns (process, url)."""
    import os
    import subprocess
    import sys
    import time

    import httpx

    port = free_port()
    full = {**os.environ, "MUJOCO_GL": "egl", "MANWAY_TOKEN": TOKEN, "MANWAY_REALTIME_FACTOR": "0",
            "MANWAY_VIEWER": "false", "MANWAY_STOP_PORT": "0",
            "MANWAY_DB_PATH": str(tmp_path / "runs.sqlite3"), **{k: str(v) for k, v in env.items()}}
    log = open(tmp_path / f"serve-{port}.log", "w")
    args = ["serve", "--host", "127.0.0.1", "--port", str(port)] if module == "manway.cli" else [str(port)]
    proc = subprocess.Popen([sys.executable, "-m", module, *args], env=full, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    t0 = time.time()
    while time.time() - t0 < 60:
        if proc.poll() is not None:
            raise AssertionError(f"manway serve exited: {(tmp_path / f'serve-{port}.log').read_text()[-2000:]}")
        try:
            if httpx.get(url + "/api/health", timeout=1).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    proc.kill()
    raise AssertionError("manway serve did not come up in 60 s")


class InProcessServer:
    """The app under uvicorn (the same config as ``manway serve``) in a thread, on a free
    loopback port: real sockets, without a new process."""

    def __init__(self, tmp_path, **kw):
        import threading
        import time

        import uvicorn

        from manway.server.api.serve import uvicorn_config

        st = settings(tmp_path, port=free_port(), **kw)
        self.app = create_app(st)
        self.server = uvicorn.Server(uvicorn_config(self.app, st, log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        t0 = time.time()
        while not self.server.started:
            assert time.time() - t0 < 120 and self.thread.is_alive(), "uvicorn did not start"
            time.sleep(0.05)
        self.port = st.port
        self.url = f"http://127.0.0.1:{st.port}"

    def close(self) -> None:
        self.server.should_exit = True
        self.thread.join(10)
