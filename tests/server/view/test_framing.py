"""The 3D view's camera: fitted so the robot and the phase's focus are in the picture, wherever
the base stands, and re-fitted when the robot drives out of it."""

import mujoco
import numpy as np
import pytest

from manway.server.task.sim import SimLoop
from manway.server.view import framing
from manway.server.view.viewer import PHASE_FRAMING, TwinViewer
from manway.twin.twin import Twin


def test_fit_puts_every_padded_point_inside_the_margin_and_no_farther_than_needed(rng):
    for _ in range(200):
        pts = rng.normal(size=(int(rng.integers(2, 30)), 3)) * rng.uniform(0.1, 3.0)
        d = rng.normal(size=3)
        d[2] = -abs(d[2])  # from above, as the framings look
        aspect = rng.uniform(0.9, 2.2)
        pos, at = framing.fit(pts, d, 0.0, aspect=aspect, min_distance_m=0.01)
        uv, z = framing.project(pos, at, pts, aspect=aspect)
        assert np.all(z > 0) and np.abs(uv).max() <= 1 - framing.MARGIN + 1e-9
        if np.linalg.norm(at - pos) > 0.01 + 1e-9:  # tight: one point is on the margin
            assert np.abs(uv).max() == pytest.approx(1 - framing.MARGIN, abs=1e-6)


def test_fit_refuses_what_it_cannot_frame():
    with pytest.raises(ValueError, match="finite"):
        framing.fit(np.array([[0, 0, np.nan]]), np.array([1.0, 0, 0]))
    with pytest.raises(ValueError, match="expected one of cell, perceive, stand, manway"):
        framing.view_direction("sky", np.eye(4))


@pytest.fixture(scope="module")
def viewer():
    twin = Twin()
    v = TwinViewer(SimLoop(twin, realtime_factor=0.0), port=0)
    yield v
    v.stop()
    twin.close()


def _put_base(twin: Twin, x: float, y: float, yaw: float) -> None:
    twin.data.qpos[twin.ids.base_qpos] = (x, y, yaw)
    mujoco.mj_kinematics(twin.model, twin.data)


def robot_in_view(viewer) -> np.ndarray:
    twin = viewer.sim.twin
    _, pos, at = viewer.framed
    return framing.in_view(pos, at, viewer._robot_points(twin))


@pytest.mark.parametrize("name", sorted(set(PHASE_FRAMING.values())))
def test_every_phase_framing_shows_the_whole_robot_wherever_the_base_stands(viewer, name):
    twin = viewer.sim.twin
    home = twin.base_pose()
    comp = twin.compartment_transform()
    try:
        for x, y, yaw in [(0.0, 0.0, 0.0), (1.9, 0.0, 0.0), (0.5, -1.5, 1.2), (-1.0, 1.5, -2.5), (2.0, 1.0, 3.0)]:
            _put_base(twin, x, y, yaw)
            viewer.frame(name, force=True)
            assert robot_in_view(viewer).all(), (name, x, y)
            _, pos, at = viewer.framed
            focus = framing.focus_points(name, comp)
            assert framing.in_view(pos, at, focus).all(), (name, x, y)  # and what the phase works on
            assert np.allclose(viewer.server.initial_camera.look_at, at)  # a browser that connects starts there
    finally:
        _put_base(twin, *home)


def test_the_view_follows_the_base_once_it_nears_the_edge_and_not_before(viewer):
    twin = viewer.sim.twin
    home = twin.base_pose()
    try:
        _put_base(twin, 0.0, 0.0, 0.0)
        viewer.frame("cell", force=True)
        _put_base(twin, 0.05, 0.02, 0.0)
        assert not viewer.keep_in_frame()  # a few cm: the camera stays still
        _put_base(twin, -3.0, -3.0, 0.5)  # far off to one side
        assert not robot_in_view(viewer).all()
        assert viewer.keep_in_frame()  # re-fitted
        assert robot_in_view(viewer).all()
        viewer.follow.value = False  # the operator's own camera
        _put_base(twin, 3.0, 3.0, 0.0)
        assert not viewer.keep_in_frame()
        viewer.frame("manway")
        assert viewer.framed[0] == "cell"  # nothing moves the camera while following is off ...
        viewer.frame("cell", force=True)  # ... but DONE, IDLE and a new scene put it back on the robot
        assert viewer.follow.value and robot_in_view(viewer).all()
    finally:
        viewer.follow.value = True
        _put_base(twin, *home)
