"""The services a script calls on their own (perception, IRM, navigation), the timed
trajectory, the layers' data and the event stream: happy paths and bad input, against the
real app, twin, network, IRM search and navigator."""

import threading
import time

import numpy as np
import pytest

from manway.planning.passage import BASE_POSE_C
from tests.server.conftest import AUTH, HOME_Q, cmd, wait_state, wait_still


def test_keyframes_come_from_the_model(client):
    k = client.get("/api/keyframes").json()
    assert set(k) == {"home", "stow", "perceive", "camera_check"} and k["home"] == pytest.approx(HOME_Q)


@pytest.mark.slow
def test_perception_estimate_from_the_perceive_keyframe(client):
    if not client.get("/api/components").json()["perception"]["available"]:
        pytest.skip("no perception component")
    q = client.get("/api/keyframes").json()["perceive"]
    assert client.post("/api/arm/move", json={"q": q}, headers=cmd("look")).status_code == 200
    wait_still(client)
    r = client.post("/api/perception/estimate", json={"method": "hybrid", "frames": 2}, headers=AUTH)
    assert r.status_code == 200, r.text
    est = r.json()
    assert est["found"] and est["reason"] == "ok" and est["method"] == "hybrid" and est["frames"] == 2
    assert est["compartment_w"]["frame"] == "world" and est["pose_w"]["frame"] == "world"
    assert est["error_vs_twin_m"] < 0.05 and est["yaw_error_vs_twin_deg"] < 2.0
    assert 0.7 <= est["fitness"] <= 1.0 and {"dope", "pnp", "icp", "total"} <= set(est["timing_ms"])
    assert client.get("/api/task").json()["state"] == "IDLE"  # nothing of the task changed


@pytest.mark.shared_console
@pytest.mark.parametrize("body, loc", [
    ({"frames": 0}, ["body", "frames"]),
    ({"frames": 17}, ["body", "frames"]),
    ({"method": "magic"}, ["body", "method"]),
    ({"frame": 1}, ["body", "frame"]),
])
def test_perception_estimate_bad_input_is_422(client, body, loc):
    r = client.post("/api/perception/estimate", json=body, headers=AUTH)
    assert r.status_code == 422 and r.json()["error"] == "validation" and r.json()["errors"][0]["loc"] == loc


def test_irm_compute_map_and_png(client):
    before = client.get("/api/irm/map")
    assert before.status_code == 404 and before.json()["detail"].startswith("no IRM map yet")
    r = client.post("/api/irm/compute", json={}, headers=AUTH)
    assert r.status_code == 200, r.text
    out = r.json()
    b = out["b_opt_c"]
    assert b["frame"] == "compartment" and out["p_star_w"] is None  # no PERCEIVE in this run
    assert (b["x_m"], b["y_m"], np.radians(b["yaw_deg"])) == pytest.approx(BASE_POSE_C, abs=2e-3)
    assert out["grid"]["nx"] == 50 and out["stats"]["poses_evaluated"] == 50 * 50 * 361
    assert 0 < out["scores"]["feasible_share"] < 1 and out["feasibility"] == pytest.approx(1.0)
    assert len(out["q_opt"]) >= 1 and len(out["q_opt"][0]) == 6
    m = client.get("/api/irm/map").json()
    assert len(m["cells"]) == 2500 and m["cells"][0]["x_w_m"] is None and m["b_opt_c"] == b
    png = client.get("/api/irm/map.png")
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    assert png.content[:8] == b"\x89PNG\r\n\x1a\n"


def test_irm_compute_on_a_small_grid_is_searched_for_that_grid(client):
    grid = {"x_m": [-1.0, -0.9], "y_m": [-0.05, 0.05], "nx": 6, "ny": 6, "yaw_deg": [0.0, 10.0], "yaw_step_deg": 2.0}
    r = client.post("/api/irm/compute", json={"grid": grid}, headers=AUTH)
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["cached"] is False and out["stats"]["poses_evaluated"] == 6 * 6 * 6
    b = out["b_opt_c"]
    assert -1.0 <= b["x_m"] <= -0.9 and -0.05 <= b["y_m"] <= 0.05 and 0.0 <= b["yaw_deg"] <= 10.0
    assert len(client.get("/api/irm/map").json()["cells"]) == 36  # the map is the last search's


@pytest.mark.shared_console
@pytest.mark.parametrize("body, detail", [
    ({"grid": {"nx": 1}}, "body.grid.nx: Input should be greater than or equal to 2"),
    ({"grid": {"yaw_step_deg": 0.01}}, "body.grid.yaw_step_deg: Input should be greater than or equal to 0.1"),
    ({"grid": {"x_m": [-0.7, -0.9]}}, "grid.x_m must be (low, high) with low < high, got [-0.7, -0.9]"),
    ({"grid": {"yaw_deg": [-200, 0]}}, "grid.yaw_deg must lie within [-180, 180], got [-200.0, 0.0]"),
    ({"grid": {"yaw_deg": [170, 500]}}, "grid.yaw_deg must lie within [-180, 180], got [170.0, 500.0]"),
    ({"grid": {"nx": 200, "ny": 200}}, "the grid has 14440000 base poses; at most 2000000"),
    ({"target_c": {"frame": "world", "position_m": [0, 0, 1], "quat_wxyz": [1, 0, 0, 0]}},
     "target_c must be in the compartment frame, got frame 'world'"),
])
def test_irm_compute_bad_input_is_422_naming_what_was_expected(client, body, detail):
    r = client.post("/api/irm/compute", json=body, headers=AUTH)
    assert r.status_code == 422 and detail in r.json()["detail"], r.json()


