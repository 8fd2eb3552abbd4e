"""Every REST command's happy path and its bad input, against the real app and twin."""

import math

import numpy as np
import pytest

from tests.server.conftest import AUTH, HOME_Q, STILL, cmd, err, wait_still


def _xy(pose: dict) -> tuple[float, float, float]:
    return pose["x_m"], pose["y_m"], pose["yaw_deg"]


def _raw(client, url, text, key="raw"):
    return client.post(url, content=text.encode(), headers={**cmd(key), "Content-Type": "application/json"})


def test_scene_reset_with_seed_is_reproducible(client):
    a = client.post("/api/scene/reset", json={"seed": 7}, headers=AUTH)
    assert a.status_code == 200 and a.json()["scenario"]["seed"] == 7
    s1 = client.get("/api/state").json()
    b = client.post("/api/scene/reset", json={"seed": 7}, headers=AUTH).json()
    assert b == a.json()
    assert _xy(client.get("/api/state").json()["base_pose_w"]) == pytest.approx(_xy(s1["base_pose_w"]), abs=1e-3)
    nominal = client.post("/api/scene/reset", json={}, headers=AUTH).json()
    assert nominal["scenario"]["seed"] is None
    assert nominal["scenario"]["robot_start_w"] != a.json()["scenario"]["robot_start_w"]
    bad = client.post("/api/scene/reset", json={"seed": -1}, headers=AUTH)
    assert bad.status_code == 422 and bad.json()["errors"][0]["loc"] == ["body", "seed"]
    extra = client.post("/api/scene/reset", json={"seed": 1, "speed": 3}, headers=AUTH)
    assert extra.status_code == 422 and extra.json()["errors"][0]["type"] == "extra_forbidden"


def test_arm_move_happy_path_reaches_the_goal(client):
    goal = [0.2, -0.3, 2.3, 0.1, -0.4, -1.5]
    r = client.post("/api/arm/move", json={"q": goal, "speed": 0.8}, headers=cmd("m1"))
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["verification"]["collision_free"] and body["verification"]["samples"] >= 2
    assert body["q_start"] == pytest.approx(HOME_Q) and body["duration_s"] > 0
    s = wait_still(client)
    assert s["q"] == pytest.approx(goal, abs=2e-3)


@pytest.mark.shared_console
@pytest.mark.parametrize("text, loc, kind", [
    ('{"q": [0, 0, 0, 0, 0, NaN]}', ["body", "q", 5], "finite_number"),
    ('{"q": [0, 0, 0, 0, 0, Infinity]}', ["body", "q", 5], "finite_number"),
    ('{"q": [0, 0, 0, 0, 0, -Infinity]}', ["body", "q", 5], "finite_number"),
    ('{"q": [0, 0, 0, 0, 0]}', ["body", "q"], "too_short"),
    ('{"q": [0, 0, 0, 0, 0, 0, 0]}', ["body", "q"], "too_long"),
    ('{"q": [0, 0, 0, 0, 0, "a"]}', ["body", "q", 5], "float_type"),
    ('{"q": [0, 0, 0, 0, 0, "0.5"]}', ["body", "q", 5], "float_type"),  # no coercion from text
    ('{"q": [0, 0, 0, 0, 0, true]}', ["body", "q", 5], "float_type"),
    ('{"q": [0, 0, 0, 0, 0, 0], "speed": [0.5, 0.5]}', ["body", "speed"], "float_type"),
    ('{"q": [0, 0, 0, 0, 0, 0], "speed": 0}', ["body", "speed"], "greater_than_equal"),  # speed >= 0.01
    ('{"q": [0, 0, 0, 0, 0, 0], "speed": 1.5}', ["body", "speed"], "less_than_equal"),
    ('{}', ["body", "q"], "missing"),
])
def test_arm_move_malformed_is_422_before_the_twin(client, text, loc, kind):
    r = _raw(client, "/api/arm/move", text)
    assert r.status_code == 422
    assert r.json()["errors"][0]["loc"] == loc and r.json()["errors"][0]["type"] == kind
    assert client.get("/api/state").json()["arm_moving"] is False


