"""The passage task built from a site's man-way (issue #25): the testbed's site file gives
the testbed's geometry exactly; another site's gives its own opening and seat, the expert's
path goes through that opening to that seat, and a short DAgger run trains on it."""

import json

import numpy as np
import pytest

from manway.planning import passage as ps
from manway.planning.reward import passes_waypoint
from manway.twin.site import load_site


def test_the_testbed_site_gives_the_testbed_geometry_exactly(tmp_path):
    g = ps.PassageGeometry.from_site(load_site("testbed"), workdir=tmp_path)
    t = ps.PassageGeometry.testbed()
    assert t.is_testbed and not g.is_testbed and t.model_path is None
    assert np.allclose(g.target_site_c, ps.TARGET_SITE_C, atol=1e-12)
    assert np.allclose(g.target_quat_c, ps.TARGET_QUAT_C, atol=1e-8)
    assert np.allclose(g.axes_c, ps.region_axes(), atol=1e-12)
    assert np.allclose(g.waypoint_c, t.waypoint_c) and g.opening_radius_m == t.opening_radius_m
    assert g.base_pose_c == ps.BASE_POSE_C
    # the default scene is the testbed's: the module's samplers are the geometry's
    assert np.array_equal(ps.PassageScene.nominal().sample_targets(np.random.default_rng(1), 5),
                          ps.sample_targets(np.random.default_rng(1), 5))


def test_a_site_geometry_is_its_own_opening_and_seat(tmp_path):
    from manway.planning.irm import target_in_compartment
    from manway.twin.plant import site_scene_path
    from manway.twin.twin import Twin

    site = load_site("two_42cm_thin")
    g = ps.PassageGeometry.from_site(site, "hot", workdir=tmp_path)
    assert g.record == {"site": "two_42cm_thin", "sha256": site.sha256, "manway": "hot", "seat": 0}
    assert g.opening_radius_m == pytest.approx(0.21) and g.wall_thickness_m == pytest.approx(0.08)
    assert np.allclose(g.waypoint_c, [0.04, 0.0, 1.10])
    twin = Twin(site_scene_path(site, "hot", workdir=tmp_path), site=site)
    try:
        twin.reset(seed=0)
        t = target_in_compartment(twin)  # the twin's own attach site, in C
    finally:
        twin.close()
    assert np.allclose(g.target_site_c, t[:3, 3], atol=1e-6)
    from manway.twin.transforms import quat_to_mat

    assert np.allclose(quat_to_mat(g.target_quat_c), t[:3, :3], atol=1e-6)
    assert np.linalg.norm(g.target_site_c - ps.TARGET_SITE_C) > 0.05  # not the testbed's seat
    # the region is about the site's seat; the bad call is named
    pts = g.sample_targets(np.random.default_rng(0), 50)
    assert np.all(np.abs((pts - g.target_site_c) @ g.axes_c[:2].T) <= ps.REGION_UV_M + 1e-12)
    with pytest.raises(Exception, match="no man-way 'side'"):
        ps.PassageGeometry.from_site(site, "side", workdir=tmp_path)


@pytest.mark.slow  # the site's IRM, a 2-seed passage search and one tiny DAgger round (~1 min idle)
def test_a_short_site_training_runs_on_the_sites_scene(tmp_path):
    """The expert's path for a target of the site's region goes in through the site's
    opening and ends at that target (the site's seat), collision-free in the site's model;
    a DAgger run on that geometry (one round: its budget stops the next) writes a record
    that names the site, and the site's policy loads back only for that file and man-way."""
    from manway.planning.expert import plan_passage, target_path
    from manway.planning.train_policy import load_site_policy, train_site_policy
    from manway.site_prepare import _source_root, passage_geometry
    from manway.twin.errors import InvalidInputError, NotFoundError, StateError

    site = load_site("two_42cm_thin")
    out = tmp_path / "policies"
    rec = train_site_policy("two_42cm_thin", "hot", out, command="test", dagger_overrides=dict(
        rounds=3, envs=6, fit_steps=20, final_fit_steps=0, val_targets=3, passage_seeds=2), budget_minutes=1e-3)
    assert len(rec["dagger"]["rounds"]) == 1  # the budget: no second round that would end past it
    meta = json.loads((out / "passage_dagger_hot.json").read_text())
    assert meta["site"]["sha256"] == site.sha256 and meta["site"]["manway"] == "hot"
    assert meta["command"] == "test" and meta["training_wall_s"] > 0 and meta["training_cpu_s"] > 0
    assert meta["warm_start"] == "passage_dagger" and meta["geometry"]["source"]["site"] == "two_42cm_thin"
    assert rec["dagger"]["passage"]["margin_m"] == pytest.approx(0.04)  # the 0.42 m opening's
    policy, cfg, g = load_site_policy(site, "hot", out)
    assert cfg.max_steps == 360 and g.opening_radius_m == pytest.approx(0.21)
    with pytest.raises(NotFoundError, match="cold"):
        load_site_policy(site, "cold", out)
    # INSERT's component takes that policy, its seat and its base pose, for that man-way only
    from manway.server.task.phases.insert import Policy

    ins = Policy(site=site, manway="hot", policy_dir=out)
    assert ins.name == "two_42cm_thin/passage_dagger_hot" and ins.planner.geometry.record == g.record
    assert np.allclose(ins.target_site_c, g.target_site_c) and np.allclose(ins.base_pose_c, g.base_pose_c)
    assert np.allclose(ps.grasp_target_c(geometry=g), g.target_site_c)
    assert Policy(site=site, manway="cold", policy_dir=out).name == "passage_dagger"  # none trained there
    assert np.allclose(Policy().target_site_c, ps.TARGET_SITE_C)
    other = load_site("two_50cm_deep")  # another file: the hot man-way's policy there is not this one
    assert other.manway("hot")
    with pytest.raises(StateError, match="trained for site 'two_42cm_thin'"):
        load_site_policy(other, "hot", out)
    with pytest.raises(InvalidInputError, match="inside the source tree"):
        train_site_policy("two_42cm_thin", "hot", _source_root() / "tmp_policies")

    # the expert on that geometry
    g = passage_geometry(site, tmp_path / "scenes")
    scene = ps.PassageScene.nominal(geometry=g)
    ck0 = scene.checker(0.0)
    passage = plan_passage(scene, 0.04, seeds=range(2), log=lambda m: None)
    q_seed = np.vstack([ps.goal_configuration(scene, ck0, g.target_site_c), ps.GOAL_SEED_Q])
    paths = [(p, target_path(passage.vias, scene, ck0, p, q_seed))
             for p in g.sample_targets(np.random.default_rng(4), 8)]
    paths = [(p, q) for p, q in paths if q is not None]
    assert len(paths) >= 3
    for p, q in paths:
        tcp = scene.tcp_c(q)
        assert np.linalg.norm(tcp[-1] - p) < 1e-3  # ends at the site's seat target
        crossed = passes_waypoint(tcp[:-1], tcp[1:], g.waypoint_c, g.opening_radius_m)
        assert crossed.sum() == 1  # in through the site's opening, once
        assert not ck0.in_collision(q).any()  # in the site's own model


