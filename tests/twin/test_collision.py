"""The fast collision query agrees with MuJoCo's contacts and sees the man-way rim."""

import mujoco
import numpy as np
import pytest

from manway.twin import constants as c
from manway.twin.collision import CollisionChecker
from manway.twin.errors import InvalidInputError
from manway.twin.scenario import Scenario
from manway.twin.transforms import planar
from tests.twin.helpers import ik_world

IN_FRONT = Scenario(seed=None, compartment_pose=c.COMPARTMENT_NOMINAL_W, robot_start=(1.55, 0.0, 0.0))


def physics_contact(twin, q):
    d = twin.data
    d.qpos[twin.ids.arm_qpos] = q
    mujoco.mj_forward(twin.model, d)
    return len(twin.robot_contacts()) > 0


def test_query_agrees_with_mujoco_contacts(twin, rng):
    twin.reset(scenario=IN_FRONT)
    checker = CollisionChecker(twin.model, margin_m=0.0)
    checker.sync(twin.model, twin.data)
    lo, hi = c.JOINT_LIMITS_RAD[:, 0], c.JOINT_LIMITS_RAD[:, 1]
    qs = rng.uniform(lo, hi, (300, 6))
    fast = checker.in_collision(qs)
    slow = np.array([physics_contact(twin, q) for q in qs])
    assert 0.1 < fast.mean() < 0.9
    np.testing.assert_array_equal(fast, slow)


def manway_pose(twin, dz):
    """TCP pose (world) on the man-way axis, 5 cm past the wall centre, raised by dz."""
    t = twin.compartment_transform() @ planar(0, 0, 0)
    p = t @ np.array([c.MANWAY_CENTER_C[0] + 0.05, 0, c.MANWAY_CENTER_C[2] + dz, 1.0])
    pose = np.eye(4)
    pose[:3, :3] = t[:3, :3] @ np.array([[0, 0, 1], [0, -1, 0], [1, 0, 0.0]])
    pose[:3, 3] = p[:3]
    return pose


def test_query_finds_the_arm_touching_the_manway_rim(twin):
    twin.reset(scenario=IN_FRONT)
    checker = twin.checker
    checker.sync(twin.model, twin.data)
    q_home = twin.state().q
    q_centre = ik_world(twin, manway_pose(twin, 0.0), q_home)
    q_rim = ik_world(twin, manway_pose(twin, 0.19), q_centre)
    assert not checker.in_collision(q_centre)[0]
    assert checker.clearance(q_centre)[0] > 0.03
    assert checker.in_collision(q_rim)[0]
    assert any(other.startswith("rim_") for _, other, _ in checker.contacts(q_rim))


def test_margin_makes_the_query_conservative(twin):
    twin.reset(scenario=IN_FRONT)
    q = ik_world(twin, manway_pose(twin, 0.0), twin.state().q)
    gap = twin.checker.clearance(q)[0]
    tight = CollisionChecker(twin.model, margin_m=max(gap - 0.005, 0))
    loose = CollisionChecker(twin.model, margin_m=gap + 0.005)
    for ch in (tight, loose):
        ch.sync(twin.model, twin.data)
    assert not tight.in_collision(q)[0]
    assert loose.in_collision(q)[0]


@pytest.mark.parametrize("bad", [np.zeros(5), np.full((2, 6), np.nan), np.zeros((1, 7))])
def test_query_rejects_bad_input(twin, bad):
    with pytest.raises(InvalidInputError):
        twin.checker.in_collision(bad)


def test_held_dam_against_the_forearm_is_a_collision(twin):
    """The wrist's structural exclusions must not hide the held dam from the forearm."""
    q = np.array([1.853, -2.262, 1.484, 0.0, -2.363, -1.193])  # found in a pick: dam on the forearm
    checker = CollisionChecker(twin.model, margin_m=0.0)
    checker.sync(twin.model, twin.data)
    assert not any(o == "held_dam" for _, o, _ in checker.contacts(q))
    checker.set_holding(True)
    assert checker.in_collision(q)[0]
    assert any(r.startswith("link_4") and o == "held_dam" for r, o, _ in checker.contacts(q))


def test_held_dam_against_the_rim_is_a_collision(twin):
    """The held dam reaches past the gripper's own geometry; the query must still see it."""
    twin.reset(scenario=IN_FRONT)
    checker = CollisionChecker(twin.model, margin_m=0.0)
    checker.sync(twin.model, twin.data)
    q = ik_world(twin, manway_pose(twin, 0.12), twin.state().q)  # the gripper clears the rim
    assert not checker.in_collision(q)[0]
    checker.set_holding(True)  # the 0.25 m dam does not
    assert checker.in_collision(q)[0]
    assert any(o.startswith("rim_") for _, o, _ in checker.contacts(q))