def test_arm_move_beyond_a_limit_is_422_with_the_limit(client):
    lim = math.radians(160)
    q = [0.0, -0.3, lim + 1e-6, 0.0, -0.3, -1.5]
    r = client.post("/api/arm/move", json={"q": q}, headers=cmd("lim"))
    assert r.status_code == 422
    assert r.json() == err(422, "limit", f"q_goal[2] (joint_3) = {lim + 1e-6:.6f} rad is outside "
                                         f"[{-lim:.6f}, {lim:.6f}] rad")
    assert client.get("/api/state").json()["arm_moving"] is False


def test_arm_move_into_a_collision_is_refused_and_nothing_moves(client):
    q = list(HOME_Q)
    q[1] = 1.6  # folds the tool into the base deck
    r = client.post("/api/arm/move", json={"q": q}, headers=cmd("hit"))
    assert r.status_code == 422
    assert r.json()["detail"].startswith("the joint path collides at sample ")
    assert " with " in r.json()["detail"] and r.json()["detail"].endswith("mm); nothing moved")
    s = client.get("/api/state").json()
    assert s["arm_moving"] is False and s["q_ref"] == pytest.approx(HOME_Q, abs=1e-6)


def test_arm_move_while_moving_is_409(client):
    client.post("/api/arm/move", json={"q": [1.5, -0.3, 2.3, 0.1, -0.4, -1.5], "speed": 0.05}, headers=cmd("slow"))
    r = client.post("/api/arm/move", json={"q": HOME_Q}, headers=cmd("second"))
    assert r.status_code == 409
    assert r.json() == err(409, "state", "the arm is moving; wait for it to finish or stop it")


@pytest.mark.shared_console
def test_motion_needs_an_idempotency_key(client):
    r = client.post("/api/arm/move", json={"q": HOME_Q}, headers=AUTH)
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["header", "Idempotency-Key"]
    bad = client.post("/api/arm/move", json={"q": HOME_Q}, headers={**AUTH, "Idempotency-Key": "a b"})
    assert bad.status_code == 422 and bad.json()["errors"][0]["loc"] == ["header", "Idempotency-Key"]
    assert bad.json()["errors"][0]["type"] == "string_pattern_mismatch"


def test_task_step_needs_an_idempotency_key_and_starts_nothing_without_one(client):
    r = client.post("/api/task/step", headers=AUTH)
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["header", "Idempotency-Key"]
    assert client.get("/api/task").json()["state"] == "IDLE"


def test_base_move_drives_and_stops(client):
    r = client.post("/api/base/move", json={"v": 0.5, "omega": 0.0, "duration_s": 1.0}, headers=cmd("b1"))
    assert r.status_code == 200, r.text
    assert r.json()["verification"]["collision_free"]
    x0 = r.json()["pose_start_w"]["x_m"]
    s = wait_still(client)
    assert s["base_pose_w"]["x_m"] - x0 == pytest.approx(r.json()["pose_end_predicted_w"]["x_m"] - x0, abs=0.03)
    assert s["base_twist"] == STILL


@pytest.mark.shared_console
@pytest.mark.parametrize("body, detail", [
    ({"v": 2.0, "omega": 0.0, "duration_s": 1.0}, "twist (2.0, 0.0) exceeds |v| <= 1.5 m/s, |omega| <= 1.5 rad/s"),
    ({"v": 0.0, "omega": -1.6, "duration_s": 1.0}, "twist (0.0, -1.6) exceeds |v| <= 1.5 m/s, |omega| <= 1.5 rad/s"),
])
def test_base_move_beyond_limits_is_422(client, body, detail):
    r = client.post("/api/base/move", json=body, headers=cmd(f"bl{body['v']}{body['omega']}"))  # a key per command
    assert r.status_code == 422 and r.json() == err(422, "limit", detail)


@pytest.mark.shared_console
def test_base_move_bad_duration_and_nan_are_422(client):
    r = client.post("/api/base/move", json={"v": 0.1, "omega": 0.0, "duration_s": 0}, headers=cmd("d0"))
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "duration_s"]
    r = _raw(client, "/api/base/move", '{"v": NaN, "omega": 0, "duration_s": 1}', key="dn")
    assert r.status_code == 422 and r.json()["errors"][0]["type"] == "finite_number"


