"""Active perception: better views of a rough pose, moves checked against what stands on the
floor, and whole sessions on the real twin (the benchmark's observer)."""

import numpy as np
import pytest

from manway.perception import active
from manway.twin.transforms import planar, wrap_angle


def test_views_face_the_man_way_from_their_distance_and_bearing():
    t = planar(2.5, 0.3, np.radians(10))
    for v in active.plan_views(t, 1.24, []):
        d = np.array(v.cam_xy) - t[:2, 3]
        assert np.linalg.norm(d) == pytest.approx(float(v.label.split()[-2]) if "axis" in v.label else 2.0, abs=1e-6)
        to_c = np.arctan2(-d[1], -d[0])
        assert abs(wrap_angle(v.heading_rad - to_c)) < 1e-9
    occl = active.plan_views(t, 1.24, [], occluded_share=0.4, occluded_y_m=0.3)
    loc = np.linalg.inv(t) @ np.array([*occl[0].cam_xy, 0.0, 1.0])
    assert "side" in occl[0].label and loc[1] < 0  # away from what the occluder hides
    assert active.plan_views(t, 1.24, [], noise_factor=4.0)[0].label == "axis 1.2 m"


def test_a_path_through_a_sensed_obstacle_is_not_clear():
    poses = np.column_stack([np.linspace(0, 1.0, 50), np.zeros(50), np.zeros(50)])
    ok, gap = active.path_clear(poses, np.array([[1.9, 0.0]]), 0.4, -0.4, 0.3)
    assert ok and gap == pytest.approx(0.5, abs=1e-6)
    ok, _ = active.path_clear(poses, np.array([[1.45, 0.1]]), 0.4, -0.4, 0.3)
    assert not ok


@pytest.mark.parametrize("condition", ["nominal", "mount_2cm_1deg"])
def test_a_session_confirms_a_pose_within_the_attach_tolerance(condition):
    from manway.bench.perception_shift import CONDITIONS, run_session
    from manway.perception.estimator import default_model, default_network
    from manway.twin.distractors import SCENE_DISTRACTORS_XML
    from manway.twin.twin import Twin

    cond = next(cd for cd in CONDITIONS if cd.name == condition)
    twin = Twin(SCENE_DISTRACTORS_XML)
    try:
        rec = run_session(twin, cond, 3100, CONDITIONS.index(cond), default_network(), default_model())
    finally:
        twin.close()
    assert rec["found"], rec["reason"]
    assert rec["err_m"] <= 0.01 and rec["err_deg"] <= 3.0 and rec["accepted_wrong"] == 0
    assert rec["camera"]["verified"] and rec["camera"]["correctable"]


def test_two_estimates_agree_across_the_yaw_wrap_and_not_beyond_the_bound():
    """PERCEIVE confirms a pose by two agreeing estimates: 8 mm and 0.5 deg, yaw wrapped."""
    from manway.perception.active import agree
    from manway.perception.estimator import PoseEstimate

    def est(yaw_deg: float, x: float = 1.0) -> PoseEstimate:
        h = np.radians(yaw_deg) / 2
        return PoseEstimate(True, "ok", "hybrid", np.array([x, 0.5, 0.0]),
                            np.array([np.cos(h), 0.0, 0.0, np.sin(h)]), 0.9, 0.002, {})

    assert agree(est(179.8), est(-179.8))  # 0.4 deg apart across +-180
    assert not agree(est(179.0), est(-179.0))  # 2 deg apart: over AGREE_DEG
    assert agree(est(10.0), est(10.3))
    assert not agree(est(10.0), est(10.0, x=1.01))  # 1 cm apart: over AGREE_M


