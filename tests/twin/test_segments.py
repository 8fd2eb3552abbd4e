"""Segments in place: a seat's slot, parked while the seat is empty, is a known obstacle of
the twin and of the plant model once a segment is seated there."""

import mujoco
import numpy as np
import pytest

from manway.planning import passage as ps
from manway.twin import constants as c
from manway.twin.assets_gen import SEGMENT_SLOT_PARK_C, segment_slot
from manway.twin.errors import InvalidInputError, StateError, VerificationError
from manway.twin.plant_model import PlantModel, SeatedSegment
from manway.twin.transforms import mat_to_quat
from manway.twin.twin import Twin
from tests.twin.test_plant_model import nominal_passage


def seated_at_the_passages_end(checker) -> SeatedSegment:
    """A segment where the passage's last configuration leaves the held dam (in C)."""
    qs = nominal_passage()
    checker.collides(qs[-1])
    d, m = checker.data, checker.model
    comp = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, c.BODY_COMPARTMENT)
    r_c = d.xmat[comp].reshape(3, 3)
    g = checker._held
    centre = r_c.T @ (d.geom_xpos[g] - d.xpos[comp])
    quat = mat_to_quat(r_c.T @ d.geom_xmat[g].reshape(3, 3))
    return SeatedSegment(slot=0, seat="hot seat 0", center_c=tuple(centre), quat_c=tuple(quat), source="design")


@pytest.fixture(scope="module")
def twin():
    return Twin()


def test_an_empty_slot_is_parked_under_the_floor_and_left_out_of_the_icp_model(twin):
    from manway.perception.icp import _compartment_boxes

    assert twin.segment_slots() == [segment_slot(0)]
    assert twin.seated_slots() == []
    g = twin.model.geom(segment_slot(0))
    np.testing.assert_allclose(g.pos, SEGMENT_SLOT_PARK_C)
    np.testing.assert_allclose(2 * g.size, c.DAM_SIZE_M)
    n_before = len(_compartment_boxes(twin.model))
    twin.place_segment(0, (0.3, 0.1, 0.8), (1, 0, 0, 0))
    try:
        assert len(_compartment_boxes(twin.model)) == n_before  # a segment in place is not the compartment
    finally:
        twin.clear_segment(0)


def test_a_placed_segment_collides_in_the_twin_and_clears_again(twin):
    m, d = twin.model, twin.data
    slot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, segment_slot(0))
    dam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, c.BODY_DAM)
    comp = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, c.BODY_COMPARTMENT)
    r_c = d.xmat[comp].reshape(3, 3)
    at_c = r_c.T @ (d.xpos[dam] - d.xpos[comp])  # where the free dam rests now, in C
    twin.place_segment(0, at_c, mat_to_quat(r_c.T @ d.xmat[dam].reshape(3, 3)))
    try:
        assert twin.seated_slots() == [0]
        mujoco.mj_forward(m, d)
        touching = {(d.contact[i].geom1, d.contact[i].geom2) for i in range(d.ncon)}
        assert any(slot in pair for pair in touching), "the segment in place makes no contact with the dam"
    finally:
        twin.clear_segment(0)
    mujoco.mj_forward(m, d)
    assert twin.seated_slots() == []
    assert all(slot not in (d.contact[i].geom1, d.contact[i].geom2) for i in range(d.ncon))


def test_the_nominal_passage_passes_with_the_seat_empty_and_is_refused_once_a_segment_sits_there():
    from manway.planning.trajectory import verify

    qs = nominal_passage()
    scene = ps.PassageScene.nominal()
    empty = PlantModel.design_prior(c.COMPARTMENT_NOMINAL_W)
    ck = scene.checker(0.01)
    ck.apply_plant(empty)
    assert verify(qs, ck).min_clearance_m >= 0.01
    full = empty.with_seated(seated_at_the_passages_end(ck))
    assert full.id != empty.id and full.geometry_id != empty.geometry_id
    ck.apply_plant(full)
    with pytest.raises(VerificationError):
        verify(qs, ck)
    # taken out again: the same geometry as the empty seat, and the path passes
    again = full.with_seated(None, slot=0)
    assert again.geometry_id == empty.geometry_id and again.seated == ()
    ck.apply_plant(again)
    assert verify(qs, ck).min_clearance_m >= 0.01