def test_base_move_into_the_wall_is_refused(client):
    r = client.post("/api/base/move", json={"v": 1.0, "omega": 0.0, "duration_s": 5.0}, headers=cmd("wall"))
    assert r.status_code == 422 and r.json()["detail"].startswith("the base path collides at sample ")
    s = client.get("/api/state").json()
    assert s["base_twist"] == STILL and s["base_pose_w"]["x_m"] == pytest.approx(-0.7, abs=1e-3)


def test_gripper_on_off(client):
    on = client.post("/api/gripper", json={"on": True}, headers=cmd("g1"))
    assert on.status_code == 200 and on.json() == {"vacuum_on": True, "sealed": False, "dam_state": "on_stand"}
    off = client.post("/api/gripper", json={"on": False}, headers=cmd("g2"))
    assert off.json()["vacuum_on"] is False
    bad = client.post("/api/gripper", json={"on": "maybe"}, headers=cmd("g3"))
    assert bad.status_code == 422 and bad.json()["errors"][0]["loc"] == ["body", "on"]


def test_estop_halts_refuses_motion_and_reset_does_not_resume(client):
    client.post("/api/arm/move", json={"q": [1.5, -0.3, 2.3, 0.1, -0.4, -1.5], "speed": 0.3}, headers=cmd("long"))
    client.post("/api/base/move", json={"v": 0.3, "omega": 0.0, "duration_s": 5.0}, headers=cmd("bl2"))
    e = client.post("/api/estop", headers=AUTH)
    assert e.status_code == 200 and e.json()["state"] == "ESTOP" and e.json()["latency_ms"] >= 0
    assert e.json()["steps_after"] <= 1  # within the physics step in progress
    s = client.get("/api/state").json()
    assert s["stopped"] and not s["arm_moving"] and s["base_twist"] == STILL
    t0 = s["time_s"]
    while max(abs(v) for v in s["qdot"]) >= 0.01:
        s = client.get("/api/state").json()
    assert s["time_s"] - t0 < 1.0  # joints below 0.01 rad/s within 1 s
    for url, body, key in (("/api/arm/move", {"q": HOME_Q}, "e1"), ("/api/gripper", {"on": True}, "e2"),
                           ("/api/base/move", {"v": 0.1, "omega": 0, "duration_s": 1}, "e3")):
        r = client.post(url, json=body, headers=cmd(key))
        assert r.status_code == 409 and r.json() == err(409, "state", f"cannot {_what(url)}: the console is "
                                                                      "e-stopped; reset first")
    assert client.post("/api/task/step", headers=cmd("e4")).status_code == 409
    assert client.post("/api/scene/reset", json={}, headers=AUTH).status_code == 409
    assert client.post("/api/estop", headers=AUTH).json()["state"] == "ESTOP"  # latched, idempotent
    r = client.post("/api/reset", headers=AUTH)
    assert r.status_code == 200 and r.json()["state"] == "IDLE"
    s1 = wait_still(client)
    assert not s1["stopped"] and s1["base_twist"] == STILL
    import time
    time.sleep(0.3)
    s2 = client.get("/api/state").json()
    assert s2["q_ref"] == s1["q_ref"] and not s2["arm_moving"]
    assert abs(s2["base_pose_w"]["x_m"] - s1["base_pose_w"]["x_m"]) < 1e-3


def _what(url: str) -> str:
    return {"/api/arm/move": "move the arm", "/api/gripper": "switch the gripper",
            "/api/base/move": "move the base"}[url]


