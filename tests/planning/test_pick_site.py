"""The pick at a site's man-way: the job takes the dam from the stand nearest its man-way
(twin.site.Site.job_stand), the one the scene puts it on; two_42cm_thin's cold job picks
from its own stand, not the hot man-way's 1.6 m away."""

import numpy as np
import pytest

from manway.planning.navigation import FloorMap
from manway.planning.passage import HOME_Q
from manway.planning.pick import grip_face_c, grip_tcp_pose_w, nominal_face_w, plan_pick
from manway.planning.trajectory import execute
from manway.twin import constants as c
from manway.twin.assets_gen import job_stands_c
from manway.twin.plant import site_scene_path
from manway.twin.scenario import Scenario
from manway.twin.site import load_site
from manway.twin.transforms import planar
from manway.twin.twin import Twin

BASE_C = (-0.938, 0.002, np.deg2rad(5.5))  # the cold man-way's IRM b_opt (docs/site_prepare_two_42cm_thin_cold.json)


def _job(site, manway_id):
    return site.model_copy(update={"job": site.job.model_copy(update={"manway": manway_id, "seat": 0})})


def test_each_job_takes_the_stand_nearest_its_manway():
    s = load_site("two_42cm_thin")
    assert s.job_stand("hot") == 0 and s.job_stand("cold") == 1
    hot, cold = job_stands_c(s, "hot"), job_stands_c(s, "cold")
    np.testing.assert_allclose(hot[0][0], c.STAND_CENTER_C)  # where the testbed has it
    np.testing.assert_allclose(cold[0][0], [-0.45, 0.80])  # the cold man-way's own, on its outboard side
    np.testing.assert_allclose(cold[1][0], [-0.45, -1.60])  # the hot one's, out of the cold job's reach
    # the testbed (one stand, and no site) unchanged
    t = load_site("testbed")
    np.testing.assert_allclose(job_stands_c(t)[0][0], c.STAND_CENTER_C)
    np.testing.assert_allclose(job_stands_c(None)[0][0], c.STAND_CENTER_C)
    np.testing.assert_allclose(grip_face_c(job_stands_c(t)[0]), grip_face_c())
    # NAVIGATE keeps off every stand
    floor = FloorMap.from_compartment((0.0, 0.0, 0.0), cold)
    assert [o.name for o in floor.obstacles] == ["compartment", "dam stand", "dam stand 1"]
    assert floor.clearance(np.array([-0.45, 0.80])) <= 0.0 and floor.clearance(np.array([-0.45, -1.60])) <= 0.0


def test_a_stand_not_of_the_form_is_refused():
    from manway.twin.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="stand must be"):
        grip_face_c(((0.0, 0.0, 0.0), (0.3, 0.24, 0.55)))


def test_the_cold_job_picks_the_dam_from_its_own_stand(tmp_path):
    s = _job(load_site("two_42cm_thin"), "cold")
    twin = Twin(site_scene_path(s, "cold", workdir=tmp_path), site=s)
    try:
        comp = c.COMPARTMENT_NOMINAL_W
        t_wc = planar(*comp)
        t = t_wc @ planar(*BASE_C)
        twin.reset(scenario=Scenario(seed=None, compartment_pose=comp,
                                     robot_start=(t[0, 3], t[1, 3], float(np.arctan2(t[1, 0], t[0, 0])))))
        twin.checker.sync(twin.model, twin.data)
        assert twin.dam_state() == "on_stand"
        stand = job_stands_c(s)[0]
        face = nominal_face_w(t_wc, stand)
        grip, _ = twin.site_pose(c.SITE_DAM_GRIP)  # the scene put the dam on the cold man-way's stand
        np.testing.assert_allclose(grip_tcp_pose_w(face, 0.0)[:3, 3], grip, atol=2e-4)
        plan = plan_pick(twin.checker, twin.arm_base_transform(), face, twin.state().q, HOME_Q)
        for seg in (plan.approach,):
            twin.step(int(execute(twin, seg) / c.TIMESTEP_S) + 100)
        twin.gripper_on()
        twin.step(int(execute(twin, plan.descend) / c.TIMESTEP_S) + 100)
        assert twin.state().sealed, twin.seal_check()
        for seg in (plan.lift, plan.carry):
            twin.step(int(execute(twin, seg) / c.TIMESTEP_S) + 100)
        twin.step(500)
        assert twin.state().dam_state == "held"
    finally:
        twin.close()
