"""The entry point with the committed checkpoint, on rendered scenes it was not trained on."""

import dataclasses

import numpy as np
import pytest

from manway.perception.dataset import TRAIN_SEED0
from manway.perception.estimator import default_network, estimate_compartment_pose
from manway.perception.train import DEFAULT_CHECKPOINT
from manway.server.task.models import PerceptionChecks
from manway.twin.errors import InvalidInputError, NotFoundError, UnknownNameError
from tests.perception.conftest import pose_error, render_scene

SEEDS = [41, 42, 43, 44]
assert max(SEEDS) < TRAIN_SEED0


@pytest.fixture(scope="module")
def net():
    assert DEFAULT_CHECKPOINT.exists(), "the committed checkpoint is missing: run `manway train pose`"
    return default_network()


@pytest.mark.parametrize("seed", SEEDS)
def test_hybrid_estimates_within_2cm_2deg(scene_twin, net, seed):
    frame, t_gt = render_scene(scene_twin, seed)
    est = estimate_compartment_pose(frame, model=scene_twin.model, net=net)
    assert est.found, est.reason
    et, ea = pose_error(est.transform(), t_gt)
    assert et <= 0.02 and ea <= 2.0, (et, ea)
    assert np.isclose(np.linalg.norm(est.quat_wxyz), 1.0) and est.quat_wxyz[0] >= 0
    assert est.fitness >= 0.7 and est.rmse_m < 0.035
    assert est.timing_ms["total"] > 0 and "dope" in est.timing_ms
    assert {"icp", "wall"} <= set(est.timing_ms) or "depth_walls" in est.timing_ms  # from the network or the depth
    assert est.checks["gate"]["accepted"] and est.checks["floor"]["consistent"]
    # the checks are the API's own records: typed, every field the library wrote is kept
    checks = {k: est.checks[k] for k in ("source", "gate", "as_built", "floor")}
    assert PerceptionChecks.model_validate(checks).model_dump() == checks
    d = est.to_dict()
    assert d["found"] and len(d["position_m"]) == 3 and len(d["quat_wxyz"]) == 4


def test_empty_depth_is_not_found(scene_twin, net):
    frame, _ = render_scene(scene_twin, 45)
    empty = dataclasses.replace(frame, depth=np.zeros_like(frame.depth))
    est = estimate_compartment_pose(empty, model=scene_twin.model, net=net)
    assert not est.found and est.reason == "empty_depth"
    assert est.position_m is None and est.quat_wxyz is None
    with pytest.raises(NotFoundError, match="empty_depth"):
        est.transform()


def test_a_view_without_the_compartment_is_not_found(scene_twin, net):
    twin = scene_twin
    twin.reset(46)
    q = twin.data.qpos
    q[twin.ids.base_qpos[2]] += np.pi  # turn the base round: the camera faces away
    import mujoco

    mujoco.mj_forward(twin.model, twin.data)
    frame = twin.render_rgbd()
    for method in ("hybrid", "dope"):
        est = estimate_compartment_pose(frame, method, model=twin.model, net=net)
        assert not est.found and est.reason in ("no_detection", "low_confidence"), est.reason
        assert est.position_m is None


def test_bad_arguments_raise(scene_twin, net):
    frame, _ = render_scene(scene_twin, 47)
    with pytest.raises(UnknownNameError, match="hybrid"):
        estimate_compartment_pose(frame, "magic", model=scene_twin.model, net=net)
    small = dataclasses.replace(frame, color=frame.color[::2, ::2])
    with pytest.raises(InvalidInputError, match="1280 x 720"):
        estimate_compartment_pose(small, model=scene_twin.model, net=net)
