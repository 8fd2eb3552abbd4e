"""The nozzle seat locks the dam only within tolerance of the attach pose; otherwise it falls."""

import mujoco
import numpy as np
import pytest

from manway.twin import constants as c
from manway.twin.errors import StateError, UnknownNameError


def place_dam_at_seat(twin, offset_m=(0.0, 0.0, 0.0)):
    """Test set-up: put the free dam at its attach pose on the seat, shifted in the seat frame."""
    d, ids = twin.data, twin.ids
    rs = d.xmat[ids.seat_body].reshape(3, 3)
    pos = d.xpos[ids.seat_body] + rs @ (np.array([0, 0, c.SEAT_STANDOFF_M + c.DAM_SIZE_M[2] / 2]) + offset_m)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rs.reshape(9))
    d.qpos[ids.dam_qpos : ids.dam_qpos + 3] = pos
    d.qpos[ids.dam_qpos + 3 : ids.dam_qpos + 7] = quat
    d.qvel[ids.dam_dof : ids.dam_dof + 6] = 0
    mujoco.mj_forward(twin.model, d)


def test_dam_within_tolerance_locks_and_stays(twin):
    place_dam_at_seat(twin, (0.0015, -0.0015, 0.001))  # 2.3 mm: within the 3 mm seating tolerance
    result = twin.try_attach()
    assert result.locked and result.position_error_m < c.ATTACH_TOL_M
    start = twin.state().dam_pos
    twin.step(500)
    assert twin.state().dam_state == "attached"
    assert np.linalg.norm(twin.state().dam_pos - start) < 1e-3


@pytest.mark.parametrize("offset", [(0.02, 0, 0), (0, 0.0, 0.015), (0.0035, 0.0, 0.0)])  # 3.5 mm: unseated
def test_dam_outside_tolerance_is_not_locked_and_falls(twin, offset):
    place_dam_at_seat(twin, offset)
    result = twin.try_attach()
    assert not result.locked and result.position_error_m > c.ATTACH_TOL_M
    z0 = twin.state().dam_pos[2]
    twin.step(500)
    assert twin.state().dam_state == "loose"
    assert twin.state().dam_pos[2] < z0 - 0.05


def test_unknown_site_lists_the_valid_names(twin):
    with pytest.raises(UnknownNameError, match=r"no site named 'nozzle'.*'tcp'"):
        twin.site_pose("nozzle")


def test_the_standing_base_slips_and_is_held_where_it_slipped(twin):
    start = twin.base_pose()
    want = twin.slip_base(0.0, 0.01, np.radians(0.5))
    twin.step(200)
    now = twin.base_pose()
    assert now == pytest.approx(want, abs=5e-4) and np.hypot(*(now[:2] - start[:2])) == pytest.approx(0.01, abs=5e-4)
    twin.command_twist(0.2, 0.0)
    twin.step(50)
    with pytest.raises(StateError, match="slips standing only"):
        twin.slip_base(0.01, 0.0, 0.0)
