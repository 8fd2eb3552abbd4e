"""Belief/affinity targets and peak extraction round-trip; the network's shapes."""

import numpy as np
import pytest
import torch

from manway.perception.dope import (
    MAP_SIZE,
    N_AFFINITY,
    STRIDE,
    DopeNet,
    downsample,
    extract_keypoints,
    make_targets,
    to_tensor,
)
from manway.twin.errors import InvalidInputError


def _keypoints():
    rng = np.random.default_rng(3)
    kp = np.column_stack([rng.uniform(80, 1200, 9), rng.uniform(80, 640, 9)])
    kp[8] = [640, 360]
    return kp


def test_targets_round_trip_through_peak_extraction():
    kp = _keypoints()
    belief, aff = make_targets(kp, np.ones(9, bool))
    assert belief.shape == (9, MAP_SIZE[1], MAP_SIZE[0]) and aff.shape == (N_AFFINITY, MAP_SIZE[1], MAP_SIZE[0])
    assert belief.max() <= 1.0 and belief.min() >= 0.0
    det = extract_keypoints(belief, aff)
    assert det.found.all()
    assert np.max(np.linalg.norm(det.uv - kp, axis=1)) < 0.1 * STRIDE  # < 2 px of 1280 x 720
    # affinity near each corner points at the centroid
    k = 0
    j, i = (kp[k] / STRIDE).astype(int)
    v = aff[0:2, i, j]
    to_c = (kp[8] - kp[k]) / np.linalg.norm(kp[8] - kp[k])
    assert v @ to_c > 0.95


def test_corners_whose_affinity_points_elsewhere_are_rejected():
    kp = _keypoints()
    belief, aff = make_targets(kp, np.ones(9, bool))
    aff[0:2] *= -1  # corner 0's field now points away from the centroid
    det = extract_keypoints(belief, aff)
    assert not det.found[0] and det.found[1:].all()


def test_nothing_without_a_centroid_and_nothing_from_empty_maps():
    kp = _keypoints()
    vis = np.ones(9, bool)
    vis[8] = False
    belief, aff = make_targets(kp, vis)
    assert not extract_keypoints(belief, aff).found.any()
    empty = extract_keypoints(np.zeros((9, 36, 64)), np.zeros((16, 36, 64)))
    assert not empty.found.any() and np.all(empty.score == 0)
    with pytest.raises(InvalidInputError):
        extract_keypoints(np.zeros((8, 36, 64)), np.zeros((16, 36, 64)))


def test_network_shapes_and_downsampling():
    img = np.zeros((720, 1280, 3), np.uint8)
    img[:, :640] = 200
    small = downsample(img)
    assert small.shape == (144, 256, 3) and small[0, 0, 0] == 200 and small[0, 200, 0] == 0
    with pytest.raises(InvalidInputError, match="720, 1280, 3"):
        downsample(np.zeros((360, 640, 3), np.uint8))
    net = DopeNet().eval()
    with torch.no_grad():
        b, a = net(to_tensor(small))
    assert b.shape == (1, 9, 36, 64) and a.shape == (1, 16, 36, 64)
