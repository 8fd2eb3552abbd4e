"""The committed passage policy alone reaches fixed targets; its fallbacks are verified and named."""

import time

import numpy as np
import pytest

from manway.planning import passage as ps
from manway.planning.passage_motion import plan_passage_motion
from manway.planning.ppo_planner import PolicyPlanner
from manway.planning.reward import PLANE_X_M
from manway.planning.train_policy import POLICY_DIR, load_policy
from manway.planning.trajectory import verify

FIXED_UVW = np.array([[0.0, 0.0, 0.0], [0.03, 0.03, 0.01], [-0.03, 0.03, 0.03],
                      [0.03, -0.03, 0.02], [-0.03, -0.03, 0.0]])


@pytest.fixture(scope="module")
def planner():
    policy, cfg = load_policy("passage_dagger")
    return PolicyPlanner(policy, cfg, final_approach=False)


def test_the_committed_policy_alone_reaches_five_fixed_targets_collision_free(planner):
    """Its own frames only (no final approach, no planner): within 10 mm and 3 deg, no
    collision at its 15 mm margin, and the path verifies at 10 mm through the man-way."""
    scene = planner.scene
    ck = scene.checker(0.010)
    for uvw in FIXED_UVW:
        target = ps.TARGET_SITE_C + uvw @ ps.region_axes()
        ro = planner.rollout(target)
        assert not ro.collided and ro.passed
        own = planner.policy_path(ro)
        assert own is not None, f"closest {ro.dists.min() * 1000:.1f} mm"
        tr = verify(own[0], ck)  # raises VerificationError on any collision within 10 mm
        pts, rot = scene.points_and_tool_c(tr.qs[-1:])
        assert np.linalg.norm(pts[0, 2] - target) < ps.SUCCESS_RADIUS_M
        assert ro.angles[own[2]] < ps.SUCCESS_ANGLE_DEG
        tcp = scene.tcp_c(tr.qs)
        assert tcp[0, 0] < PLANE_X_M < tcp[-1, 0]  # from outside, through the man-way plane
        assert planner.plan(target).method == "policy"


def test_the_fast_rollout_takes_the_batched_cores_frames(planner):
    """The single-copy rollout and the batched core step alike; they differ only by the
    float32 rounding of the network's matrix-vector and matrix-matrix products."""
    for uvw in FIXED_UVW[1:3]:
        target = ps.TARGET_SITE_C + uvw @ ps.region_axes()
        fast, core = planner.rollout(target), planner._rollout_core(target)
        assert len(fast.qs) == len(core.qs) and fast.collided == core.collided and fast.passed == core.passed
        np.testing.assert_allclose(fast.qs, core.qs, atol=1e-5)
        np.testing.assert_allclose(fast.tcp, core.tcp, atol=1e-5)
        np.testing.assert_allclose(fast.angles, core.angles, atol=1e-3)


def test_a_policy_that_collides_hands_over_to_a_verified_planner_and_says_so():
    """ppo_no_waypoint collides within a few frames: neither its own path nor the final
    approach exists, so the windowed RRTConnect carries the dam, verified."""
    policy, cfg = load_policy("ppo_no_waypoint")
    planner = PolicyPlanner(policy, cfg)
    ck = planner.scene.checker(0.010)
    mo = plan_passage_motion(planner, ck, ps.TARGET_SITE_C, fallback_budget_s=30.0, seed=1)
    assert mo.rollout.collided
    assert mo.method_used == "rrtconnect"
    assert [t["method"] for t in mo.tries] == ["policy", "final_approach", "rrtconnect"]
    assert [t["ok"] for t in mo.tries] == [False, False, True]
    assert "collided" in mo.tries[0]["reason"]
    # no path to verify for the first two; the time verifying RRTConnect's is the motion's
    assert "verify_s" not in mo.tries[0] and "verify_s" not in mo.tries[1]
    assert mo.verify_s == mo.tries[2]["verify_s"] > 0.0
    assert np.linalg.norm(planner.scene.tcp_c(mo.trajectory.qs[-1])[0] - ps.TARGET_SITE_C) < 1e-6


def test_the_motion_records_the_verification_of_the_path_it_returns_apart_from_planning(planner):
    """``verify_s`` is the time of the returned path's own verification: a part of the plan's
    wall time that ``planning_s`` leaves out, the same as its try's ``verify_s``."""
    ck = planner.scene.checker(0.010)
    t0 = time.perf_counter()
    mo = plan_passage_motion(planner, ck, ps.TARGET_SITE_C)
    wall = time.perf_counter() - t0
    assert mo.method_used == "policy" and [t["method"] for t in mo.tries] == ["policy"]
    assert mo.verify_s == mo.tries[-1]["verify_s"] > 0.0
    assert mo.planning_s + mo.verify_s <= wall


def test_a_policy_trained_against_the_old_collision_model_is_refused(tmp_path):
    """A policy whose record predates the held-dam fix must not be loaded (its paths hit the rim)."""
    import json
    import shutil

    from manway.planning.train_policy import COLLISION_MODEL
    from manway.twin.errors import StateError

    for ext in (".pt", ".json"):
        shutil.copy(POLICY_DIR / f"passage_dagger{ext}", tmp_path / f"p{ext}")
    meta = json.loads((tmp_path / "p.json").read_text())
    meta.pop("collision_model", None)
    (tmp_path / "p.json").write_text(json.dumps(meta))
    with pytest.raises(StateError, match="collision model 1"):
        load_policy("p", tmp_path)
    meta["collision_model"] = COLLISION_MODEL
    (tmp_path / "p.json").write_text(json.dumps(meta))
    load_policy("p", tmp_path)  # the same weights with a current record load


