"""Temporal depth fusion: the median of still frames cuts the stereo noise, and fusing a
moving camera's frames is refused."""

import dataclasses

import numpy as np
import pytest

from manway.perception.estimator import estimate_compartment_pose
from manway.perception.fusion import fuse_depth
from manway.twin.errors import InvalidInputError
from tests.perception.conftest import pose_error


@pytest.fixture(scope="module")
def still_frames(scene_twin):
    from manway.perception.dataset import perception_view

    perception_view(scene_twin, 7)
    ideal = scene_twin.render_rgbd(noise=False)
    noisy = [scene_twin.render_rgbd(noise_scale=4.0) for _ in range(8)]
    return ideal, noisy, scene_twin.compartment_transform()


def _rms(depth, ideal):
    both = (depth > 0) & (ideal.depth > 0)
    return float(np.sqrt(np.mean((depth[both] - ideal.depth[both]) ** 2))), int(both.sum())


def test_the_median_of_eight_frames_cuts_the_noise(still_frames):
    ideal, noisy, _ = still_frames
    single, n_single = _rms(noisy[0].depth, ideal)
    fused, n_fused = _rms(fuse_depth(noisy).depth, ideal)
    assert fused < 0.5 * single  # ~1 / sqrt(2 * 8 / pi) = 0.44 for independent noise
    assert n_fused > 0.95 * n_single  # random dropouts are filled, not spread


def test_fused_noisy_frames_measure_less_noise_and_a_sound_candidate(still_frames):
    """At 4 times the stereo noise one frame is refused; the fused frames show the noise the
    floor check measures cut by more than half and a candidate within 1 cm (the gate then
    asks for a nearer view at this distance: 3 sigma is still over 5 cm)."""
    _, noisy, truth = still_frames
    one = estimate_compartment_pose(noisy[0])
    fused = estimate_compartment_pose(fuse_depth(noisy))
    assert not one.found
    assert fused.checks["floor"]["noise_factor"] < 0.5 * one.checks["floor"]["noise_factor"]
    d, ang = pose_error(fused.candidate, truth)
    assert d < 0.01 and ang < 1.0


def test_fusion_refuses_a_moving_camera_and_a_single_frame(still_frames):
    _, noisy, _ = still_frames
    moved = np.array(noisy[1].t_world_depth)
    moved[0, 3] += 0.01
    with pytest.raises(InvalidInputError, match="standing still"):
        fuse_depth([noisy[0], dataclasses.replace(noisy[1], t_world_depth=moved)])
    with pytest.raises(InvalidInputError, match="at least 2"):
        fuse_depth(noisy[:1])


def test_fusion_takes_a_tremble_of_a_tenth_of_a_millimetre(still_frames):
    """A servoed arm on a parked base trembles by micrometres: still enough to fuse."""
    _, noisy, _ = still_frames
    trembled = np.array(noisy[1].t_world_depth)
    trembled[:3, 3] += 1e-4
    fused = fuse_depth([noisy[0], dataclasses.replace(noisy[1], t_world_depth=trembled)])
    assert (fused.depth > 0).sum() > 0.95 * (noisy[0].depth > 0).sum()


@pytest.mark.parametrize("k", [2, 3, 8])
def test_the_median_is_numpys_nanmedian_of_the_valid_depths(still_frames, k):
    """Holes (0) left out, odd and even counts (the mean of the two middle values), a pixel
    valid in fewer than half the frames a hole: the same values as ``np.nanmedian``."""
    import warnings

    from manway.perception.fusion import valid_median

    rng = np.random.default_rng(k)
    stack = rng.uniform(0.3, 6.0, (k, 40, 50)).astype(np.float32)
    stack[rng.random(stack.shape) < 0.3] = 0.0
    stack[:, 0, 0] = 0.0  # no depth in any frame
    valid = stack > 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        want = np.nanmedian(np.where(valid, stack, np.nan), axis=0)
    got = valid_median(stack, valid, valid.sum(0))
    has = valid.any(0)
    assert np.array_equal(got[has], want[has]) and got[0, 0] == 0.0
    frame = still_frames[1][0]  # a real frame's intrinsics and pose, with these depths
    fused = fuse_depth([dataclasses.replace(frame, depth=d) for d in stack]).depth
    keep = valid.sum(0) * 2 >= k
    assert np.array_equal(fused[keep], want[keep]) and not fused[~keep].any()
