"""The fast collision query agrees with MuJoCo's contacts and sees the man-way rim."""

import mujoco
import numpy as np
import pytest

from tests.twin.helpers import ik_world
from twin import constants as c
from twin.collision import CollisionChecker
from twin.errors import InvalidInputError
from twin.scenario import Scenario
from twin.transforms import planar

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
    from planning import passage as ps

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
    from planning import passage as ps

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
