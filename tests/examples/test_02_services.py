"""The services example calls perception, the IRM and navigation against a live
``manway serve`` and prints their typed results; what it prints is what the server did."""

import re
import subprocess
import sys
from pathlib import Path

import httpx

from tests.server.conftest import AUTH, TOKEN, start_server

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "02_services.py"


def test_services_example_perceives_places_the_base_and_drives_there(tmp_path):
    proc, url = start_server(tmp_path)
    try:
        out = subprocess.run([sys.executable, str(EXAMPLE), "--url", url, "--token", TOKEN],
                             capture_output=True, text=True, timeout=400)
        with httpx.Client(base_url=url, headers=AUTH) as api:
            state = api.get("/api/state").json()
            commands = [r["name"] for r in api.get("/api/log", params={"kind": "command"}).json()]
    finally:
        proc.terminate()
        proc.wait(10)
    assert out.returncode == 0, out.stdout + out.stderr
    lines = out.stdout.splitlines()
    assert [ln.split(":")[0] for ln in lines[:4]] == ["arm", "perception (hybrid)", "irm", "navigation"]
    assert len(lines) == 5 and lines[4].startswith("base now at (")
    # its first command took command for it (nobody held it), logged before the command itself
    assert commands == ["command_claimed", "move_joints", "perception_estimate", "irm_compute", "navigation_goto"]
    x, y = (float(v) for v in re.search(r"base now at \((-?[\d.]+) m, (-?[\d.]+) m", lines[-1]).groups())
    assert (x, y) == (round(state["base_pose_w"]["x_m"], 3), round(state["base_pose_w"]["y_m"], 3))
    assert "mm from the twin's truth" in lines[1] and "b_opt (" in lines[2] and "0 contacts" in lines[3]
