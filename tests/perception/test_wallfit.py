"""The as-built wall fit: the envelope lies on every variant's wall; the man-way's centre and
radius come from the depth, the design is kept where it fits."""

import numpy as np
import pytest

from perception import wallfit as wf
from perception.dataset import perception_view
from twin.plant import scene_path
from twin.transforms import planar
from twin.twin import Twin


def test_the_envelope_is_wall_on_every_variant_within_tolerance():
    env = wf.envelope_points(0.01)
    for scale in (0.95, 1.0, 1.05):
        for d in (0.40, 0.45 * scale, 0.50):
            zc, r = 1.15 * scale, d / 2
            assert np.all(np.hypot(env[:, 1], env[:, 2] - zc) > r)  # never in the opening
            assert np.all(np.abs(env[:, 1]) < 0.9 * scale - 0.005) and np.all(env[:, 2] < 1.9 * scale - 0.005)


@pytest.mark.parametrize(("scale", "diameter"), [(1.0, None), (1.05, None), (1.0, 0.40)])
def test_the_pose_and_the_man_way_are_fitted_as_built(scale, diameter):
    twin = Twin(scene_path(scale, diameter))
    try:
        perception_view(twin, 3005)
        frame, gt = twin.render_rgbd(), twin.compartment_transform()
        start = gt @ planar(0.01, 0.35, np.radians(0.8))  # 35 cm along the wall: the envelope finds it
        fit = wf.as_built_fit(frame.depth, frame.k_depth, frame.t_world_depth, frame.point_cloud("world", 3), start)
    finally:
        twin.close()
    err = np.linalg.inv(gt) @ fit.t_world_c
    assert np.hypot(err[0, 3], err[1, 3]) < 0.006 and abs(np.degrees(np.arctan2(err[1, 0], err[0, 0]))) < 0.2
    assert fit.determined, fit.reason
    want = 0.45 * scale if diameter is None else diameter
    if fit.model == "as_built":
        assert 2 * fit.taken.r_m == pytest.approx(want, abs=0.012)
        assert fit.taken.zc_m == pytest.approx(1.15 * scale, abs=0.012)
    else:  # the design kept: it must be the design that was built
        assert scale == 1.0 and diameter is None


def test_occluded_points_count_neither_way(scene_twin):
    perception_view(scene_twin, 3006)
    frame, gt = scene_twin.render_rgbd(), scene_twin.compartment_transform()
    judge = wf.DepthJudge(frame.depth, frame.k_depth, frame.t_world_depth)
    cam_c = (np.linalg.inv(gt) @ np.append(judge.cam_w, 1.0))[:3]
    front = wf.model_points(wf.design(), cam_c)
    near = front + [-0.4, 0.0, 0.0]  # 40 cm in front of the wall: the wall is behind them
    a, cn, o, inside = judge.classify(near @ gt[:3, :3].T + gt[:3, 3])
    assert inside.sum() > 100 and a[inside].mean() < 0.05 and cn[inside].mean() > 0.9  # the depth sees past them
    a, cn, o, inside = judge.classify(front @ gt[:3, :3].T + gt[:3, 3])
    assert a[inside].mean() > 0.9