def test_navigation_goto_a_pose_in_c_drives_there(client):
    goal = {"frame": "compartment", "x_m": BASE_POSE_C[0], "y_m": BASE_POSE_C[1],
            "yaw_deg": float(np.degrees(BASE_POSE_C[2]))}
    missing = client.post("/api/navigation/goto", json={"goal": goal}, headers=AUTH)
    assert missing.status_code == 422 and missing.json()["errors"][0]["loc"] == ["header", "Idempotency-Key"]
    r = client.post("/api/navigation/goto", json={"goal": goal}, headers=cmd("go"))
    assert r.status_code == 200, r.text
    d = r.json()
    assert d["goal_w"]["frame"] == "world" and d["contacts"] == 0
    assert d["translation_error_m"] < 0.02 and d["yaw_error_deg"] < 1.0 and d["path_length_m"] > 1.0
    s = client.get("/api/state").json()["base_pose_w"]
    assert (s["x_m"], s["y_m"]) == pytest.approx((d["final_pose_w"]["x_m"], d["final_pose_w"]["y_m"]), abs=0.01)
    again = client.post("/api/navigation/goto", json={"goal": goal}, headers=cmd("go"))
    assert again.json() == d and again.headers["idempotency-replayed"] == "true"  # a retry drives once


def test_navigation_goto_refuses_a_goal_in_the_wall_and_while_e_stopped(client):
    wall = {"frame": "compartment", "x_m": 0.1, "y_m": 0.0, "yaw_deg": 0.0}
    r = client.post("/api/navigation/goto", json={"goal": wall}, headers=cmd("wall"))
    assert r.status_code == 422 and r.json()["error"] == "planning", r.json()
    bad = client.post("/api/navigation/goto", json={"goal": {**wall, "yaw_deg": 200}}, headers=cmd("yaw"))
    assert bad.status_code == 422 and bad.json()["errors"][0]["loc"] == ["body", "goal", "yaw_deg"]
    client.post("/api/estop", headers=AUTH)
    r = client.post("/api/navigation/goto", json={"goal": {**wall, "x_m": -1.5}}, headers=cmd("stopped"))
    assert r.status_code == 409 and r.json()["detail"] == "cannot drive the base: the console is e-stopped; reset first"
    assert client.get("/api/state").json()["base_twist"] == {"v_m_s": 0.0, "omega_rad_s": 0.0}


def test_a_run_has_a_timed_trajectory(sweep_client):
    c = sweep_client
    t = c.post("/api/task/step", params={"wait": True}, headers=cmd("traj-step")).json()
    assert t["state"] == "PERCEIVE" and not t["busy"]
    tr = c.get(f"/api/runs/{t['run_id']}/trajectory").json()
    s = tr["samples"]
    assert tr["period_s"] == 0.05 and len(s) >= 10 and {x["phase"] for x in s} == {"PERCEIVE"}
    times = [x["t_s"] for x in s]
    assert all(b > a for a, b in zip(times, times[1:], strict=False))
    assert max(x["q"][0] for x in s) == pytest.approx(0.25, abs=0.02)  # the sweep's move away and back
    assert s[0]["base_w"]["frame"] == "world" and len(s[0]["tcp_w_m"]) == 3
    nf = c.get("/api/runs/99/trajectory")
    assert nf.status_code == 404 and nf.json()["detail"] == "no run with id 99"


def test_the_layers_data_are_plain_reads(client):
    layers = client.get("/api/layers").json()
    assert [x["name"] for x in layers] == ["depth cloud", "IRM heat map", "planned path", "executed path"]
    cloud = client.get("/api/layers/depth-cloud", params={"stride": 16}).json()
    assert cloud["frame"] == "world" and len(cloud["points_m"]) > 500 and len(cloud["points_m"][0]) == 3
    assert client.get("/api/layers/depth-cloud", params={"stride": 1}).status_code == 422
    p = client.get("/api/layers/paths").json()
    assert p["planned_tcp_w_m"] == [] and p["executed_tcp_w_m"] == [] and len(p["waypoint_w_m"]) == 3


def test_a_script_waits_on_the_event_stream(sweep_client):
    c = sweep_client
    first = c.get("/api/events").json()
    c.post("/api/task/holds", json={"after_perceive": True}, headers=AUTH)
    c.post("/api/task/run", headers=AUTH)
    wait_state(c, lambda t: t["hold"] is not None)
    ev = c.get("/api/events", params={"after": first["last_seq"]}).json()
    kinds = [(e["type"], e.get("to_state") or e.get("phase") or e.get("point")) for e in ev["events"]]
    assert kinds == [("state", "PERCEIVE"), ("result", "PERCEIVE"), ("hold", "after PERCEIVE"), ("state", "HOLD")]
    threading.Timer(0.3, lambda: c.post("/api/task/refuse", headers=AUTH)).start()
    t0 = time.monotonic()
    later = c.get("/api/events", params={"after": ev["last_seq"], "timeout_s": 10}).json()
    assert time.monotonic() - t0 < 5  # answered when the event came, not at the timeout
    assert later["events"][0]["type"] == "decision" and later["events"][0]["decision"] == "refuse"
    none = c.get("/api/events", params={"after": 10**6, "timeout_s": 0.2}).json()
    assert none["events"] == [] and c.get("/api/events", params={"timeout_s": 61}).status_code == 422
    huge = c.get("/api/events", params={"after": 2**64 + 1})  # was 200: any integer passed
    assert huge.status_code == 422 and huge.json()["errors"][0]["loc"] == ["query", "after"], huge.json()
    assert "less than or equal to 9007199254740992" in huge.json()["detail"]
