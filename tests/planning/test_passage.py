"""The passage task's fixed facts: the base pose is the IRM's b_opt, and the task is
feasible there (home free, every target of the region has a collision-free IK solution)."""

import json

import numpy as np
import pytest

from manway.planning import passage as ps
from manway.planning.irm import BaseGrid, cached_search, target_in_compartment
from manway.planning.train_policy import POLICY_DIR, check_base_pose
from manway.twin.errors import StateError


def test_base_pose_is_the_irm_b_opt(twin):
    # the search PLAN_BASE runs (the console's 10 mm margin, the default grid); the result
    # is in C, so it holds for every layout
    assert twin.checker.margin_m == pytest.approx(0.01)
    res = cached_search(twin.checker, target_in_compartment(twin))
    g = BaseGrid()
    b = np.asarray(ps.BASE_POSE_C)
    assert abs(b[0] - res.b_opt[0]) <= g.dx + 1e-9
    assert abs(b[1] - res.b_opt[1]) <= g.dy + 1e-9
    assert abs(np.rad2deg(b[2] - res.b_opt[2])) <= g.yaw_step_deg + 1e-9


def test_home_and_every_region_target_are_feasible_at_the_base_pose():
    scene = ps.PassageScene.nominal()
    ck = scene.checker(0.015, holding=True)  # the training margin (verification uses 10 mm)
    assert not ck.in_collision(ps.HOME_Q)[0]
    ax = ps.region_axes()
    corners = np.array([[u, v, w] for u in (-1, 1) for v in (-1, 1) for w in (0, 1)], float)
    uvw = corners * [ps.REGION_UV_M, ps.REGION_UV_M, 1.0]
    uvw[:, 2] = np.where(corners[:, 2] > 0, ps.REGION_W_M[1], ps.REGION_W_M[0])
    targets = np.concatenate([ps.TARGET_SITE_C + uvw @ ax, ps.sample_targets(np.random.default_rng(3), 40)])
    for p in targets:
        q = ps.goal_configuration(scene, ck, p)  # raises PlanningError if none
        assert np.linalg.norm(scene.tcp_c(q)[0] - p) < 1e-6
        assert ck.clearance(q[None])[0] > 0.02


@pytest.mark.parametrize("name", ["ppo_waypoint", "ppo_waypoint_paper", "ppo_no_waypoint"])
def test_committed_policies_were_trained_at_the_base_pose(name):
    path = POLICY_DIR / f"{name}.json"
    if not path.exists():
        pytest.skip(f"no committed {name}")
    meta = json.loads(path.read_text())
    check_base_pose(name, meta)  # raises StateError otherwise
    with pytest.raises(StateError, match="retrain"):
        check_base_pose(name, {**meta, "base_pose_c": [-0.90, 0.0, 0.0]})
    with pytest.raises(StateError):
        check_base_pose(name, {k: v for k, v in meta.items() if k != "base_pose_c"})


def test_the_grasp_moves_the_tcp_target_so_that_the_dam_lands_on_its_attach_pose():
    from manway.twin.transforms import quat_to_mat

    assert ps.grasp_target_c() == pytest.approx(ps.TARGET_SITE_C)
    g = ps.NOMINAL_GRASP_M + [0.0005, -0.001, 0.004]  # the cups sealed 4 mm short of the face
    tcp = ps.grasp_target_c(g)
    rot = quat_to_mat(ps.TARGET_QUAT_C)
    assert ps.dam_error(tcp, rot, g) == pytest.approx((0.0, 0.0), abs=1e-5)  # arccos near 1: 1e-6 deg
    err_m, _ = ps.dam_error(ps.TARGET_SITE_C, rot, g)  # aiming the TCP instead misses by the grasp's offset
    assert err_m == pytest.approx(np.linalg.norm([0.0005, -0.001, 0.004]))
