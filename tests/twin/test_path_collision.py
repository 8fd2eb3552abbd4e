"""The whole-path query (twin/path_collision.py) names the first colliding point and the
minimum clearance exactly as the point-by-point queries do, near contact and after the
obstacles change."""

import mujoco
import numpy as np
import pytest

from manway.planning import passage as ps
from manway.planning.trajectory import densify
from manway.twin import constants as c
from manway.twin.path_kinematics import PathKinematics
from manway.twin.path_pairs import pairs_for
from tests.twin import path_cases


@pytest.fixture(scope="module")
def passages():
    return path_cases.passages(3, seed=41)


def point_by_point(ck, dense, max_distance_m=0.3, include_seat=False):
    """The reference: (first colliding index or None, min clearance or None)."""
    col = ck.in_collision(dense)
    if col.any():
        return int(np.argmax(col)), None
    return None, ck.min_clearance(dense, max_distance_m, include_seat)


def assert_same(ck, dense, **kw):
    want = point_by_point(ck, dense, **kw)
    got = ck.check_path(dense, **kw)
    assert got.first_collision == want[0], f"first collision {got.first_collision}, point by point {want[0]}"
    if want[1] is not None:
        assert got.min_clearance_m == pytest.approx(want[1], abs=1e-9)
    return got, want


def test_the_path_kinematics_are_mujocos(passages):
    ck = ps.PassageScene.nominal().checker(0.01)
    q = densify(passages[0])
    kin = PathKinematics(ck.model, ck.ids.arm_qpos)
    mujoco.mj_kinematics(ck.model, ck.data)
    x, r = kin.geom_frames(ck.data, q, ck._side)
    for k in range(0, len(q), 50):
        ck.data.qpos[ck._arm] = q[k]
        mujoco.mj_kinematics(ck.model, ck.data)
        np.testing.assert_allclose(x[k], ck.data.geom_xpos[ck._side], atol=1e-12)
        np.testing.assert_allclose(r[k].reshape(-1, 9), ck.data.geom_xmat[ck._side], atol=1e-12)


@pytest.mark.parametrize("holding", [True, False])
def test_every_contact_mujoco_reports_is_a_screened_pair(holding):
    """The pairs the query bounds hold every pair MuJoCo's broad- and midphase let through."""
    ck = ps.PassageScene.nominal().checker(0.015, holding=holding)
    pairs = pairs_for(ck)
    side = {int(g): i for i, g in enumerate(ck._side)}
    other = {int(g): j for j, g in enumerate(pairs.others)}
    selfs = {tuple(p) for p in pairs.self_pairs.tolist()}
    m, d = ck.model, ck.data
    lo, hi = c.JOINT_LIMITS_RAD[:, 0], c.JOINT_LIMITS_RAD[:, 1]
    seen = 0
    for q in np.random.default_rng(5).uniform(lo, hi, (600, 6)):
        d.qpos[ck._arm] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        for k in range(d.ncon):
            a, b = int(d.contact.geom1[k]), int(d.contact.geom2[k])
            if a not in side:
                a, b = b, a
            assert a in side, f"contact without a robot geom: {m.geom(a).name}, {m.geom(b).name}"
            if b in side:
                assert tuple(sorted((side[a], side[b]))) in selfs, (m.geom(a).name, m.geom(b).name)
            else:
                assert pairs.env_screen[side[a], other[b]] > d.contact.dist[k], (m.geom(a).name, m.geom(b).name)
            seen += 1
    assert seen > 300


@pytest.mark.parametrize("margin_m", [0.0, 0.010, 0.015])
def test_near_contact_paths_agree_with_the_point_by_point_query(passages, margin_m):
    ck = ps.PassageScene.nominal().checker(margin_m)
    cases = path_cases.near_contact(passages, seed=int(margin_m * 1e4) + 7)
    outcomes = [assert_same(ck, densify(p))[1][0] is None for p in cases]
    assert 0 < sum(outcomes) < len(outcomes)  # some collide, some are free


def test_the_free_dam_the_seat_and_the_cap(passages):
    """Without the dam held (the free dam is an obstacle), with the seat plate counted, and a
    clearance cap below the true minimum."""
    free = ps.PassageScene.nominal().checker(0.010, holding=False)
    dense = densify(passages[1])
    got, _ = assert_same(free, dense)
    assert got.min_clearance_m > 0.01
    held = ps.PassageScene.nominal().checker(0.0)
    got, want = assert_same(held, dense, include_seat=True)
    capped = held.check_path(dense, max_distance_m=want[1] / 2)
    assert capped.min_clearance_m == want[1] / 2


def test_the_obstacles_are_read_at_every_query(passages):
    """Moving the compartment or resizing the rim (an as-built man-way) between queries of one
    checker is seen by the next query."""
    ck = ps.PassageScene.nominal().checker(0.010)
    dense = densify(passages[2])
    before, _ = assert_same(ck, dense)
    m = ck.model
    rims = [g for g in range(m.ngeom) if m.geom(g).name.startswith("rim_")]
    m.geom_size[rims, 0] += 0.03  # a thicker, narrower rim
    m.geom_rbound[rims] = np.linalg.norm(m.geom_size[rims], axis=1)
    after, want = assert_same(ck, dense)
    assert want[0] is not None or want[1] < before.min_clearance_m - 0.01
    m.geom_size[rims, 0] -= 0.03
    m.geom_rbound[rims] = np.linalg.norm(m.geom_size[rims], axis=1)
    b = ck.ids.compartment_body
    m.body_pos[b, 1] += 0.02  # the compartment 20 mm to the side
    moved, want = assert_same(ck, dense)
    assert want[0] is not None or abs(want[1] - before.min_clearance_m) > 1e-3


def test_short_paths(passages):
    """One point (free, colliding), two points, none: the same answers as point by point."""
    ck = ps.PassageScene.nominal().checker(0.010)
    goal = ps.goal_configuration(ps.PassageScene.nominal(), ck, ps.TARGET_SITE_C)
    through = goal + [0.4, 0, 0, 0, 0, 0]  # the forearm through the front wall
    for dense in (goal[None], through[None], np.array([goal, through]), np.array([through, goal]),
                  np.zeros((0, 6))):
        assert_same(ck, dense)
