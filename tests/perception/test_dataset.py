"""Views are placed where asked: the camera itself at the requested floor point and heading
(it once sat ~0.26 m farther, the camera read before MuJoCo had updated it)."""

import numpy as np
import pytest

from manway.perception.dataset import place_camera, place_view, view_arm_q


def test_the_camera_stands_where_it_was_asked(scene_twin):
    t = scene_twin
    t.reset(71)
    cam = place_camera(t, (0.4, -0.3), np.radians(25), view_arm_q(t, 0.1, -0.1))
    assert np.allclose(cam[:2, 3], [0.4, -0.3], atol=1e-9)
    fwd = cam[:2, 2]
    assert np.degrees(np.arctan2(fwd[1], fwd[0])) == pytest.approx(25.0, abs=1e-6)


def test_a_view_is_at_its_distance_from_the_wall(scene_twin):
    t = scene_twin
    t.reset(72)
    cam = place_view(t, 1.3, np.radians(20))
    tc = t.compartment_transform()
    local = np.linalg.inv(tc) @ np.append(cam[:3, 3], 1.0)
    assert np.hypot(local[0], local[1]) == pytest.approx(1.3, abs=1e-6)
    assert np.degrees(np.arctan2(-local[1], -local[0])) == pytest.approx(20.0, abs=1e-6)
