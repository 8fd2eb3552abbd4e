"""The shared console's reset is real: a console that moved, gripped, held and was
e-stopped comes back, through its own API, to what a fresh console reports."""

import pytest

from tests.server.conftest import AUTH, HOME_Q, cmd, reset_console, wait_still

REST = ("q_ref", "vacuum_on", "sealed", "dam_state", "stopped", "scenario_seed", "arm_moving")


def test_a_used_console_is_brought_back_to_what_a_fresh_one_reports(client):
    fresh = client.get("/api/state").json()
    client.post("/api/scene/reset", json={"seed": 7}, headers=cmd("seed")).raise_for_status()
    client.post("/api/task/holds", json={"after_perceive": True}, headers=AUTH).raise_for_status()
    client.post("/api/gripper", json={"on": True}, headers=cmd("grip")).raise_for_status()
    client.post("/api/base/move", json={"v": -0.3, "omega": 0.2, "duration_s": 0.5},
                headers=cmd("drive")).raise_for_status()
    wait_still(client)
    client.post("/api/arm/move", json={"q": [0.4, -0.3, 2.0, 0.1, -0.4, -1.0], "speed": 0.3},
                headers=cmd("move")).raise_for_status()
    assert client.post("/api/estop", headers=AUTH).json()["state"] == "ESTOP"
    used = client.get("/api/state").json()
    assert used["stopped"] and used["vacuum_on"] and used["scenario_seed"] == 7

    s = reset_console(client)
    t = client.get("/api/task").json()
    assert {k: s[k] for k in REST} == {k: fresh[k] for k in REST}
    here, start = s["base_pose_w"], fresh["base_pose_w"]  # the start pose (as settled: within microns)
    assert [here[k] for k in ("x_m", "y_m", "yaw_deg")] == pytest.approx([start[k] for k in ("x_m", "y_m", "yaw_deg")],
                                                                          abs=1e-4)
    assert used["base_pose_w"]["x_m"] < start["x_m"] - 0.05  # it had driven off
    assert s["q_ref"] == pytest.approx(HOME_Q, abs=1e-12) and s["base_twist"] == {"v_m_s": 0.0, "omega_rad_s": 0.0}
    assert t["state"] == "IDLE" and t["holds"] == {"after_perceive": False, "before_insert": False}
    # and it is a console that works: it moves again
    assert client.post("/api/gripper", json={"on": True}, headers=cmd("again")).status_code == 200


@pytest.mark.shared_console
def test_a_marked_test_gets_its_modules_console_at_rest(client, request):
    assert client is request.getfixturevalue("_module_console")
    assert client.get("/api/task").json()["state"] == "IDLE"
