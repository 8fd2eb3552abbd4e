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


@pytest.mark.skipif(not (POLICY_DIR / "ppo_waypoint.pt").exists(), reason="no committed policy")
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
