"""The headless REST example drives the task against a live ``manway serve`` (loopback)."""

import subprocess
import sys
from pathlib import Path

import httpx

from tests.server.conftest import AUTH, TOKEN, start_server

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "01_rest_task.py"


def test_rest_example_runs_the_task_and_prints_every_phase(tmp_path):
    proc, url = start_server(tmp_path)
    desk = {**AUTH, "X-Manway-Station": "desk A", "X-Manway-Client": "page"}
    try:
        # an operator's latched stop: the example does not release it
        assert httpx.post(url + "/api/estop", headers=desk, timeout=10).status_code == 200
        refused = subprocess.run([sys.executable, str(EXAMPLE), "--url", url, "--token", TOKEN],
                                 capture_output=True, text=True, timeout=120)
        assert refused.returncode == 3 and "latched by desk A (page, via api)" in refused.stderr, refused.stderr
        assert httpx.get(url + "/api/task", timeout=10).json()["state"] == "ESTOP"
        assert httpx.get(url + "/api/command", timeout=10).json()["holder"] is None  # it gave command back
        assert httpx.post(url + "/api/reset", headers=desk, timeout=10).status_code == 200
        assert httpx.post(url + "/api/command/release", headers=desk, timeout=10).status_code == 200
        out = subprocess.run([sys.executable, str(EXAMPLE), "--url", url, "--token", TOKEN, "--seed", "3"],
                             capture_output=True, text=True, timeout=300)
        with httpx.Client(base_url=url, headers=AUTH) as api:
            task = api.get("/api/task").json()
            run = api.get(f"/api/runs/{task['run_id']}").json()
    finally:
        proc.terminate()
        proc.wait(10)
    lines = out.stdout.splitlines()
    assert lines[0].startswith("health: {'status': 'ok'") and '"seed": 3' in out.stdout
    phases = [ln.split(":")[0] for ln in lines if ln.split(":")[0] in run["results"]]
    assert phases == list(run["results"])  # one printed line per phase the server ran
    assert lines[-1] == f"final state: {task['state']}"
    assert out.returncode == (0 if task["state"] == "DONE" else 2)
    if task["state"] == "FAULT":
        assert f"{phases[-1]}: FAULT: {task['fault_reason']}" in out.stdout
