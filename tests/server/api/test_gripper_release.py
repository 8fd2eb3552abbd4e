"""Nothing lets go unverified: the gripper releases a held dam only where the seat or its
stand carries it, or by an emergency release logged with its consequence; a scene reset
is refused while the dam is held, as Reset is. The real console over HTTP (lockstep: the
set-up below steps the twin itself, as tests/twin/test_gripper.py does)."""

import numpy as np
import pytest

from manway.server.api.main import create_app
from tests.server.conftest import AUTH, client_for, cmd, err, settings
from tests.twin.helpers import ik_world, move_and_settle
from tests.twin.test_gripper import NEAR_STAND, grip_pose


@pytest.fixture
def held(tmp_path):
    """The console with the dam gripped on its stand (the robot parked beside the stand)."""
    with client_for(create_app(settings(tmp_path, lockstep=True))) as c:
        con = c.app.state.console
        with con.sim.access() as twin:
            twin.reset(scenario=NEAR_STAND)
            q_pre = ik_world(twin, grip_pose(twin, 0.06), twin.state().q)
            move_and_settle(twin, q_pre)
            twin.gripper_on()
            move_and_settle(twin, ik_world(twin, grip_pose(twin, 0.001), q_pre), speed=0.2)
            assert twin.state().dam_state == "held"
        yield c


def lift(c, height_m: float = 0.25) -> float:
    """Lift the held dam ``height_m`` [m] and swing it 1 rad aside (off the stand); its height [m]."""
    with c.app.state.console.sim.access() as twin:
        q_up = ik_world(twin, grip_pose(twin, height_m), twin.state().q)
        move_and_settle(twin, q_up, settle_s=0.0)
        move_and_settle(twin, q_up + np.array([1.0, 0, 0, 0, 0, 0]), speed=0.6, settle_s=0.2)
        assert twin.state().dam_state == "held"
        return float(twin.state().dam_pos[2])


def test_a_dam_resting_on_its_stand_is_released(held):
    r = held.post("/api/gripper", json={"on": False}, headers=cmd("off"))
    assert r.status_code == 200 and r.json() == {"vacuum_on": False, "sealed": False, "dam_state": "on_stand"}


def test_a_dam_in_the_air_is_not_dropped_without_an_emergency_release(held):
    z = lift(held)
    r = held.post("/api/gripper", json={"on": False}, headers=cmd("off"))
    assert r.status_code == 409, r.json()
    assert r.json()["detail"].startswith("cannot release the gripper: the dam is held and nothing supports it "
                                         "(the dam falls loose outside the man-way from ")
    s = held.get("/api/state").json()
    assert s["vacuum_on"] and s["sealed"] and s["dam_state"] == "held"  # nothing changed
    # the scene reset would end the run with the dam in the air: refused, as Reset is
    sc = held.post("/api/scene/reset", json={}, headers=AUTH)
    assert sc.json() == err(409, "state", "cannot reset the scene: the dam is held by the gripper; put it back on "
                                          "its stand first (Recover: put back)")
    assert held.get("/api/state").json()["dam_state"] == "held"

    r = held.post("/api/gripper", json={"on": False, "emergency_release": True}, headers=cmd("drop"))
    assert r.status_code == 200 and r.json()["vacuum_on"] is False
    row = [r for r in held.get("/api/log", params={"kind": "event"}).json()
           if not r["name"].startswith("alarm_")][-1]  # (the dropped dam raises its alarm at the list's pace)
    assert row["name"] == "emergency_release", row
    assert row["payload"]["consequence"] == f"the dam falls loose outside the man-way from {z:.2f} m above the floor"
    with held.app.state.console.sim.access() as twin:
        twin.step(500)
        assert twin.state().dam_state == "loose" and twin.state().dam_pos[2] < z - 0.2
