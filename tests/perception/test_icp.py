"""ICP against the model sampled from the twin: converges from 10 cm / 15 deg, fails
honestly (low confidence) from an uninformed start."""

import numpy as np
import pytest

from manway.perception import icp
from manway.perception.estimator import MAX_RMSE_M, MIN_FITNESS
from manway.perception.pnp import _rodrigues
from manway.twin.errors import InvalidInputError
from tests.perception.conftest import pose_error, render_scene


def test_model_is_sampled_from_the_twins_boxes(scene_twin):
    m = icp.sample_compartment_model(scene_twin.model, 0.02)
    assert len(m.points) > 10_000
    assert np.allclose(np.linalg.norm(m.normals, axis=1), 1.0)
    lo, hi = m.points.min(0), m.points.max(0)
    # the outer box of the walls plus the dam stand in front of the wall (C frame)
    assert np.allclose(hi, [1.2, 0.9, 1.9], atol=0.02)
    assert lo[0] == pytest.approx(-0.6, abs=0.02) and lo[2] == pytest.approx(0.0, abs=0.01)
    # nothing buried: no sample strictly inside the front wall's slab away from the man-way
    slab = ((m.points[:, 0] > 0.01) & (m.points[:, 0] < 0.09) & (np.abs(m.points[:, 1]) < 0.85) &
            (m.points[:, 2] > 0.01) & (m.points[:, 2] < 0.7))
    assert not slab.any()
    with pytest.raises(InvalidInputError):
        icp.sample_compartment_model(scene_twin.model, 0.0)


def _perturbed(t_gt, rng, shift_m=0.10, angle_deg=15.0):
    d = rng.normal(size=3)
    d[2] = 0.0
    d *= shift_m / np.linalg.norm(d)
    init = t_gt.copy()
    init[:3, 3] += d
    init[:3, :3] = _rodrigues(np.array([0.0, 0.0, 1.0]) * np.radians(angle_deg) * rng.choice([-1, 1])) @ init[:3, :3]
    return init


@pytest.mark.parametrize("seed", [31, 32, 33])
def test_icp_converges_from_10cm_15deg(scene_twin, seed):
    frame, t_gt = render_scene(scene_twin, seed)
    rng = np.random.default_rng(seed)
    init = _perturbed(t_gt, rng)
    e0 = pose_error(init, t_gt)
    assert e0[0] == pytest.approx(0.10) and e0[1] == pytest.approx(15.0)
    res = icp.register(frame.point_cloud("world", stride=2), init, scene_twin.model,
                       camera=(frame.k_depth, frame.t_world_depth), depth=frame.depth)
    et, ea = pose_error(res.t_world_c, t_gt)
    assert et < 0.02 and ea < 2.0, (et, ea)
    assert res.fitness >= MIN_FITNESS and res.rmse_m <= MAX_RMSE_M


def test_icp_from_an_uninformed_start_fails_and_says_so(scene_twin):
    frame, t_gt = render_scene(scene_twin, 34)
    pts = frame.point_cloud("world", stride=2)
    res = icp.register(pts, icp.uninformed_init(pts, frame.t_world_depth), scene_twin.model,
                       camera=(frame.k_depth, frame.t_world_depth), floor_prior=False, crop=False,
                       levels=icp.LEVELS_6D)
    et, ea = pose_error(res.t_world_c, t_gt)
    assert et > 0.2 or ea > 10.0  # it lands in a wrong minimum ...
    assert res.fitness < MIN_FITNESS or res.rmse_m > MAX_RMSE_M  # ... and its confidence shows it


def test_register_rejects_bad_input_and_reports_empty(scene_twin):
    with pytest.raises(InvalidInputError, match=r"\(N, 3\)"):
        icp.register(np.zeros((100, 2)), np.eye(4), scene_twin.model)
    res = icp.register(np.zeros((10, 3)), np.eye(4), scene_twin.model)
    assert res.fitness == 0.0 and res.rmse_m == float("inf")
