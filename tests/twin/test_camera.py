"""The D435i model: fields of view, back-projection, noise that grows with distance."""

import numpy as np
import pytest

from manway.twin import constants as c
from manway.twin.camera import backproject, resolution, stereo_sigma_m, transform_points


def test_fields_of_view_match_the_data_sheet(twin):
    cam = twin.camera()
    h, v = cam.k_depth.fov_deg
    assert h == pytest.approx(c.DEPTH_FOV_DEG[0], abs=0.1) and v == pytest.approx(c.DEPTH_FOV_DEG[1], abs=0.1)
    h, v = cam.k_color.fov_deg
    assert h == pytest.approx(c.COLOR_FOV_DEG[0], abs=0.1) and v == pytest.approx(c.COLOR_FOV_DEG[1], abs=0.1)


def test_each_stream_is_rendered_at_the_size_the_mjcf_gives_its_camera(twin):
    frame = twin.render_rgbd(noise=False)
    w, h = resolution(twin.model, c.CAMERA_COLOR)
    assert frame.color.shape == (h, w, 3) and (frame.k_color.width, frame.k_color.height) == (w, h)
    w, h = resolution(twin.model, c.CAMERA_DEPTH)
    assert frame.depth.shape == (h, w) and (frame.k_depth.width, frame.k_depth.height) == (w, h)
    assert resolution(twin.model, c.CAMERA_COLOR) == (1280, 720)  # the twin's colour stream, not the sensor's 1080p


def test_rendered_depth_noise_is_the_noise_model_and_within_the_data_sheet(twin):
    """The noise the twin renders is ``stereo_sigma_m`` at the depth camera's own focal
    length, pixel by pixel; at 2 m that is within the data sheet's 2 %."""
    twin.reset(seed=5)
    clean = twin.render_rgbd(noise=False)
    noisy = twin.render_rgbd(noise=True).depth
    both = (clean.depth > 0) & (noisy > 0)
    z = clean.depth[both].astype(float)
    ratio = (noisy[both] - z) / stereo_sigma_m(z, clean.k_depth.fx)
    assert both.sum() > 100_000 and float(np.std(ratio)) == pytest.approx(1.0, abs=0.08)
    assert stereo_sigma_m(2.0, clean.k_depth.fx) / 2.0 < c.DEPTH_RMS_SPEC_FRACTION_AT_2M
    assert stereo_sigma_m(2.0, clean.k_depth.fx) == pytest.approx(0.0095, abs=0.0002)  # 9.5 mm: 0.47 % of 2 m


def test_depth_backprojects_onto_the_front_wall(twin):
    """Noiseless depth of the wall, back-projected to the world, lies on the wall plane."""
    frame = twin.render_rgbd(noise=False)
    pts = frame.point_cloud("world")
    t_wc = np.linalg.inv(twin.compartment_transform())
    local = transform_points(t_wc, pts)
    on_wall = (np.abs(local[:, 0]) < 0.05) & (np.abs(local[:, 1]) < 0.85) & (local[:, 2] > 0.1)
    on_wall &= np.hypot(local[:, 1], local[:, 2] - c.MANWAY_CENTER_C[2]) > 0.45
    assert on_wall.sum() > 10000
    np.testing.assert_allclose(local[on_wall, 0], 0.0, atol=3e-3)


def test_image_edges_see_the_full_field_of_view(twin):
    """A pixel at the image corner back-projects along the data-sheet half-angles."""
    k = twin.camera().k_depth
    depth = np.zeros((k.height, k.width), np.float32)
    depth[0, 0] = depth[-1, -1] = 1.0
    p = backproject(depth, k)
    ang_h = np.degrees(np.arctan2(np.abs(p[:, 0]), p[:, 2]))
    ang_v = np.degrees(np.arctan2(np.abs(p[:, 1]), p[:, 2]))
    np.testing.assert_allclose(ang_h, c.DEPTH_FOV_DEG[0] / 2, atol=0.1)
    np.testing.assert_allclose(ang_v, c.DEPTH_FOV_DEG[1] / 2, atol=0.1)


def test_noise_grows_with_distance_squared_and_holes_appear(twin):
    assert stereo_sigma_m(2.0, 674.6) == pytest.approx(4 * stereo_sigma_m(1.0, 674.6))
    assert stereo_sigma_m(2.0, 674.6) < 0.02 * 2.0  # data sheet: < 2 % at 2 m
    clean = twin.render_rgbd(noise=False).depth
    noisy = twin.render_rgbd(noise=True).depth
    both = (clean > 0) & (noisy > 0)
    err = noisy[both] - clean[both]
    assert 0.001 < np.std(err) < 0.03
    assert (noisy == 0).sum() > (clean == 0).sum()  # edge holes and dropouts


def test_range_limits_invalidate_far_pixels(twin):
    depth = twin.render_rgbd(noise=False).depth
    assert depth.max() < c.DEPTH_RANGE_M[1]
    assert (depth == 0).any()  # the background beyond 3 m


def test_a_frame_depends_on_the_state_alone(twin):
    """Rendering other states in between does not change the frame of a state."""
    first = twin.render_rgbd(noise=False)
    twin.move_joints(twin.state().q + np.array([0.3, 0, 0, 0, 0, 0]))
    twin.step(300)
    twin.render_rgbd(noise=False)
    twin.reset()
    again = twin.render_rgbd(noise=False)
    np.testing.assert_array_equal(first.color, again.color)
    np.testing.assert_array_equal(first.depth, again.depth)
