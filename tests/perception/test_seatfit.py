"""The seat measured at close range (perception.seatfit) on real close-range D435i renders of
the twin: the arm where ATTACH looks from (80 mm back off the attach pose), no dam in the
gripper (it lies on its stand), so the whole plate is in view."""

import mujoco
import numpy as np
import pytest

from manway.perception.seatfit import fit_seat
from manway.planning import passage as ps
from manway.planning.ik_numeric import solve_ik_numeric
from manway.twin import constants as c
from manway.twin.errors import NotFoundError
from manway.twin.scenario import Scenario
from manway.twin.transforms import planar, quat_to_mat


@pytest.fixture
def look(twin):
    """A close-range frame from 80 mm back off the attach pose, and the seat's true pose in
    the depth camera's frame."""
    comp = c.COMPARTMENT_NOMINAL_W
    t = planar(*comp) @ planar(*ps.BASE_POSE_C)
    twin.reset(scenario=Scenario(seed=None, compartment_pose=comp,
                                 robot_start=(t[0, 3], t[1, 3], float(np.arctan2(t[1, 0], t[0, 0])))))
    scene = ps.PassageScene.at(twin.compartment_transform(), ps.BASE_POSE_C)
    pose = scene.target_pose_arm(ps.TARGET_SITE_C)
    pose[:3, 3] -= pose[:3, 2] * 0.08
    q = solve_ik_numeric(pose, ps.GOAL_SEED_Q)
    assert q is not None
    twin.data.qpos[twin.ids.arm_qpos] = q
    mujoco.mj_forward(twin.model, twin.data)
    frame = twin.render_close()
    sb = twin.ids.seat_body
    seat_w = np.eye(4)
    seat_w[:3, :3], seat_w[:3, 3] = twin.data.xmat[sb].reshape(3, 3), twin.data.xpos[sb]
    return frame, np.linalg.inv(frame.t_world_depth) @ seat_w


def _off(t_cam_seat: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, float]:
    d = np.linalg.inv(truth) @ t_cam_seat
    return d[:3, 3], float(np.degrees(np.arccos(np.clip((np.trace(d[:3, :3]) - 1) / 2, -1, 1))))


def test_the_seat_is_measured_within_a_millimetre_from_a_prior_several_off(look):
    frame, truth = look
    assert c.CLOSE_DEPTH_RANGE_M[0] < np.median(frame.depth[frame.depth > 0]) < 0.3  # nearer than the 0.3 m mode
    prior = truth.copy()
    turn = quat_to_mat(np.array([np.cos(np.radians(0.25)), 0.0, 0.0, np.sin(np.radians(0.25))]))
    prior[:3, :3] = prior[:3, :3] @ turn  # 0.5 deg about the normal
    prior[:3, 3] += prior[:3, :3] @ np.array([0.004, -0.005, 0.003])
    fit = fit_seat(frame.point_cloud("camera"), frame.k_depth, prior)
    off, ang = _off(fit.t_cam_seat, truth)
    off0, ang0 = _off(prior, truth)
    assert np.linalg.norm(off0) > 0.007 and ang0 > 0.45  # the prior was well off
    assert np.all(np.abs(off) < 0.001) and ang < 0.1, (off, ang, fit.edges)
    assert fit.points > 5000 and fit.plane_rms_m < 0.001 and {"+y", "-y"} & set(fit.edges)


def test_without_the_seat_in_view_it_says_so(look):
    frame, truth = look
    far = truth.copy()
    far[:3, 3] += truth[:3, 2] * 0.2  # a prior 0.2 m off the face: nothing of the plate near it
    with pytest.raises(NotFoundError, match="the seat's face is not seen"):
        fit_seat(frame.point_cloud("camera"), frame.k_depth, far)