def test_a_seated_segment_round_trips_through_json_and_bad_ones_are_refused():
    seg = SeatedSegment(slot=0, seat="hot seat 0", center_c=(0.3, 0.1, 0.8), quat_c=(1, 0, 0, 0), source="design")
    m = PlantModel.design_prior().with_seated(seg)
    assert PlantModel.model_validate_json(m.model_dump_json()) == m
    with pytest.raises(ValueError, match="a slot holds one segment"):
        PlantModel.model_validate({**m.model_dump(), "seated": [seg.model_dump(), seg.model_dump()]})
    with pytest.raises(InvalidInputError, match="not in the compartment"):
        PlantModel.design_prior().with_seated(seg.model_copy(update={"slot": 3})).collision_boxes(
            [(segment_slot(0),)])
    with pytest.raises(InvalidInputError, match="non-zero wxyz"):
        seg.model_copy(update={"quat_c": (0, 0, 0, 0)}).box()


def test_place_segment_refuses_a_bad_slot_or_pose_and_changes_nothing(twin):
    before = twin.model.geom_pos.copy()
    with pytest.raises(InvalidInputError, match="slot must be one of 0..0"):
        twin.place_segment(1, (0.3, 0.1, 0.8), (1, 0, 0, 0))
    with pytest.raises(InvalidInputError, match="center_c"):
        twin.place_segment(0, (0.3, np.nan, 0.8), (1, 0, 0, 0))
    with pytest.raises(InvalidInputError, match="non-zero wxyz"):
        twin.place_segment(0, (0.3, 0.1, 0.8), (0, 0, 0, 0))
    with pytest.raises(InvalidInputError, match="slot must be one of"):
        twin.clear_segment(-1)
    np.testing.assert_array_equal(twin.model.geom_pos, before)


def lock_on_seat(twin) -> None:
    """The dam put on its attach pose on the seat and locked there by the seat's own lock."""
    d, ids = twin.data, twin.ids
    rs = d.xmat[ids.seat_body].reshape(3, 3)
    d.qpos[ids.dam_qpos: ids.dam_qpos + 3] = d.xpos[ids.seat_body] + rs[:, 2] * (c.SEAT_STANDOFF_M
                                                                                 + c.DAM_SIZE_M[2] / 2)
    d.qpos[ids.dam_qpos + 3: ids.dam_qpos + 7] = mat_to_quat(rs)
    d.qvel[ids.dam_dof: ids.dam_dof + 6] = 0.0
    mujoco.mj_forward(twin.model, d)
    res = twin.try_attach()
    assert res.locked, res
    assert twin.dam_state() == "attached"


def test_the_locked_segment_goes_to_its_slot_and_the_next_one_lies_on_the_rack():
    twin = Twin()
    try:
        on_rack = twin.data.xpos[twin.ids.dam_body].copy()
        lock_on_seat(twin)
        d, ids = twin.data, twin.ids
        locked_w = d.xpos[ids.dam_body].copy()
        locked_r = d.xmat[ids.dam_body].reshape(3, 3).copy()
        centre, quat = twin.hand_over_segment(0)
        # the slot holds the segment where the lock held the dam (the twin's truth, in C and in W)
        assert twin.seated_slots() == [0]
        g = mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_GEOM, segment_slot(0))
        np.testing.assert_allclose(d.geom_xpos[g], locked_w, atol=1e-9)
        np.testing.assert_allclose(d.geom_xmat[g].reshape(3, 3), locked_r, atol=1e-9)
        np.testing.assert_allclose(twin.model.geom_pos[g], centre)
        # the dam body is the next segment, on the rack where the first one lay, free for PICK
        assert twin.dam_state() == "on_stand" and not d.eq_active[ids.eq_seat_lock]
        np.testing.assert_allclose(d.xpos[ids.dam_body], on_rack, atol=1e-6)
        twin.step(500)  # 1 s: the segment in place stays, the next one rests on the stand
        assert twin.dam_state() == "on_stand" and twin.seated_slots() == [0]
        np.testing.assert_allclose(d.geom_xpos[g], locked_w, atol=1e-9)
        assert np.linalg.norm(d.xpos[ids.dam_body] - on_rack) < 0.002
        # the collision model of a run that knows the segment in place refuses the passage onto its seat
        from manway.planning.trajectory import verify

        ck = ps.PassageScene.nominal().checker(0.01)
        seg = SeatedSegment(slot=0, seat="hot seat 0", center_c=tuple(centre), quat_c=tuple(quat), source="design")
        ck.apply_plant(PlantModel.design_prior(c.COMPARTMENT_NOMINAL_W).with_seated(seg))
        with pytest.raises(VerificationError):
            verify(nominal_passage(), ck)
    finally:
        twin.close()