def test_holding_without_a_pose_is_the_nominal_grasp_not_the_last_one(twin):
    """A campaign's next trial plans its pick with the nominal grasp; a pose synced from an
    earlier trial's grasp must not linger (it made the next pick collide with the stand)."""
    checker = CollisionChecker(twin.model, margin_m=0.0)
    g = checker._held
    nominal = checker.model.geom_pos[g].copy(), checker.model.geom_quat[g].copy()
    checker.set_holding(True, nominal[0] + [0.0, 0.0, 0.03], np.array([0.0, 1.0, 0.0, 0.0]))
    assert not np.allclose(checker.model.geom_pos[g], nominal[0])
    checker.set_holding(True)
    assert np.allclose(checker.model.geom_pos[g], nominal[0]) and np.allclose(checker.model.geom_quat[g], nominal[1])


def test_the_margin_holds_between_geoms_in_other_bodies():
    """MuJoCo's midphase culls body pairs by the body margins; the checker grows them with its
    geom margins, so the gripper a few mm inside the margin of the seat plate (a body of its
    own) is a collision, and the contact names it."""
    from manway.planning import passage as ps

    scene = ps.PassageScene.nominal()
    q = ps.goal_configuration(scene, scene.checker(0.0), ps.TARGET_SITE_C)
    ck = scene.checker(0.0, holding=False)
    m, d = ck.model, ck.data
    d.qpos[ck.ids.arm_qpos] = q
    mujoco.mj_kinematics(m, d)
    plate = m.geom("seat_plate").id
    gap = min(mujoco.mj_geomDistance(m, d, int(g), plate, 0.2, None) for g in ck.ids.robot_geoms)
    assert 0.02 < gap < 0.1  # the cups behind the 30 mm dam
    ck.set_margin(gap + 0.005)
    assert ck.in_collision(q)[0]
    assert any(o == "seat_plate" for _, o, _ in ck.contacts(q))
    assert ck.clearance(q, max_distance_m=0.2)[0] <= gap + 1e-6


def test_the_held_dam_has_its_own_margin_against_the_seat_plate():
    """At the attach pose the dam face is 5 mm from the seat plate by design: no collision at
    the default seat margin (0), a collision at 10 mm, and the clearance says 5 mm when asked."""
    from manway.planning import passage as ps

    scene = ps.PassageScene.nominal()
    q = ps.goal_configuration(scene, scene.checker(0.0), ps.TARGET_SITE_C)
    assert not scene.checker(0.015).in_collision(q)[0]
    strict = scene.checker(0.015, seat_margin_m=0.010)
    assert strict.in_collision(q)[0]
    assert any(o == "seat_plate" for r, o, _ in [(a, b, x) for a, b, x in strict.contacts(q)] if r == "held_dam")
    assert strict.clearance(q, include_seat=True)[0] == pytest.approx(c.SEAT_STANDOFF_M, abs=2e-4)
    assert strict.clearance(q)[0] > 0.02
    with pytest.raises(InvalidInputError):
        CollisionChecker(strict.model, 0.01, seat_margin_m=-0.001)


# --- agreement with a brute-force reference over thousands of poses (tests/twin/collision_reference.py)

BAND_M = 5e-4  # poses whose nearest pair lies within this of its threshold are numerically ambiguous


@pytest.fixture(scope="module")
def passage_poses():
    """Arm configurations [rad] along the committed policy's passages to 8 targets, each frame
    jittered (0.02-0.08 rad): the dam in the man-way, near the rim and the seat plate."""
    from manway.planning import passage as ps
    from manway.planning.ppo_planner import PolicyPlanner
    from manway.planning.train_policy import load_policy

    policy, cfg = load_policy("passage_dagger")
    planner = PolicyPlanner(policy, cfg, final_approach=False)
    rng = np.random.default_rng(23)
    frames = np.concatenate([planner.rollout(t).qs for t in ps.sample_targets(rng, 8)])
    picks = frames[rng.integers(0, len(frames), 2400)]
    return picks + rng.normal(0.0, 1.0, picks.shape) * rng.uniform(0.02, 0.08, (len(picks), 1))


def uniform_poses(n: int, seed: int) -> np.ndarray:
    lo, hi = c.JOINT_LIMITS_RAD[:, 0], c.JOINT_LIMITS_RAD[:, 1]
    return np.random.default_rng(seed).uniform(lo, hi, (n, 6))


def _agreement(ck, qs):
    """(checker says, reference says, reference nearest-to-threshold, kinds hit) over ``qs``."""
    from tests.twin.collision_reference import Reference

    ref = Reference(ck)
    thr, kinds = ref.thresholds(), ref.kinds()
    fast = ck.in_collision(qs)
    truth, ambiguous, hits = np.zeros(len(qs), bool), np.zeros(len(qs), bool), {}
    for i, q in enumerate(qs):
        slack = ref.distances(q) - thr  # < 0: that pair collides
        truth[i] = bool((slack < 0).any())
        ambiguous[i] = bool((slack < -BAND_M).any()) != bool((slack < BAND_M).any())  # the band decides
        for k in set(kinds[slack < 0]):
            hits[k] = hits.get(k, 0) + 1
    return fast, truth, ambiguous, hits