def test_the_single_observation_actor_is_the_batch_actors_clipped_mean(planner):
    """NumpyActor.single (the rollout's per-frame pass, buffers reused) gives the batch
    pass's actions clipped to [-1, 1], frame after frame."""
    from manway.planning.env import GOAL_OBS_DIM

    rng = np.random.default_rng(4)
    act, out = planner.actor.single(), np.empty(6)
    obs = rng.normal(0.0, 0.5, (20, GOAL_OBS_DIM)).astype(np.float32)
    want = np.clip(planner.actor(obs), -1.0, 1.0)
    assert np.any(np.abs(planner.actor(obs)) > 1.0) and np.any(np.abs(want) < 0.9)  # both regimes seen
    for o, w in zip(obs, want, strict=True):
        act(o, out)
        np.testing.assert_allclose(out, w, atol=1e-5)


@pytest.fixture(scope="module")
def close_planner():
    """The planner as INSERT runs it: the policy stops within 3 mm / 1 deg."""
    policy, cfg = load_policy("passage_dagger")
    return PolicyPlanner(policy, cfg, stop_radius_m=0.003, stop_angle_deg=1.0)


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.5), (0.0, 0.010, 0.0), (0.005, 0.0, 0.5)])
def test_given_the_robots_actual_frame_the_policy_reaches_where_the_nominal_frame_misses(close_planner, offset):
    """The base off the policy's pose (along, left [m], yaw [deg] in its own frame): the
    same policy planned in the training pose's frame ends off the target as the robot
    really stands; planned for the base where it stands (set_base), the policy alone ends
    within 3 mm / 1 deg of it, and the base pose goes back to the training pose after."""
    from manway.twin.transforms import planar, planar_of

    planner = close_planner
    base = planar_of(planar(*ps.BASE_POSE_C) @ planar(offset[0], offset[1], np.radians(offset[2])))
    actual = ps.PassageScene.nominal(tuple(base))
    target = ps.TARGET_SITE_C
    nominal = planner.rollout(target)
    off = np.linalg.norm(actual.tcp_c(nominal.qs[-1:])[0] - target)
    assert off > 0.004  # in the nominal frame: beyond the seating tolerance as the robot stands
    planner.set_base(base)
    try:
        np.testing.assert_allclose(planner.base_pose_c, base)
        ro = planner.rollout(target)
        own = planner.policy_path(ro, 0.003, 1.0)
        assert own is not None, f"closest {ro.dists.min() * 1000:.1f} mm"
        pts, rot = actual.points_and_tool_c(own[0][-1:])
        assert np.linalg.norm(pts[0, 2] - target) < 0.003
    finally:
        planner.set_base(ps.BASE_POSE_C)
    np.testing.assert_allclose(planner.core.checker.data.qpos[planner.core.checker.ids.base_qpos],
                               ps.PassageScene.nominal().base_pose_world())


def test_the_rollout_runs_on_the_plant_model_and_goes_back_to_the_design(close_planner):
    """set_plant: the policy rolled out against the as-built model INSERT verifies on, at the
    verification's margin; through a measured 0.36 m man-way (opening shrunk further by its
    2 sigma) the policy's own path touches the model and stops there, through the design's
    and a measured 0.40 m one it reaches the target (the training's 15 mm on the plant model
    stacked two margins), and None puts the design and the training's margin back."""
    from manway.bench.insert_bench import plant_for
    from manway.planning.ppo_planner import PLANT_ROLLOUT_MARGIN_M

    planner, target = close_planner, ps.TARGET_SITE_C
    ck = planner.core.checker
    design = planner.rollout(target)
    assert not design.collided and design.dists.min() < 0.003
    try:
        planner.set_plant(plant_for(0.36))
        assert ck.plant is not None and ck.margin_m == PLANT_ROLLOUT_MARGIN_M
        narrow = planner.rollout(target)
        assert narrow.collided and narrow.dists.min() > 0.01
        planner.set_plant(plant_for(0.40))
        assert not planner.rollout(target).collided
    finally:
        planner.set_plant(None)
    assert ck.plant is None and ck.margin_m == planner.core.cfg.margin_m
    again = planner.rollout(target)
    np.testing.assert_allclose(again.qs, design.qs)


def test_the_rrtconnect_fallback_finds_the_same_path_however_busy_the_process_is():
    """Issue #26's intermittent segment-2 INSERT: seat 1's target lies outside the policy's
    region, so its passage is RRTConnect's alone, and a search bounded by wall time (5 s,
    in the console beside the sim loop's thread on a loaded host: 5.6 s in a passing run)
    sometimes ended without an exact path ('no exact path in 5 s (Approximate solution)').
    Bounded by its validity queries and simplified to the end, a seed gives one path
    whatever else the process does: here two threads busy on the interpreter (as the sim
    loop and the web server are in a console) during the second plan. With the 5 s wall
    budget the busy plan found no exact path (the CI's failure, reproduced)."""
    import threading

    policy, cfg = load_policy("ppo_no_waypoint")  # collides within a few frames: RRTConnect's passage
    planner = PolicyPlanner(policy, cfg)
    ck = planner.scene.checker(0.010)
    quiet = plan_passage_motion(planner, ck, ps.TARGET_SITE_C, seed=3)
    stop = threading.Event()

    def busy():
        x = 0
        while not stop.is_set():
            x += 1

    hogs = [threading.Thread(target=busy, daemon=True) for _ in range(2)]
    for h in hogs:
        h.start()
    try:
        loaded = plan_passage_motion(planner, ck, ps.TARGET_SITE_C, seed=3)
    finally:
        stop.set()
        for h in hogs:
            h.join()
    assert quiet.method_used == loaded.method_used == "rrtconnect"
    np.testing.assert_array_equal(quiet.trajectory.qs, loaded.trajectory.qs)
