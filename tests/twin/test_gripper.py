"""The VGC10 model: grips only on the dam's face, carries it, releases it on command."""

import numpy as np

from manway.twin import constants as c
from manway.twin.scenario import Scenario
from manway.twin.transforms import quat_to_mat
from tests.twin.helpers import ik_world, move_and_settle, tool_down_pose

NEAR_STAND = Scenario(seed=None, compartment_pose=c.COMPARTMENT_NOMINAL_W,
                      robot_start=(1.45, -0.80, 0.0))


def grip_pose(twin, height):
    """World TCP pose ``height`` [m] above the dam's grip face, tool down, along the dam."""
    pos, quat = twin.site_pose(c.SITE_DAM_GRIP)
    r = quat_to_mat(quat)
    yaw = np.arctan2(r[1, 0], r[0, 0])
    t = tool_down_pose(pos + [0, 0, height], yaw)
    return t


def test_pick_carry_release(twin):
    twin.reset(scenario=NEAR_STAND)
    q_home = twin.state().q
    q_pre = ik_world(twin, grip_pose(twin, 0.06), q_home)
    move_and_settle(twin, q_pre)
    twin.gripper_on()
    twin.step(100)
    s = twin.state()
    assert s.vacuum_on and not s.sealed, "must not seal 6 cm above the part"
    q_grip = ik_world(twin, grip_pose(twin, 0.001), q_pre)
    move_and_settle(twin, q_grip, speed=0.2)
    s = twin.state()
    assert s.sealed and s.dam_state == "held"
    assert s.vacuum_kpa > 0.9 * c.VACUUM_MAX_KPA
    # carry: lift 25 cm, then one second of lateral motion
    q_up = ik_world(twin, grip_pose(twin, 0.25), q_grip)
    move_and_settle(twin, q_up, speed=0.5, settle_s=0.0)
    tcp0, _ = twin.tcp_pose()
    rel0 = twin.state().dam_pos - tcp0
    q_side = q_up + np.array([1.0, 0, 0, 0, 0, 0])
    dur = twin.move_joints(q_side, speed=0.6)
    assert dur >= 1.0
    worst = 0.0
    for _ in range(int(dur / 0.002)):
        twin.step()
        tcp, _ = twin.tcp_pose()
        worst = max(worst, np.linalg.norm((twin.state().dam_pos - tcp) - rel0))
    assert twin.state().dam_state == "held"
    assert worst < 0.01, f"dam slid {worst * 1000:.1f} mm in the cups"
    lifted = twin.state().dam_pos[2]
    twin.gripper_off()
    twin.step(500)
    s = twin.state()
    assert not s.sealed and s.dam_state == "loose"
    assert s.dam_pos[2] < lifted - 0.2, "released dam must fall"


def test_gripper_on_in_free_air_never_seals(twin):
    twin.gripper_on()
    twin.step(200)
    assert not twin.state().sealed
    assert twin.state().dam_state == "on_stand"


def test_a_broken_seal_stays_broken_until_the_vacuum_is_switched_off(twin):
    """Fault injection's lost seal is a torn cup: with the cups still on the face the seal
    must not come back by itself; switching the vacuum off and on again grips anew."""
    twin.reset(scenario=NEAR_STAND)
    q_pre = ik_world(twin, grip_pose(twin, 0.06), twin.state().q)
    move_and_settle(twin, q_pre)
    twin.gripper_on()
    move_and_settle(twin, ik_world(twin, grip_pose(twin, 0.001), q_pre), speed=0.2)
    assert twin.state().sealed
    twin.break_seal()
    twin.step(200)  # the dam lies on its stand, the cups still on its face
    assert twin.state().vacuum_on and not twin.state().sealed
    twin.gripper_off()
    twin.gripper_on()
    twin.step(50)
    assert twin.state().sealed
