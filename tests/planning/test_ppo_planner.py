"""The committed passage policy: five fixed targets reached through the man-way, verified."""

import numpy as np
import pytest

from planning import passage as ps
from planning.ppo_planner import PolicyPlanner
from planning.reward import PLANE_X_M
from planning.train_policy import POLICY_DIR, load_policy
from planning.trajectory import verify

FIXED_UVW = np.array([[0.0, 0.0, 0.0], [0.03, 0.03, 0.01], [-0.03, 0.03, 0.03],
                      [0.03, -0.03, 0.02], [-0.03, -0.03, 0.0]])


def test_committed_policy_reaches_five_fixed_targets_collision_free():
    policy, cfg = load_policy("ppo_waypoint")
    planner = PolicyPlanner(policy, cfg)
    scene = planner.scene
    ck = scene.checker(0.010)
    for uvw in FIXED_UVW:
        target = ps.TARGET_SITE_C + uvw @ ps.region_axes()
        res = planner.plan(target)
        assert not res.collided and res.passed_waypoint
        tr = verify(res.path, ck)  # raises VerificationError on any collision within 10 mm
        tcp = scene.tcp_c(tr.qs)
        assert np.linalg.norm(tcp[-1] - target) < 0.010
        assert tcp[0, 0] < PLANE_X_M < tcp[-1, 0]  # from outside, through the man-way plane


def test_a_policy_trained_against_the_old_collision_model_is_refused(tmp_path):
    """A policy whose record predates the held-dam fix must not be loaded (its paths hit the rim)."""
    import json
    import shutil

    from planning.train_policy import COLLISION_MODEL
    from twin.errors import StateError

    for ext in (".pt", ".json"):
        shutil.copy(POLICY_DIR / f"ppo_waypoint{ext}", tmp_path / f"p{ext}")
    meta = json.loads((tmp_path / "p.json").read_text())
    meta.pop("collision_model", None)
    (tmp_path / "p.json").write_text(json.dumps(meta))
    with pytest.raises(StateError, match="collision model 1"):
        load_policy("p", tmp_path)
    meta["collision_model"] = COLLISION_MODEL
    (tmp_path / "p.json").write_text(json.dumps(meta))
    load_policy("p", tmp_path)  # the same weights with a current record load
