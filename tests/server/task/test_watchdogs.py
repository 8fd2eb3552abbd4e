"""The man-way guard: an object in the opening, seen in the self-filtered depth stream,
holds the arm before it gets there; a clear man-way (the arm's own body and the held dam
in view) raises nothing."""

import pytest

from manway.planning import passage as ps
from manway.server.task.sim import SimLoop
from manway.server.task.watchdogs import ManwayGuard
from manway.twin import constants as c
from manway.twin.transforms import planar_of
from manway.twin.twin import Twin


@pytest.fixture
def setup():
    twin = Twin()
    twin.reset()
    scene = ps.PassageScene.nominal()
    twin.data.qpos[twin.ids.base_qpos] = scene.base_pose_world()
    twin.checker.sync(twin.model, twin.data)
    sim = SimLoop(twin, realtime_factor=0.0, lockstep=True)
    sim.start()
    t = twin.compartment_transform()
    guard = ManwayGuard(sim)
    sim.on_step.append(guard)
    yield sim, twin, guard, t
    sim.stop()
    twin.close()


def _move_towards_the_manway(twin):
    q = ps.HOME_Q.copy()
    q[1] += 0.15  # a slow shoulder move: the TCP stays in front of the plane for a while
    twin.move_joints(q, 0.1)


def test_clear_manway_raises_nothing_while_the_arm_moves(setup):
    sim, twin, guard, t_wc = setup
    with guard.watching(planar_of(t_wc)):
        with sim.access():
            _move_towards_the_manway(twin)
        sim.wait_until(lambda tw: False if tw.time < 0.6 else True, 5.0)
    assert guard.checks >= 4 and sim.alarm is None


def test_object_in_the_manway_holds_the_arm_with_the_reason(setup):
    sim, twin, guard, t_wc = setup
    with sim.access():
        twin.place_intruder(t_wc[:3, :3] @ (c.MANWAY_CENTER_C + [0.05, 0.03, -0.02]) + t_wc[:3, 3])
        _move_towards_the_manway(twin)
    with guard.watching(planar_of(t_wc)), pytest.raises(Exception, match="man-way is obstructed"):
        sim.wait_until(lambda tw: not tw.arm_moving and tw.time > 1.0, 5.0)
    with sim.access():
        assert "man-way is obstructed" in sim.alarm
        assert not twin.arm_moving  # held
        assert twin.robot_contacts() == []
    with sim.access():
        twin.place_intruder(None)  # parked out of the scene again
        assert twin.data.mocap_pos[0][2] < -1.0


def test_the_guard_keeps_looking_after_the_twin_is_reset(setup):
    """A reset starts simulated time again; a schedule kept from before must not blind the
    guard (in a campaign every trial after a worker's first was unguarded for a while)."""
    sim, twin, guard, t_wc = setup
    with guard.watching(planar_of(t_wc)):
        with sim.access():
            _move_towards_the_manway(twin)
        sim.wait_until(lambda tw: tw.time > 0.5, 5.0)
        with sim.access():
            twin.reset()
            twin.data.qpos[twin.ids.base_qpos] = ps.PassageScene.nominal().base_pose_world()
            twin.place_intruder(t_wc[:3, :3] @ (c.MANWAY_CENTER_C + [0.05, 0.0, 0.0]) + t_wc[:3, 3])
            _move_towards_the_manway(twin)
        with pytest.raises(Exception, match="man-way is obstructed"):
            sim.wait_until(lambda tw: tw.time > 0.3, 5.0)


def test_the_guard_looks_only_while_it_watches(setup):
    sim, twin, guard, t_wc = setup
    with guard.watching(planar_of(t_wc)):
        pass  # a block that ended: the guard no longer watches
    with sim.access():
        twin.place_intruder(t_wc[:3, :3] @ (c.MANWAY_CENTER_C + [0.05, 0.0, 0.0]) + t_wc[:3, 3])
        _move_towards_the_manway(twin)
    sim.wait_until(lambda tw: tw.time > 0.6, 5.0)
    assert guard.checks == 0 and sim.alarm is None
    with pytest.raises(Exception, match="compartment_w must have shape"):
        with guard.watching((1.0, 2.0)):
            pass


@pytest.fixture
def setup_040():
    """The guard on a twin built with a 0.40 m man-way (the design has 0.45 m)."""
    from manway.twin.plant import scene_path

    twin = Twin(scene_path(1.0, 0.40))
    twin.reset()
    twin.data.qpos[twin.ids.base_qpos] = ps.PassageScene.nominal().base_pose_world()
    twin.checker.sync(twin.model, twin.data)
    sim = SimLoop(twin, realtime_factor=0.0, lockstep=True)
    sim.start()
    guard = ManwayGuard(sim)
    sim.on_step.append(guard)
    yield sim, twin, guard, twin.compartment_transform()
    sim.stop()
    twin.close()


def _measured_040(t_wc):
    """The plant model a PERCEIVE that fitted the 0.40 m man-way 3 mm wide would give."""
    from manway.twin.plant_model import PlantModel

    ab = {"model": "as_built", "manway_diameter_m": 0.403, "manway_z_m": 1.151, "seen": {"r": True, "zc": True},
          "y_spread_m": 0.002}
    return PlantModel.from_perception(planar_of(t_wc), ab, 1)


def test_a_measured_040_m_man_way_raises_no_hold_where_the_design_would(setup_040):
    sim, twin, guard, t_wc = setup_040
    with guard.watching(planar_of(t_wc), _measured_040(t_wc)):
        with sim.access():
            _move_towards_the_manway(twin)
        sim.wait_until(lambda tw: tw.time >= 0.6, 5.0)
    assert guard.checks >= 4 and sim.alarm is None
    # judged against the design's 0.45 m opening, the real rim lies inside it: a false hold
    with sim.access():
        twin.reset()
        twin.data.qpos[twin.ids.base_qpos] = ps.PassageScene.nominal().base_pose_world()
    guard._next = 0.0
    with guard.watching(planar_of(t_wc)), pytest.raises(Exception, match="man-way is obstructed"):
        with sim.access():
            _move_towards_the_manway(twin)
        sim.wait_until(lambda tw: tw.time >= 0.6, 5.0)


def test_an_unseen_object_in_a_measured_040_m_man_way_still_holds_the_arm(setup_040):
    sim, twin, guard, t_wc = setup_040
    with sim.access():
        twin.place_intruder(t_wc[:3, :3] @ (c.MANWAY_CENTER_C + [0.05, 0.03, -0.02]) + t_wc[:3, 3])
        _move_towards_the_manway(twin)
    with guard.watching(planar_of(t_wc), _measured_040(t_wc)), pytest.raises(Exception, match="man-way is obstructed"):
        sim.wait_until(lambda tw: not tw.arm_moving and tw.time > 1.0, 5.0)
    with sim.access():
        assert "man-way is obstructed" in sim.alarm and not twin.arm_moving
        assert twin.robot_contacts() == []
