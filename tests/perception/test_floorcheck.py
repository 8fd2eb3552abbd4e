"""The floor check finds a depth bias, a scale error and a camera tilt on real renders."""

import numpy as np
import pytest

from manway.perception.floorcheck import floor_check
from manway.twin.errors import InvalidInputError
from manway.twin.sensor_faults import biased_depth
from tests.perception.conftest import render_scene


@pytest.fixture(scope="module")
def frame(scene_twin):
    return render_scene(scene_twin, 51)[0]


def test_a_sound_depth_agrees_with_the_floor(frame):
    fc = floor_check(frame.depth, frame.k_depth, frame.t_world_depth)
    assert fc.verified and fc.consistent, fc.describe()
    assert 0.7 < fc.noise_factor < 1.4  # the twin's stereo noise is the model's


def test_a_20_mm_bias_and_a_2_percent_scale_are_measured(frame):
    fc = floor_check(biased_depth(frame, 0.02).depth, frame.k_depth, frame.t_world_depth)
    assert not fc.consistent and fc.bias_m == pytest.approx(0.02, abs=0.006), fc.describe()
    fc = floor_check(biased_depth(frame, 0.0, 0.02).depth, frame.k_depth, frame.t_world_depth)
    assert not fc.consistent and fc.scale == pytest.approx(0.02, abs=0.005), fc.describe()


def test_a_pitch_error_of_the_reported_pose_is_measured(frame):
    ang = np.radians(0.5)
    d = np.eye(4)
    d[:3, :3] = [[1, 0, 0], [0, np.cos(ang), -np.sin(ang)], [0, np.sin(ang), np.cos(ang)]]
    fc = floor_check(frame.depth, frame.k_depth, frame.t_world_depth @ d)
    assert not fc.consistent and fc.tilt_deg == pytest.approx(0.5, abs=0.1), fc.describe()


def test_no_floor_in_view_is_unverified_and_bad_shapes_raise(frame):
    fc = floor_check(np.zeros_like(frame.depth), frame.k_depth, frame.t_world_depth)
    assert not fc.verified and fc.reason == "too_little_floor"
    with pytest.raises(InvalidInputError, match="shape"):
        floor_check(frame.depth[::2], frame.k_depth, frame.t_world_depth)
