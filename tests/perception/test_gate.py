"""The gate refuses each failed check with its reason and scales with the stereo noise."""

import dataclasses

import pytest

from manway.perception import gate

GOOD = gate.GateInput(floor_verified=True, floor_consistent=True, camera_checked=True, noise_factor=1.0,
                      fitness=0.9, rmse_m=0.01, wall_distance_m=2.2, fx_px=674.6, agreement=0.995,
                      agree_points=5000, rim_seen=1.0, model="design", determined=True)


def test_a_sound_estimate_is_accepted():
    res = gate.judge(GOOD)
    assert res.accepted and res.reason == "ok" and res.model == "design"


@pytest.mark.parametrize(("change", "words"), [
    ({"floor_consistent": False}, "disagrees with the floor"),
    ({"floor_verified": False, "camera_checked": False}, "depth unverified"),
    ({"noise_factor": 8.0}, "too noisy"),
    ({"agree_points": 300}, "too little of the wall"),
    ({"agreement": 0.9}, "disagrees with the depth where seen"),
    ({"rim_seen": 0.2}, "too little of the man-way"),
    ({"determined": False, "wall_reason": "not pinned"}, "not pinned"),
    ({"fitness": 0.3}, "fitness"),
])
def test_each_failed_check_refuses_with_its_reason(change, words):
    res = gate.judge(dataclasses.replace(GOOD, **change))
    assert not res.accepted and words in res.reason


def test_the_rmse_cap_grows_with_the_noise_and_the_distance():
    assert gate.max_rmse_m(1.0, 1.0, 674.6) == gate.MIN_RMSE_M
    assert gate.max_rmse_m(4.0, 2.5, 674.6) > 2 * gate.MIN_RMSE_M
    # noise x4 at 1.2 m is still fine, at 2.5 m it is not
    assert gate.judge(dataclasses.replace(GOOD, noise_factor=4.0, wall_distance_m=1.2)).accepted
    assert not gate.judge(dataclasses.replace(GOOD, noise_factor=4.0, wall_distance_m=2.5)).accepted