def _assert_agree(fast, truth, ambiguous, qs):
    ok = ~ambiguous
    bad = np.flatnonzero(ok & (fast != truth))
    assert ambiguous.mean() < 0.01, f"{ambiguous.sum()} of {len(qs)} poses within {BAND_M * 1e3} mm of a threshold"
    assert bad.size == 0, (f"{bad.size} of {ok.sum()} poses disagree (checker, reference): "
                           f"{[(int(i), bool(fast[i]), bool(truth[i])) for i in bad[:5]]}")


@pytest.mark.parametrize("margin", [0.0, 0.015])
def test_the_held_dam_passage_agrees_with_the_reference(passage_poses, margin):
    """2400 poses in and around the man-way and 1500 over the joint range with the dam held, at
    0 and the policy's 15 mm: the checker says collision exactly where some pair is closer than
    its rule."""
    from manway.planning import passage as ps

    qs = np.concatenate([passage_poses, uniform_poses(1500, 2324)])
    ck = ps.PassageScene.nominal().checker(margin, holding=True)
    fast, truth, ambiguous, hits = _agreement(ck, qs)
    _assert_agree(fast, truth, ambiguous, qs)
    assert 0.1 < truth[:len(passage_poses)].mean() < 0.9
    for kind in ("env", "seat", "held_robot", "self", "floor"):  # rim and wall, seat plate, the arm
        assert hits.get(kind, 0) >= 20, hits


def test_the_arm_alone_agrees_with_the_reference_over_the_joint_range(passage_poses):
    """1500 uniform poses (floor, stand, wall, self) and the passage poses without the dam held,
    against the free dam on its stand, at a 10 mm margin and a 5 mm seat margin."""
    from manway.planning import passage as ps

    qs = np.concatenate([uniform_poses(1500, 2323), passage_poses[:1000]])
    ck = ps.PassageScene.nominal().checker(0.010, holding=False, seat_margin_m=0.005)
    fast, truth, ambiguous, hits = _agreement(ck, qs)
    _assert_agree(fast, truth, ambiguous, qs)
    for kind in ("env", "floor", "self", "seat", "dam"):
        assert hits.get(kind, 0) >= 10, hits


def test_clearance_matches_mj_geom_distance_within_a_millimetre(passage_poses):
    """The query's clearance against the smallest mj_geomDistance over the pairs it measures,
    wherever the robot is clear (the held dam's seat plate only when included)."""
    from manway.planning import passage as ps
    from tests.twin.collision_reference import DIST_MAX_M, Reference

    ck = ps.PassageScene.nominal().checker(0.0, holding=True)
    ref = Reference(ck)
    mask = ref.clearance_mask()
    seat = np.array([p.kind == "seat" and not p.clearance for p in ref.pairs])  # the held dam on the seat plate
    qs = passage_poses[::3]
    got = ck.clearance(qs, max_distance_m=DIST_MAX_M)
    got_seat = ck.clearance(qs, max_distance_m=DIST_MAX_M, include_seat=True)
    errs, near = [], 0
    for i, q in enumerate(qs):
        dist = ref.distances(q)
        want_seat = dist[mask | seat].min()
        on_seat = dist[seat]
        want = min(dist[mask].min(), on_seat[on_seat < 0].min(initial=np.inf))  # counts where overlapped
        if want > 0:
            errs.append(abs(got[i] - want))
            near += want < 0.05
            if want_seat > 0:
                errs.append(abs(got_seat[i] - want_seat))
        else:
            assert got[i] <= 1e-3, (i, got[i], want)
    assert len(errs) > 400 and near > 100
    assert max(errs) < 1e-3, f"worst {max(errs) * 1e3:.2f} mm"


def test_small_steps_toward_contact_agree_with_the_reference(passage_poses):
    """The box-box check remembers its slack between queries; walking in small steps from the
    policy's frames into the jittered poses (the rollout's pattern) must not outrun it."""
    from manway.planning import passage as ps

    ck = ps.PassageScene.nominal().checker(0.015, holding=True)
    rng = np.random.default_rng(2325)
    ends = passage_poses[rng.choice(len(passage_poses), 60, replace=False)]
    starts = ends + rng.normal(0.0, 0.05, ends.shape)
    s = np.linspace(0.0, 1.0, 40)[:, None]
    walk = np.concatenate([a + s * (b - a) for a, b in zip(starts, ends, strict=True)])
    fast = np.array([ck.collides(q) for q in walk])  # one query after another, as a rollout asks
    _, truth, ambiguous, hits = _agreement(ps.PassageScene.nominal().checker(0.015, holding=True), walk)
    _assert_agree(fast, truth, ambiguous, walk)
    assert 0.05 < truth.mean() < 0.95 and hits.get("env", 0) > 50