def test_attach_judges_the_dam_against_the_policys_own_seat(tmp_path):
    """ATTACH's pose-chain prior and error (server/task/phases/attach.py) on a site policy's
    geometry are that site's seat; on none (the committed policy) the testbed's, as before."""
    from manway.server.task.phases.attach import chain_seat_arm, measured_error
    from manway.twin.site import seat_transform

    site = load_site("two_42cm_thin")
    g = ps.PassageGeometry.from_site(site, "cold", workdir=tmp_path)  # C at the cold man-way
    base = ps.BASE_POSE_C
    assert np.allclose(chain_seat_arm(base, geometry=ps.PassageGeometry.testbed()), chain_seat_arm(base), atol=1e-12)
    seat_c = seat_transform(site.manway("cold").nozzle.seats[0])
    seat_c[1, 3] -= site.manway("cold").center_m[0]
    arm_from_c = np.linalg.inv(ps.PassageScene.nominal(base).c_from_arm)
    assert np.allclose(chain_seat_arm(base, geometry=g), arm_from_c @ seat_c, atol=1e-9)
    # the arm at the site's attach pose: no error against that seat, a large one against the testbed's
    g = ps.PassageGeometry.from_site(site, "hot", workdir=tmp_path)
    scene = ps.PassageScene.nominal(geometry=g)
    q = ps.goal_configuration(scene, scene.checker(0.0), g.target_site_c)
    err_m, err_deg = measured_error(base, q, ps.NOMINAL_GRASP_M, geometry=g)
    assert err_m < 1e-5 and err_deg < 1e-3
    assert measured_error(base, q, ps.NOMINAL_GRASP_M)[0] > 0.05


def test_a_seat_turned_off_the_axis_is_reached_with_the_wrist_turned_over(tmp_path):
    """two_42cm_thin's cold seat (turned 10 deg, 0.14 m off its axis), from the base pose the
    training stands at: GOAL_SEED_Q's branch puts link 4 into the rim, the goal IK then takes
    the wrist turned over (clear, the TCP on the target); the testbed's goal stays the first
    seed's answer."""
    from manway.planning.ik_numeric import solve_ik_numeric
    from manway.twin.transforms import wrap_angle

    site = load_site("two_42cm_thin")
    g = ps.PassageGeometry.from_site(site, "cold", workdir=tmp_path)
    scene = ps.PassageScene.nominal(geometry=g)
    ck = scene.checker(0.0)
    target = scene.target_pose_arm(g.target_site_c)
    q0 = solve_ik_numeric(target, ps.GOAL_SEED_Q)
    assert q0 is not None and ck.in_collision(q0)[0]
    q = ps.goal_configuration(scene, ck, g.target_site_c)
    assert not ck.in_collision(q)[0]
    assert np.linalg.norm(scene.tcp_c(q[None])[0] - g.target_site_c) < 1e-4
    assert abs(float(wrap_angle(q[3] - q0[3]))) > 2.5  # joint 4 a half turn from the first seed's
    tb = ps.PassageScene.nominal()
    q_tb = ps.goal_configuration(tb, tb.checker(0.0), ps.TARGET_SITE_C)
    assert np.array_equal(q_tb, solve_ik_numeric(tb.target_pose_arm(ps.TARGET_SITE_C), ps.GOAL_SEED_Q))


def test_a_seat_with_no_way_there_is_refused_in_words(tmp_path):
    """A seat out of the arm's reach from the base pose the training stands at (the hot seat
    of two_42cm_thin with the base 0.8 m farther back): training refuses with the target
    named (prepare then ends that man-way blocked with the reason), nothing is saved."""
    from manway.twin.errors import PlanningError

    site = load_site("two_42cm_thin")
    far = (ps.BASE_POSE_C[0] - 0.8, ps.BASE_POSE_C[1], ps.BASE_POSE_C[2])
    g = ps.PassageGeometry.from_site(site, "hot", base_pose_c=far, workdir=tmp_path)
    scene = ps.PassageScene.nominal(geometry=g)
    with pytest.raises(PlanningError, match=r"no collision-free IK solution for the target \[0.3052"):
        ps.goal_configuration(scene, scene.checker(0.0), g.target_site_c)