def test_a_hand_over_is_refused_unless_the_dam_is_locked_released_and_the_slot_empty():
    twin = Twin()
    try:
        with pytest.raises(StateError, match="needs it locked on the seat; the dam is on_stand"):
            twin.hand_over_segment(0)
        lock_on_seat(twin)
        twin.gripper_on()
        before = twin.model.geom_pos.copy(), twin.data.qpos.copy()
        with pytest.raises(StateError, match="needs the vacuum off"):
            twin.hand_over_segment(0)
        twin.gripper_off()
        with pytest.raises(InvalidInputError, match="slot must be one of 0..0"):
            twin.hand_over_segment(1)
        np.testing.assert_array_equal(twin.model.geom_pos, before[0])
        np.testing.assert_array_equal(twin.data.qpos, before[1])
        assert twin.dam_state() == "attached"
        twin.hand_over_segment(0)
        lock_on_seat(twin)  # the next segment on the same seat: its slot holds one already
        with pytest.raises(InvalidInputError, match="slot 0 already holds a segment"):
            twin.hand_over_segment(0)
        assert twin.dam_state() == "attached" and twin.seated_slots() == [0]
        twin.reset()  # a new trial: the slots parked, the dam on its stand
        assert twin.seated_slots() == [] and twin.dam_state() == "on_stand"
    finally:
        twin.close()


def lock_on(twin, body: int):
    """The dam put on its attach pose on the seat ``body`` and the twin's lock tried."""
    d, ids = twin.data, twin.ids
    rs = d.xmat[body].reshape(3, 3)
    d.qpos[ids.dam_qpos: ids.dam_qpos + 3] = d.xpos[body] + rs[:, 2] * (c.SEAT_STANDOFF_M + c.DAM_SIZE_M[2] / 2)
    d.qpos[ids.dam_qpos + 3: ids.dam_qpos + 7] = mat_to_quat(rs)
    d.qvel[ids.dam_dof: ids.dam_dof + 6] = 0.0
    mujoco.mj_forward(twin.model, d)
    return twin.try_attach()


def test_on_a_two_seat_nozzle_the_lock_engages_at_the_next_empty_seat(tmp_path):
    from manway.twin.plant import site_scene_path
    from manway.twin.site import load_site

    site = load_site("testbed_two")
    twin = Twin(site_scene_path(site), site=site)
    try:
        d, ids = twin.data, twin.ids
        seat1 = mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_BODY, f"{c.BODY_SEAT}_hot_1")
        assert twin.segment_slots() == [segment_slot(0), segment_slot(1)] and twin.current_seat() == 0
        res = lock_on(twin, seat1)  # on seat 1 while seat 0 is the empty one: no lock
        assert not res.locked and res.position_error_m > 0.28 and twin.dam_state() != "attached"
        assert lock_on(twin, ids.seat_body).locked
        twin.hand_over_segment(0)
        assert twin.current_seat() == 1 and twin.dam_state() == "on_stand"
        assert twin.attach_error()[0] > 0.2  # measured against seat 1 now, the dam on the rack
        res = lock_on(twin, seat1)
        assert res.locked and res.position_error_m < 1e-6 and res.angle_error_deg < 1e-3
        assert twin.model.eq_obj1id[ids.eq_seat_lock] == seat1
        held = d.xpos[ids.dam_body].copy()
        twin.step(500)  # 1 s: held by seat 1's lock, segment 1 in its slot beside it
        assert twin.dam_state() == "attached" and np.linalg.norm(d.xpos[ids.dam_body] - held) < 1e-3
        twin.hand_over_segment(1)
        assert twin.seated_slots() == [0, 1] and twin.current_seat() == 0  # the nozzle full: the job's seat
    finally:
        twin.close()


