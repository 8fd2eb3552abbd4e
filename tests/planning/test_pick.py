"""The pick: planned and verified from a base pose in front of the man-way, executed in the twin."""

import numpy as np
import pytest

from manway.planning.passage import HOME_Q
from manway.planning.pick import GRIP_FACE_C, LOOK_HEIGHT_M, grip_tcp_pose_w, locate_dam, nominal_face_w, plan_pick
from manway.planning.trajectory import execute
from manway.twin import constants as c
from manway.twin.errors import PlanningError
from manway.twin.scenario import Scenario
from manway.twin.transforms import planar

BASE_C = (-0.938, 0.002, np.deg2rad(5.5))  # the IRM's b_opt for the nominal layout


def at_work_pose(twin, base_c=BASE_C):
    comp = c.COMPARTMENT_NOMINAL_W
    t = planar(*comp) @ planar(*base_c)
    twin.reset(scenario=Scenario(seed=None, compartment_pose=comp,
                                 robot_start=(t[0, 3], t[1, 3], float(np.arctan2(t[1, 0], t[0, 0])))))
    twin.checker.sync(twin.model, twin.data)
    return planar(*comp) @ np.eye(4)


def run(twin, traj):
    dur = execute(twin, traj)
    twin.step(int(dur / c.TIMESTEP_S) + 100)


def test_grip_pose_sits_on_the_dam_face(twin):
    t_wc = at_work_pose(twin)
    pose = grip_tcp_pose_w(nominal_face_w(t_wc), 0.0)
    face, _ = twin.site_pose(c.SITE_DAM_GRIP)
    np.testing.assert_allclose(pose[:3, 3], face, atol=2e-4)
    assert pose[2, 2] == pytest.approx(-1.0)  # tool axis down
    np.testing.assert_allclose(GRIP_FACE_C[2], c.STAND_SIZE_M[2] + c.DAM_SIZE_M[2])


def test_planned_pick_seals_lifts_and_carries_the_dam(twin):
    t_wc = at_work_pose(twin)
    q0 = twin.state().q
    plan = plan_pick(twin.checker, twin.arm_base_transform(), nominal_face_w(t_wc), q0, HOME_Q)
    run(twin, plan.approach)
    assert not twin.state().sealed
    twin.gripper_on()
    run(twin, plan.descend)
    assert twin.state().sealed, twin.seal_check()
    run(twin, plan.lift)
    run(twin, plan.carry)
    twin.step(500)  # the servo settles with the 2.5 kg payload
    s = twin.state()
    assert s.dam_state == "held"
    np.testing.assert_allclose(s.q, HOME_Q, atol=2e-3)
    assert not twin.robot_contacts() or all(o.startswith("dam") or o.startswith("cup") for _, o, _ in
                                            twin.robot_contacts())


def test_pick_from_out_of_reach_is_refused(twin):
    at_work_pose(twin, base_c=(-2.5, 0.0, 0.0))
    with pytest.raises(PlanningError, match="no verified pick"):
        plan_pick(twin.checker, twin.arm_base_transform(), nominal_face_w(planar(*c.COMPARTMENT_NOMINAL_W)),
                  twin.state().q, HOME_Q)


def test_the_camera_locates_a_dam_placed_off_centre(twin):
    """The dam lies 1 cm off its nominal place: the camera finds its face to a few mm."""
    from manway.planning.ik import nearest_ik

    comp = c.COMPARTMENT_NOMINAL_W
    t = planar(*comp) @ planar(*BASE_C)
    twin.reset(scenario=Scenario(seed=None, compartment_pose=comp, dam_offset_m=(0.008, -0.006),
                                 robot_start=(t[0, 3], t[1, 3], float(np.arctan2(t[1, 0], t[0, 0])))))
    t_wc = planar(*comp)
    look = grip_tcp_pose_w(nominal_face_w(t_wc), LOOK_HEIGHT_M)
    q = nearest_ik(np.linalg.inv(twin.arm_base_transform()) @ look, twin.state().q)
    dur = twin.move_joints(q, 0.5)
    twin.step(int(dur / c.TIMESTEP_S) + 200)
    face = locate_dam(twin.render_rgbd().point_cloud("world"), nominal_face_w(t_wc))
    truth, _ = twin.site_pose(c.SITE_DAM_GRIP)
    assert np.linalg.norm(face[:2, 3] - truth[:2]) < 0.004
    assert abs(face[2, 3] - truth[2]) < 0.004
