"""Navigation of the base in the real twin: planning, localisation, tracking, alignment."""

from __future__ import annotations

import numpy as np
import pytest

from manway.planning.irm import world_base_pose
from manway.planning.navigation import AbsoluteFix, FloorMap, Footprint, Localiser, Navigator, check_goal, plan_path
from manway.twin.errors import InvalidInputError, PlanningError, StateError
from manway.twin.transforms import wrap_angle

B_C = np.array([-0.94, 0.0, np.deg2rad(5.0)])  # a placement in front of the man-way (C)


def _comp(twin) -> np.ndarray:
    t = twin.compartment_transform()
    return np.array([t[0, 3], t[1, 3], np.arctan2(t[1, 0], t[0, 0])])


def test_navigation_reaches_its_goal_and_stays(twin):
    twin.reset(seed=5)
    twin.slip = 0.04  # the odometry drifts; the fixes must bound it
    comp = _comp(twin)
    goal = world_base_pose(comp, B_C)
    start = twin.base_pose()
    res = Navigator(twin).drive_to(goal, comp)
    assert np.linalg.norm(start[:2] - goal[:2]) > 1.5  # a real drive
    assert res.translation_error_m < 0.01
    assert res.yaw_error_deg < 0.5
    assert res.contacts == []
    assert np.allclose(twin.base_pose(), res.final_pose)
    # the odometry alone would be off by centimetres (slip); the fused estimate is not
    assert np.linalg.norm(twin.odometry()[:2] - res.final_pose[:2]) > 0.03
    assert np.linalg.norm(res.estimate[:2] - res.final_pose[:2]) < 0.006
    # the base then stays where it is, also while the arm moves fast
    q = twin.state().q
    dur = twin.move_joints(q + np.deg2rad([60, -20, -30, 40, 30, 90]), 1.0)
    twin.step(int(dur / 0.002) + 100)
    assert np.linalg.norm(twin.base_pose()[:2] - res.final_pose[:2]) < 1e-3
    assert abs(float(wrap_angle(twin.base_pose()[2] - res.final_pose[2]))) < np.deg2rad(0.05)


def test_goal_inside_an_obstacle_is_refused(twin):
    twin.reset(seed=2)
    comp = _comp(twin)
    before = twin.base_pose()
    inside = world_base_pose(comp, [0.5, 0.0, 0.0])  # in the chamber
    with pytest.raises(PlanningError, match="inside .* compartment"):
        Navigator(twin).drive_to(inside, comp)
    stand = world_base_pose(comp, [-0.45, -0.8, 0.0])  # on the dam stand
    with pytest.raises(PlanningError, match="dam stand"):
        Navigator(twin).drive_to(stand, comp)
    assert np.allclose(twin.base_pose(), before)  # nothing moved
    fp = Footprint()
    with pytest.raises(PlanningError, match="within"):
        check_goal(world_base_pose(comp, [-0.43, 0.0, 0.0]), FloorMap.from_compartment(comp), fp, 0.05)


def test_a_goal_off_the_site_floor_is_refused_before_anything_is_planned(twin):
    """x = 1e6 m grew an A* grid by ~60 MB/s; now it is bad input, refused at once."""
    import time

    comp = _comp(twin)
    before = twin.base_pose()
    t0 = time.perf_counter()
    with pytest.raises(InvalidInputError, match=r"goal \(1000000.000 m, 0.000 m in W\) lies outside the site's "
                                                r"floor: x in \[-5, 1.5\] m and y in \[-3, 3\] m in C expected"):
        Navigator(twin).drive_to(np.array([1e6, 0.0, 0.0]), comp)
    assert time.perf_counter() - t0 < 1.0 and np.allclose(twin.base_pose(), before)


def test_path_planning_is_bounded_in_cells_and_cancellable(twin):
    comp = _comp(twin)
    floor = FloorMap.from_compartment(comp)
    fp = Footprint()
    goal = world_base_pose(comp, B_C)
    far = np.array([-3000.0, 0.0, 0.0])  # a start no drive could have reached: the grid is not built
    with pytest.raises(PlanningError, match=r"would have \d+ cells of 0.05 m; at most 1000000"):
        plan_path(far, goal, floor, fp)
    polls = []

    def stop_now() -> bool:
        polls.append(1)
        return True
    with pytest.raises(StateError, match="the path planning was cancelled"):
        plan_path(np.array([-5.0, 0.0, 0.0]), goal, floor, fp, resolution_m=0.01, cancelled=stop_now)
    assert len(polls) == 1  # at the first poll, after 512 expansions
    with pytest.raises(PlanningError, match="no path found within 0 s of search"):
        plan_path(np.array([-5.0, 0.0, 0.0]), goal, floor, fp, resolution_m=0.01, time_limit_s=0.0)


def test_path_keeps_the_footprint_clear(twin):
    twin.reset(seed=7)
    comp = _comp(twin)
    floor = FloorMap.from_compartment(comp)
    fp = Footprint.with_arm(twin.checker, twin.state().q)
    assert fp.front > 0.6  # the arm at home overhangs the base's front
    goal = world_base_pose(comp, B_C)
    path = plan_path(twin.base_pose(), goal, floor, fp, checker=twin.checker, q_arm=twin.state().q)
    assert np.allclose(path.waypoints[-1], goal)
    wp = path.waypoints
    for k in range(1, len(wp)):
        for s in np.linspace(0, 1, 20):
            p = np.array([*(wp[k - 1, :2] + s * (wp[k, :2] - wp[k - 1, :2])), wp[k, 2]])
            assert floor.footprint_gap(p, fp)[0] >= 0.05 - 1e-9


def test_fix_noise_and_localiser_fusion(rng):
    fix = AbsoluteFix(sigma_xy_m=0.005, sigma_yaw_deg=0.2, rng=rng)
    z = np.array([fix.measure(np.zeros(3)) for _ in range(4000)])
    assert np.allclose(z.std(axis=0), [0.005, 0.005, np.deg2rad(0.2)], rtol=0.08)
    assert np.all(np.abs(z.mean(axis=0)) < 3e-4)
    # odometry that over-reports a straight 2 m drive by 5 % is pulled back by the fixes
    truth = np.zeros(3)
    loc = Localiser(truth, truth, fix.sigma)
    for k in range(1, 201):
        truth = np.array([0.01 * k, 0.0, 0.0])
        loc.predict(np.array([0.0105 * k, 0.0, 0.0]))
        if k % 5 == 0:
            loc.correct(fix.measure(truth))
    assert abs(loc.x[0] - truth[0]) < 0.01 < abs(0.0105 * 200 - truth[0])
    assert abs(float(wrap_angle(loc.x[2]))) < np.deg2rad(0.5)


def test_drives_around_the_dam_stand(twin):
    """From beside the compartment, with the stand in the way, the path detours around it."""
    import mujoco

    twin.reset(seed=7)
    comp = _comp(twin)
    start = world_base_pose(comp, [-0.2, -2.2, np.pi / 2])  # the stand lies between start and goal
    twin.data.qpos[twin.ids.base_qpos] = start
    mujoco.mj_forward(twin.model, twin.data)
    goal = world_base_pose(comp, B_C)
    floor = FloorMap.from_compartment(comp)
    straight = np.linspace(start[:2], goal[:2], 50)
    assert floor.clearance(straight).min() < 0.3  # the straight line passes the stand
    res = Navigator(twin).drive_to(goal, comp)
    assert len(res.path.waypoints) > 3
    assert res.translation_error_m < 0.01 and res.yaw_error_deg < 0.5
    assert res.contacts == []
