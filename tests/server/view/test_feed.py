"""The 3D view's feed while the whole task runs: it must never disturb the task.

The feed once measured the live rim clearance with the motion's own collision checker from
its thread; a clearance query widens that checker's margins, so INSERT's verification
refused sound paths ("collides within 0.01 m: []") and MuJoCo crashed, but only with the
view open. Here the real task runs with the real viewer and feed."""

import time

import pytest

from manway.server.api.main import create_app
from tests.server.conftest import client_for, cmd, free_port, settings, wait_state


@pytest.mark.slow
def test_the_whole_task_reaches_done_with_the_view_open_and_fills_table4(tmp_path):
    app = create_app(settings(tmp_path, viewer=True, viser_port=free_port(), seed=5))
    with client_for(app) as c:
        feed = app.state.viewer_feed
        for k in range(2):
            if k:
                c.post("/api/reset", headers=cmd("reset"))
                c.post("/api/scene/reset", json={"seed": 5}, headers=cmd("scene"))
            c.post("/api/task/run", headers=cmd(f"run{k}"))
            seen_insert = False
            t0 = time.time()
            while time.time() - t0 < 600:  # a safety bound, not a timing goal (two cores under load)
                t = c.get("/api/task").json()
                seen_insert |= t["state"] == "INSERT"
                if t["state"] in ("DONE", "FAULT", "ESTOP"):
                    break
                time.sleep(0.01)
            assert t["state"] == "DONE", t["fault_reason"]
            assert seen_insert
            r = t["results"]  # Table 4's quantities of this run, in its results
            for phase in ("PERCEIVE", "NAVIGATE"):
                rate = r[phase]["error_rate_pct"]
                assert 0 <= rate["translation_pct"] < 5 and 0 <= rate["orientation_pct"] < 50, (phase, rate)
            assert r["INSERT"]["verification"]["collision_free"] is True
        t4 = c.get("/api/metrics").json()["table4"]
        assert t4["task_success"] == [2, 2] and t4["trajectory_success"] == [2, 2]
        assert 0 <= t4["perception_translation_pct"] < 5 and 0 <= t4["navigation_translation_pct"] < 5
        # the clearance was measured during INSERT with a checker of its own, not the motion's
        watch, motion = app.state.console.clearance, app.state.console.motion
        assert watch._checker is not None and watch._checker is not motion.checker
        assert watch._checker.model is not motion.checker.model
        assert feed._executed  # the executed path was drawn
        assert wait_state(c, lambda t: t["state"] == "DONE")
