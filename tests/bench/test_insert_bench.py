"""INSERT's re-placement for a clearer passage, as ``manway bench insert`` models it: where the
passage is refused from where the base stands inside the envelope, the base pose within reach
whose attach pose has the most clearance on the plant model is taken, the base re-placed there
and the passage planned again, scored on the truth from where the base then stands; where no
pose within reach gives the attach pose the margin, the refusal says so."""

import numpy as np
import pytest

from manway.bench import insert_bench as ib
from manway.planning import passage as ps
from manway.server.task.phases.insert import CANDIDATE_OFFSETS, Policy, clearest_base_c
from manway.twin import constants as c
from manway.twin.plant import scene_path

# seed 74501's targets 2 and 4 on a 0.40 m man-way: 2 is refused with the base 20 mm to the side
# and passes after the re-placement; 4's attach pose lies within the margin of the rim from
# every base pose within reach (docs/insert_bench_seed74501.json)
PASSES_REPLACED = np.array([0.3379, 0.117, 0.8029])
MARGIN_BOUND = np.array([0.3358, 0.1583, 0.8086])


@pytest.fixture(scope="module")
def policy():
    try:
        return Policy()
    except FileNotFoundError as e:
        pytest.skip(str(e))


def _plant_checker(base_c=ps.BASE_POSE_C):
    ck = ib._checker(c.SCENE_XML, ib._world(base_c), 0.01)
    ck.apply_plant(ib.plant_for(0.40))
    return ck


def test_the_clearest_base_pose_is_within_reach_and_the_checker_is_left_as_it_was():
    ck = _plant_checker((ps.BASE_POSE_C[0], ps.BASE_POSE_C[1] + 0.02, ps.BASE_POSE_C[2]))
    before = ck.data.qpos[ck.ids.base_qpos].copy()
    want, clear = clearest_base_c(ck, c.COMPARTMENT_NOMINAL_W, PASSES_REPLACED)
    assert np.array_equal(ck.data.qpos[ck.ids.base_qpos], before)
    d = want - np.array(ps.BASE_POSE_C)
    assert np.hypot(*d[:2]) <= 0.0142 + 1e-9 and abs(np.degrees(d[2])) <= 0.5 + 1e-9
    _, at_nominal = clearest_base_c(ck, c.COMPARTMENT_NOMINAL_W, PASSES_REPLACED, offsets=[(0.0, 0.0, 0.0)])
    assert clear >= at_nominal and clear >= ck.margin_m
    assert len(CANDIDATE_OFFSETS) == 27
    # the margin-bound attach pose: no base pose within reach clears it by the margin
    _, bound = clearest_base_c(ck, c.COMPARTMENT_NOMINAL_W, MARGIN_BOUND)
    assert bound < ck.margin_m
    why = ib._replace_for_clearance(ck, np.array(ps.BASE_POSE_C), MARGIN_BOUND, np.random.default_rng(0),
                                    np.array([0.001, 0.001, 0.001]))
    assert isinstance(why, str) and "10 mm margin" in why


@pytest.mark.slow
def test_a_passage_refused_from_the_base_20_mm_aside_passes_after_the_re_placement_on_the_truth(policy):
    path = scene_path(manway_diameter_m=0.40)
    env = (policy.ENVELOPE_M, policy.ENVELOPE_DEG)
    kw = dict(plant=ib.plant_for(0.40))
    off = (0.0, 0.02, 0.0)
    stay = ib.run_cell(policy.planner, path, off, PASSES_REPLACED[None], np.random.default_rng(5), env, replace=False,
                       **kw)
    assert stay["refused"] == 1 and stay["success"] == 0
    moved = ib.run_cell(policy.planner, path, off, PASSES_REPLACED[None], np.random.default_rng(5), env, **kw)
    assert moved["unsafe"] == 0 and moved["miss"] == 0
    # the verification of the path taken is part of what the plan spends outside its planning
    assert 0.0 < moved["verification_ms_median"] <= moved["outside_planning_ms_median"]
    assert moved["success"] == 1 and set(moved["methods"]) <= {f"replaced+{m}" for m in
                                                              ("policy", "final_approach", "rrtconnect")}
    bound = ib.run_cell(policy.planner, path, (0.0, 0.0, 0.0), MARGIN_BOUND[None], np.random.default_rng(5), env,
                        **kw)
    assert bound["refused"] == 1 and "margin" in bound["refusal_reasons"][0]