def test_reads_history_metrics_and_log(client):
    client.post("/api/gripper", json={"on": True}, headers=cmd("h1"))
    rows = client.get("/api/log", params={"kind": "command"}).json()
    assert [r["name"] for r in rows][-1] == "gripper"
    assert rows[-1]["payload"] == {"on": True, "emergency_release": False,
                                   "by": {"station": "script@127.0.0.1", "client": "script"}}
    assert client.get("/api/log", params={"kind": "bogus"}).status_code == 422
    assert client.get("/api/log/verify").json()["ok"] is True
    m = client.get("/api/metrics").json()
    assert m["executions"] == 1 and m["sim_ticks"] > 0
    assert client.get("/api/runs").json() == []
    nf = client.get("/api/runs/99")
    assert nf.status_code == 404 and nf.json() == err(404, "not_found", "no run with id 99")
    comps = client.get("/api/components").json()
    assert set(comps) >= {"perception", "base_placement", "navigation", "pick", "policy", "stack"}
    import mujoco
    import numpy

    stack = comps["stack"]["versions"]  # the served console names the stack it runs on
    assert stack["mujoco"] == mujoco.__version__ and stack["numpy"] == numpy.__version__
    assert all(stack[k] != "not installed" for k in ("torch", "open3d", "ompl"))


def test_policy_execute_runs_the_trained_policy_verified(client):
    from manway.planning.passage import BASE_POSE_C

    comps = client.get("/api/components").json()["policy"]
    if not comps["available"]:
        pytest.skip(comps["reason"])
    r = client.post("/api/policy/execute", json={}, headers=cmd("p0"))
    assert r.status_code == 409 and r.json()["detail"].startswith("the base stands ")
    assert f"from the policy passage_dagger's pose {[round(v, 3) for v in BASE_POSE_C]} in C" in r.json()["detail"]
    assert "it plans the passage for offsets within 30 mm / 1.5 deg" in r.json()["detail"]
    bad = client.post("/api/policy/execute", json={"target_c": [0.4, 0.1]}, headers=cmd("p1"))
    assert bad.status_code == 422 and bad.json()["errors"][0]["loc"] == ["body", "target_c"]
    # drive to the policy's base pose (nominal layout: C is W shifted 2.6 m in x): straight, then turn;
    # a held twist v for T s covers v T with the acceleration ramps
    x_w, y_w, yaw = BASE_POSE_C[0] + 2.6, BASE_POSE_C[1], BASE_POSE_C[2]
    d = x_w - client.get("/api/state").json()["base_pose_w"]["x_m"]
    client.post("/api/base/move", json={"v": 1.2, "omega": 0.0, "duration_s": d / 1.2}, headers=cmd("drive"))
    wait_still(client)
    if abs(yaw) > 1e-3:
        client.post("/api/base/move", json={"v": 0.0, "omega": 0.2 * np.sign(yaw), "duration_s": abs(yaw) / 0.2},
                    headers=cmd("turn"))
        wait_still(client)
    r = client.post("/api/policy/execute", json={"speed": 1.0}, headers=cmd("p2"))
    assert r.status_code == 200, r.text
    out = r.json()
    # the committed policy, alone where it ends within 1.5 mm / 0.5 deg, else its final approach onto the IK
    assert out["method_used"] in ("policy", "final_approach") and out["planned_tcp_error_m"] <= 0.0015
    assert out["planned_base_c"]["yaw_deg"] == pytest.approx(np.degrees(BASE_POSE_C[2]), abs=0.5)  # as localised
    assert out["verification"]["min_clearance_m"] >= out["verification"]["margin_m"]
    assert out["trajectory_q"][0] == pytest.approx(HOME_Q, abs=0.01)
    s = wait_still(client)
    assert s["q"] == pytest.approx(out["trajectory_q"][-1], abs=1e-2)
    assert abs(s["base_pose_w"]["y_m"] - y_w) < 0.02


@pytest.mark.shared_console
@pytest.mark.parametrize("path", ["/api/runs/9223372036854775808", "/api/runs/0", "/api/runs/-1",
                                  "/api/log?after=99999999999999999999", "/api/log?after=-1",
                                  "/api/runs/9223372036854775808/trajectory",
                                  "/api/log/verify/head?rows=99999999999999999999&head_hash=" + "0" * 64
                                  + "&time=1&signature=" + "0" * 64])
def test_out_of_range_integers_are_422_not_500(client, path):
    r = client.get(path)
    assert r.status_code == 422, (path, r.status_code, r.text)
    assert r.json()["errors"][0]["type"] in ("less_than_equal", "greater_than_equal")


