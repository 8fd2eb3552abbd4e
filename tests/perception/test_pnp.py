"""Keypoint projection against the twin's camera model, and PnP from exact keypoints."""

import numpy as np
import pytest

from manway.perception.pnp import (
    _rodrigues,
    compartment_keypoints_px,
    cuboid_keypoints_c,
    project_points,
    solve_pnp,
    solve_pnp_planar,
)
from manway.twin import constants as c
from manway.twin.errors import InvalidInputError
from manway.twin.transforms import rotation_angle_deg
from tests.perception.conftest import render_scene


def test_cuboid_keypoints_are_the_box_corners_and_centre():
    kp = cuboid_keypoints_c()
    assert kp.shape == (9, 3)
    assert np.allclose(kp[:8].min(0), c.CUBOID_MIN_C) and np.allclose(kp[:8].max(0), c.CUBOID_MAX_C)
    assert len({tuple(p) for p in kp[:8]}) == 8
    assert np.allclose(kp[8], (c.CUBOID_MIN_C + c.CUBOID_MAX_C) / 2)


def test_projection_matches_the_rendered_depth(scene_twin):
    """Points on the wall's outer face, projected with the camera model, land on pixels whose
    rendered (noise-free) depth is the points' own depth, and back-projecting the depth of a
    pixel and projecting it again returns the same pixel."""
    twin = scene_twin
    twin.reset(11)
    frame = twin.render_rgbd(noise=False)
    t_wc = twin.compartment_transform()
    y, z = np.meshgrid(np.linspace(-0.8, 0.8, 9), np.linspace(0.6, 0.8, 4))  # below the man-way, above the stand
    pts_c = np.stack([np.zeros(y.size), y.ravel(), z.ravel()], 1)
    pts_w = pts_c @ t_wc[:3, :3].T + t_wc[:3, 3]
    uv, depth = project_points(frame.k_depth, frame.t_world_depth, pts_w)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < 1280) & (uv[:, 1] >= 0) & (uv[:, 1] < 720)
    assert inside.sum() >= 10
    rendered = frame.depth[uv[inside, 1].astype(int), uv[inside, 0].astype(int)]
    ok = rendered > 0
    assert ok.sum() >= 10
    # one pixel spans ~4 mm on the wall: the rendered depth agrees within that slope
    assert np.max(np.abs(rendered[ok] - depth[inside][ok])) < 0.02
    cloud = frame.point_cloud("world", stride=7)
    uv2, _ = project_points(frame.k_depth, frame.t_world_depth, cloud)
    assert np.allclose(uv2 - 0.5, np.round(uv2 - 0.5), atol=1e-6)  # pixel centres


def test_projection_matches_the_rendered_colour(scene_twin):
    """The man-way centre site (drawn as a green dot in the colour image) projects onto it."""
    twin = scene_twin
    twin.reset(12)
    frame = twin.render_rgbd(noise=False)
    p, _ = twin.site_pose(c.SITE_WAYPOINT)
    uv, z = project_points(frame.k_color, frame.t_world_color, p[None])
    u, v = uv[0].astype(int)
    assert 0 <= u < 1280 and 0 <= v < 720 and z[0] > 1.0
    r, g, b = frame.color[v, u].astype(int)
    assert g > r + 60 and g > b + 60, (r, g, b)
    kp, zk = compartment_keypoints_px(frame.k_color, frame.t_world_color, twin.compartment_transform())
    assert kp.shape == (9, 2) and np.all(zk > 0.5)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pnp_recovers_a_known_pose_from_exact_keypoints(scene_twin, seed):
    frame, t_wc = render_scene(scene_twin, 20 + seed)
    uv, _ = compartment_keypoints_px(frame.k_color, frame.t_world_color, t_wc)
    t_cam_c, rms = solve_pnp(cuboid_keypoints_c(), uv, frame.k_color)
    t_est = frame.t_world_color @ t_cam_c
    assert rms < 1e-6
    assert np.linalg.norm(t_est[:3, 3] - t_wc[:3, 3]) < 1e-6
    assert rotation_angle_deg(t_est[:3, :3], t_wc[:3, :3]) < 1e-5
    # the planar solver (floor prior) from a subset of 4 keypoints
    sub = [1, 3, 5, 8]
    t_pl, rms = solve_pnp_planar(cuboid_keypoints_c()[sub], uv[sub], frame.k_color, frame.t_world_color)
    assert rms < 1e-5
    assert np.linalg.norm(t_pl[:3, 3] - t_wc[:3, 3]) < 1e-5
    assert rotation_angle_deg(t_pl[:3, :3], t_wc[:3, :3]) < 1e-4


def test_pnp_from_a_rough_start_and_bad_input():
    from manway.twin.camera import Intrinsics

    k = Intrinsics(1280, 720, 900.0, 900.0, 640.0, 360.0)
    t_cam_c = np.eye(4)
    t_cam_c[:3, :3] = _rodrigues(np.array([0.3, -0.5, 0.2]))
    t_cam_c[:3, 3] = [0.1, 0.2, 3.0]
    uv, _ = project_points(k, np.eye(4), cuboid_keypoints_c() @ t_cam_c[:3, :3].T + t_cam_c[:3, 3])
    t_est, _ = solve_pnp(cuboid_keypoints_c(), uv, k)
    assert np.allclose(t_est, t_cam_c, atol=1e-6)
    with pytest.raises(InvalidInputError, match="needs >= 6"):
        solve_pnp(cuboid_keypoints_c()[:4], uv[:4], k)
    with pytest.raises(InvalidInputError, match=r"\(N, 3\)"):
        solve_pnp(np.zeros((9, 2)), uv, k)