def test_offsets_parse_and_a_cells_noise_is_its_own():
    assert ib.parse_offsets(None) == list(ib.OFFSETS)
    assert ib.parse_offsets("0.02,0,0;0,0.01,-0.5") == [(0.02, 0.0, 0.0), (0.0, 0.01, -0.5)]
    with pytest.raises(ib.InvalidInputError, match="along_m,lateral_m,yaw_deg"):
        ib.parse_offsets("0.02,0")
    a = ib.cell_rng(7, "manway_0.40", (0.02, 0.0, 0.0)).normal(size=3)
    assert np.array_equal(a, ib.cell_rng(7, "manway_0.40", (0.02, 0.0, 0.0)).normal(size=3))
    for other in (ib.cell_rng(7, "manway_0.50", (0.02, 0.0, 0.0)), ib.cell_rng(7, "manway_0.40", (-0.02, 0.0, 0.0)),
                  ib.cell_rng(8, "manway_0.40", (0.02, 0.0, 0.0))):
        assert not np.array_equal(a, other.normal(size=3))


@pytest.mark.slow
def test_attach_as_the_task_runs_it_seats_a_passage_that_ended_beyond_the_tolerance():
    """The bench's ATTACH is the task's: the arm left where a passage planned from a base
    localised 1.1 mm / 0.1 deg off would end (INSERT's end over 3 mm from the attach pose on
    the truth, as seed 74800's one Ø0.40 miss), the close-range look and the correction
    seat the dam within the seating tolerance by the twin's own lock; a seat where the dam
    cannot be put refuses in words with nothing released."""
    from manway.planning.ik_numeric import solve_ik_numeric

    target = PASSES_REPLACED
    est = np.array(ps.BASE_POSE_C) + np.array([0.0011, 0.0008, np.radians(0.1)])
    scene = ps.PassageScene.nominal(tuple(est))
    q = solve_ik_numeric(scene.target_pose_arm(target), ps.GOAL_SEED_Q)
    assert q is not None
    plant = ib.plant_for(0.40)
    seater = ib.Seater(scene_path(manway_diameter_m=0.40), plant)
    try:
        r = seater.seat(q, np.array(ps.BASE_POSE_C), target, 11, localised_c=est)  # fused with ATTACH's look
        assert r["insert_end_m"] > c.ATTACH_TOL_M  # INSERT's end alone would be a miss
        assert r["seated"] and r["refused"] is None
        assert r["error_m"] <= c.ATTACH_TOL_M and r["error_deg"] <= c.ATTACH_TOL_DEG
        assert len(r["legs"]) == 2  # backed off to look, then onto the seat
        far = seater.seat(q, np.array(ps.BASE_POSE_C), target - 0.03 * ps.SEAT_NORMAL_C, 12)  # 30 mm deeper
        assert not far["seated"] and "nothing released" in far["refused"]
    finally:
        seater.close()


def test_beyond_the_envelope_the_base_is_re_placed_closed_loop_then_planned_as_insert_does(policy):
    """A base localised 40 mm along its heading (beyond the policy's 30 mm envelope): the
    bench re-places it as INSERT does (moves towards the policy's pose, re-localised, until
    within the envelope and half its distance) and plans and scores from where it then
    stands; a localisation too loose to ever come within the envelope refuses in words."""
    sigma = np.array([0.0008, 0.0008, np.radians(0.032)])
    true_c, est = ib._replace_into_envelope(policy, np.array(ps.BASE_POSE_C) + [0.04, 0.0, 0.0],
                                            np.random.default_rng(3), sigma)
    assert policy.within_envelope(est) and policy.offset(est)[0] <= policy.ENVELOPE_M / 2
    assert policy.offset(true_c)[0] < 0.01
    why = ib._replace_into_envelope(policy, np.array(ps.BASE_POSE_C) + [0.04, 0.0, 0.0], np.random.default_rng(3),
                                    np.array([0.3, 0.3, 0.3]))
    assert isinstance(why, str) and "still" in why and "envelope 30 mm" in why
    env = (policy.ENVELOPE_M, policy.ENVELOPE_DEG)
    cell = ib.run_cell(policy.planner, c.SCENE_XML, (0.04, 0.0, 0.0), PASSES_REPLACED[None], np.random.default_rng(5),
                       env, ib.plant_for(None), policy=policy)
    assert cell["replace"] == 1 and cell["success"] == 1 and cell["unsafe"] == 0
    assert all(m.startswith("re-placed+") for m in cell["methods"])
    before = ib.run_cell(policy.planner, c.SCENE_XML, (0.04, 0.0, 0.0), PASSES_REPLACED[None],
                         np.random.default_rng(5), env, ib.plant_for(None))
    assert before["replace"] == 1 and before["success"] == 0 and not before["methods"]  # not planned without it