def test_a_recorded_head_is_checked_by_verify(client):
    client.post("/api/gripper", json={"on": True}, headers=cmd("hd1"))
    head = client.get("/api/log/head").json()
    assert set(head) == {"rows", "head_hash", "time", "signature"} and head["rows"] >= 1
    assert client.get("/api/log/verify/head", params=head).json()["ok"] is True
    forged = client.get("/api/log/verify/head", params={**head, "rows": head["rows"] + 5}).json()
    assert forged["ok"] is False and "signature is not this console's" in forged["reason"]
    part = client.get("/api/log/verify/head", params={"rows": 3})
    assert part.status_code == 422 and [e["loc"][1] for e in part.json()["errors"]] == ["head_hash", "time",
                                                                                       "signature"]


def test_verify_reports_a_damaged_file_instead_of_failing(client):
    """64 bytes of one row's text flipped under the running console: 200 ok: false, not 500."""
    import sqlite3

    client.post("/api/gripper", json={"on": True}, headers=cmd("dmg"))
    path = client.app.state.console.log.path
    db = sqlite3.connect(path)
    rid, payload = db.execute("SELECT id, payload FROM log ORDER BY id DESC LIMIT 1").fetchone()
    flipped = bytes(b ^ 0xC0 for b in (payload * 64).encode()[:64])
    db.execute("UPDATE log SET payload = CAST(? AS TEXT) WHERE id = ?", (flipped, rid))
    db.commit()
    db.close()
    v = client.get("/api/log/verify")
    assert v.status_code == 200 and v.json()["ok"] is False
    assert v.json()["first_bad_id"] == rid and "not valid UTF-8" in v.json()["reason"]


@pytest.mark.shared_console
@pytest.mark.parametrize("url, body, loc, kind", [
    ("/api/scene/reset", {"seed": False}, ["body", "seed"], "int_type"),  # once seed 0
    ("/api/scene/reset", {"seed": "7"}, ["body", "seed"], "int_type"),
    ("/api/scene/reset", {"seed": 7.0}, ["body", "seed"], "int_type"),
    ("/api/task/holds", {"after_perceive": "1"}, ["body", "after_perceive"], "bool_type"),  # once true
    ("/api/task/holds", {"before_insert": 1}, ["body", "before_insert"], "bool_type"),
    ("/api/gripper", {"on": 0}, ["body", "on"], "bool_type"),
    ("/api/gripper", {"on": "true"}, ["body", "on"], "bool_type"),
    ("/api/base/move", {"v": "0.1", "omega": 0, "duration_s": 1}, ["body", "v"], "float_type"),
])
def test_command_bodies_take_their_types_strictly(client, url, body, loc, kind):
    r = client.post(url, json=body, headers=cmd("strict"))
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == loc and r.json()["errors"][0]["type"] == kind
    assert client.get("/api/task").json()["holds"] == {"after_perceive": False, "before_insert": False}


@pytest.mark.shared_console
def test_the_job_procedure_reads_the_served_sites_steps_and_names_what_is_wrong(client):
    r = client.get("/api/job/procedure", headers=AUTH)
    assert r.status_code == 200, r.text
    p = r.json()
    assert p["kind"] == "install" and p["site"] == "testbed" and p["manways"] == ["hot"]
    assert [s["action"] for s in p["steps"]] == ["PERCEIVE", "PLAN_BASE", "NAVIGATE", "PICK", "INSERT",
                                                 "ATTACH", "RETRACT"]
    full = client.get("/api/job/procedure", params={"kind": "full", "manway": ["hot"]}, headers=AUTH).json()
    assert len(full["steps"]) == 14 and full["steps"][-1]["action"] == "PLACE" and full["steps"][-1]["removal"]
    bad = client.get("/api/job/procedure", params={"manway": ["cold"]}, headers=AUTH)
    assert bad.status_code == 404 and "it has ['hot']" in bad.json()["detail"]
    assert client.get("/api/job/procedure", params={"kind": "repair"}, headers=AUTH).status_code == 422
    assert client.get("/api/job/procedure", params={"manway": ["hot", "hot"]}, headers=AUTH).status_code == 422
