"""INSERT's clearest base pose (server.task.phases.insert.clearest_base_c) tries both goal
seeds, as planning.passage.goal_configuration does: at two_42cm_thin's cold seat (0.14 m
off its man-way's axis, turned 10 deg) GOAL_SEED_Q's branch puts the arm into the rim and
wall, and only the wrist-flipped branch clears the attach pose."""

import numpy as np

from manway.planning import passage as ps
from manway.planning.ik_numeric import solve_ik_numeric
from manway.server.task.phases.insert import clearest_base_c
from manway.twin import constants as c
from manway.twin.plant import site_scene_path
from manway.twin.scenario import Scenario
from manway.twin.site import load_site
from manway.twin.transforms import planar
from manway.twin.twin import Twin


def test_the_cold_seat_is_cleared_by_the_wrist_flipped_seed(tmp_path):
    s = load_site("two_42cm_thin")
    s = s.model_copy(update={"job": s.job.model_copy(update={"manway": "cold", "seat": 0})})
    twin = Twin(site_scene_path(s, "cold", workdir=tmp_path), site=s)
    try:
        comp = c.COMPARTMENT_NOMINAL_W
        t = planar(*comp) @ planar(*ps.BASE_POSE_C)
        twin.reset(scenario=Scenario(seed=None, compartment_pose=comp,
                                     robot_start=(t[0, 3], t[1, 3], float(np.arctan2(t[1, 0], t[0, 0])))))
        checker = twin.checker
        checker.sync(twin.model, twin.data)
        p_w, _ = twin.site_pose(c.SITE_TARGET)
        target_c = (np.linalg.inv(planar(*comp)) @ np.array([*p_w, 1.0]))[:3]
        # GOAL_SEED_Q alone: no attach pose clears the model by the margin at the policy's pose
        scene = ps.PassageScene.at(planar(*comp), tuple(ps.BASE_POSE_C))
        q = solve_ik_numeric(scene.target_pose_arm(target_c), ps.GOAL_SEED_Q)
        assert q is None or checker.min_clearance(q) < checker.margin_m
        base0 = checker.data.qpos[checker.ids.base_qpos].copy()
        best, clear = clearest_base_c(checker, comp, target_c)
        assert clear > checker.margin_m, clear  # the flipped seed's branch clears it
        assert np.all(np.isfinite(best))
        np.testing.assert_array_equal(checker.data.qpos[checker.ids.base_qpos], base0)  # restored
    finally:
        twin.close()
