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