def test_the_confirmed_diameter_pools_the_agreeing_fits_by_their_sigmas():
    """One frame's as-built fit scatters by millimetres, more the farther the view; the
    confirmed pose's diameter pools every agreeing estimate that measured it (not one at a
    design fit or an unseen radius), each weighted by its own sigma: a close frame leads
    and the pooled sigma is under the best frame's, but not under what frames sharing part
    of their error allow."""
    from manway.perception.active import POOL_CORR, pool, pool_diameter
    from manway.perception.estimator import PoseEstimate

    def est(d: float, sigma: float | None = 0.003, model: str = "as_built", r_seen: bool = True) -> PoseEstimate:
        ab = {"model": model, "manway_diameter_m": d, "manway_diameter_sigma_m": sigma, "manway_z_m": 1.15,
              "seen": {"r": r_seen}}
        return PoseEstimate(True, "ok", "hybrid", np.array([1.0, 0.5, 0.0]), np.array([1.0, 0, 0, 0]), 0.9, 0.002,
                            {}, checks={"as_built": ab})

    far, close = est(0.392, 0.0036), est(0.4005, 0.0010)
    pool_diameter(far, [far, est(0.394, 0.0036), close, est(0.45, model="design"), est(0.30, r_seen=False)])
    ab = far.checks["as_built"]
    w = np.array([1 / 0.0036**2, 1 / 0.0036**2, 1 / 0.0010**2])
    assert ab["manway_diameter_m"] == pytest.approx(float(np.sum(w * [0.392, 0.394, 0.4005]) / w.sum()))
    assert abs(ab["manway_diameter_m"] - 0.4005) < 0.0015  # the close frame leads (the plain mean: 0.3955)
    assert ab["manway_diameter_single_m"] == 0.392 and ab["manway_diameter_single_sigma_m"] == 0.0036
    assert ab["manway_diameter_frames_m"] == [0.392, 0.394, 0.4005]
    assert ab["manway_diameter_frames_sigma_m"] == [0.0036, 0.0036, 0.0010]
    assert np.sqrt(POOL_CORR) * 0.0010 <= ab["manway_diameter_sigma_m"] < 0.0036
    # frames that disagree beyond their sigmas widen the pool's (the Birge ratio)
    _, s_agree = pool([0.400, 0.401], [0.002, 0.002])
    _, s_apart = pool([0.400, 0.412], [0.002, 0.002])
    assert s_agree < 0.002 and s_apart > 0.004
    with pytest.raises(ValueError, match="sigma"):
        pool([0.40], [0.0])
    # the centre's height pools alike where the frames measured it with their own sigma
    def est_z(z: float, sigma: float | None) -> PoseEstimate:
        e = est(0.40, 0.002)
        e.checks["as_built"] = {**e.checks["as_built"], "manway_z_m": z, "manway_z_sigma_m": sigma,
                                "seen": {"r": True, "zc": True}}
        return e

    far_z, close_z = est_z(1.153, 0.0024), est_z(1.150, 0.0006)
    pool_diameter(far_z, [far_z, est_z(1.154, 0.0024), close_z, est_z(1.10, None)])
    abz = far_z.checks["as_built"]
    assert abs(abz["manway_z_m"] - 1.150) < 0.0005  # the close frame leads; the one without a sigma is not pooled
    assert abz["manway_z_single_m"] == 1.153 and abz["manway_z_single_sigma_m"] == 0.0024
    assert np.sqrt(POOL_CORR) * 0.0006 <= abz["manway_z_sigma_m"] < 0.0024
    alone = est(0.392)
    pool_diameter(alone, [alone, est(0.45, model="design")])  # nothing else measured it: unchanged
    assert alone.checks["as_built"]["manway_diameter_m"] == 0.392 and "manway_diameter_single_m" not in alone.checks[
        "as_built"]
    design = est(0.45, model="design")
    pool_diameter(design, [design, est(0.40)])  # the confirmed pose kept the design: unchanged
    assert design.checks["as_built"]["manway_diameter_m"] == 0.45
    old = est(0.398, None)  # a record without a sigma: the plant model's fixed prior weighs it
    pool_diameter(old, [old, est(0.402, None)])
    assert old.checks["as_built"]["manway_diameter_m"] == pytest.approx(0.400)


@pytest.mark.slow
@pytest.mark.parametrize(("condition", "seed"),
                         [("asbuilt_minus_5pct", 8202), ("manway_0p40", 7112), ("manway_0p40", 8615)])
def test_sessions_that_once_confirmed_a_wrong_as_built_pose_end_right(condition, seed):
    """Sessions of the shift suite that confirmed a pose outside the attach tolerance: a
    compartment 5 % small fitted by a 0.38 m circle slid 28 mm inside its 0.43 m man-way,
    and a 0.40 m man-way by a 0.37 m one 25 mm off (the along-wall search starts with the
    design's opening, and the start scans the centre along the wall with the radius); a
    0.40 m man-way seen 28 deg off its axis, 10.9 mm off (an as-built centre is pinned from
    near the axis only, so the session moves there). Each must end correct or refused."""
    from manway.bench.perception_shift import CONDITIONS, run_session
    from manway.perception.estimator import default_model, default_network
    from manway.twin.plant import scene_path
    from manway.twin.twin import Twin

    cond = next(cd for cd in CONDITIONS if cd.name == condition)
    twin = Twin(scene_path(cond.as_built[0], cond.as_built[1], distractors=True))
    try:
        rec = run_session(twin, cond, seed, CONDITIONS.index(cond), default_network(), default_model())
    finally:
        twin.close()
    assert rec["accepted_wrong"] == 0
    if rec["found"]:
        assert rec["err_m"] <= 0.01 and rec["err_deg"] <= 3.0