def dam_under_the_cups(twin) -> None:
    """Test set-up: the free dam put where the gripper's cups sit on its grip face (its
    centre half its thickness along the tool axis, its face's normal against it)."""
    d, ids = twin.data, twin.ids
    rg = d.xmat[ids.gripper_body].reshape(3, 3)
    tcp = d.site_xpos[ids.tcp]
    rot = rg @ np.diag([1.0, -1.0, -1.0])  # the face's normal (its +z) against the tool axis
    d.qpos[ids.dam_qpos: ids.dam_qpos + 3] = tcp + rg[:, 2] * (c.DAM_SIZE_M[2] / 2)
    d.qpos[ids.dam_qpos + 3: ids.dam_qpos + 7] = mat_to_quat(rot)
    d.qvel[ids.dam_dof: ids.dam_dof + 6] = 0.0
    mujoco.mj_forward(twin.model, d)


def test_the_cups_seal_on_a_locked_dam_and_the_seat_unlocks_only_when_they_hold_it():
    twin = Twin()
    try:
        d, ids = twin.data, twin.ids
        dam_under_the_cups(twin)
        assert twin.seal_check()[0], twin.seal_check()
        # the dam locked where the cups reach its face (the seat's weld at this pose: set-up)
        twin.model.eq_obj1id[ids.eq_seat_lock] = ids.seat_body
        twin._weld(ids.eq_seat_lock, ids.seat_body)
        assert twin.dam_state() == "attached" and not twin.state().sealed
        with pytest.raises(StateError, match="needs the cups sealed on the dam's face \\(vacuum off"):
            twin.unlock_seat()
        assert twin.dam_state() == "attached"
        twin.gripper_on()  # the cups seal on the locked dam's face
        assert twin.state().sealed and twin.dam_state() == "attached"
        twin.step(100)
        assert twin.state().vacuum_kpa > 0.5 * c.VACUUM_MAX_KPA
        held = d.xpos[ids.dam_body].copy()
        twin.unlock_seat()
        assert twin.dam_state() == "held" and not d.eq_active[ids.eq_seat_lock]
        twin.step(500)  # 1 s: the cups carry it alone, where the lock held it
        assert twin.dam_state() == "held" and np.linalg.norm(d.xpos[ids.dam_body] - held) < 2e-3
        with pytest.raises(StateError, match="needs the dam locked on it; the dam is held"):
            twin.unlock_seat()
        twin.break_seal()  # a torn cup: no seal, so a lock engaged again stays on
        twin._weld(ids.eq_seat_lock, ids.seat_body)
        with pytest.raises(StateError, match="cups sealed.*vacuum on"):
            twin.unlock_seat()
        assert twin.dam_state() == "attached"
    finally:
        twin.close()


def test_a_handed_over_segment_is_taken_back_onto_its_seat_locked_and_its_slot_empty():
    twin = Twin()
    try:
        d, ids = twin.data, twin.ids
        with pytest.raises(InvalidInputError, match="slot 0 holds no segment"):
            twin.take_back_segment(0)
        lock_on_seat(twin)
        locked_w = d.xpos[ids.dam_body].copy()
        locked_r = d.xmat[ids.dam_body].reshape(3, 3).copy()
        centre, quat = twin.hand_over_segment(0)
        twin.gripper_on()  # the vacuum on: the dam body is not free for it
        before = twin.model.geom_pos.copy(), d.qpos.copy()
        with pytest.raises(StateError, match="needs the dam body free.*vacuum on"):
            twin.take_back_segment(0)
        with pytest.raises(InvalidInputError, match="slot must be one of 0..0"):
            twin.take_back_segment(1)
        np.testing.assert_array_equal(twin.model.geom_pos, before[0])
        np.testing.assert_array_equal(d.qpos, before[1])
        twin.gripper_off()
        got_c, got_q = twin.take_back_segment(0)
        np.testing.assert_allclose(got_c, centre)
        np.testing.assert_allclose(got_q, quat)
        # the dam body where the slot held the segment, locked on the seat; the slot parked
        assert twin.seated_slots() == [] and twin.dam_state() == "attached"
        np.testing.assert_allclose(d.xpos[ids.dam_body], locked_w, atol=1e-9)
        np.testing.assert_allclose(d.xmat[ids.dam_body].reshape(3, 3), locked_r, atol=1e-9)
        assert twin.attach_error()[0] < 1e-6
        twin.step(500)  # 1 s: the lock holds it there
        assert twin.dam_state() == "attached" and np.linalg.norm(d.xpos[ids.dam_body] - locked_w) < 1e-3
        assert not twin.robot_contacts()
    finally:
        twin.close()
