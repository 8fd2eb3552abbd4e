"""The task machine's transition table: what it allows and what it refuses."""

import pytest

from manway.server.task.models import PHASES, REMOVAL_PHASES, TaskState
from manway.server.task.transitions import TABLE, IllegalTransition, Trigger, check, table_rows

S = TaskState


def test_the_estop_is_allowed_from_every_state():
    for st in S:
        check(Trigger.ESTOP, st, S.ESTOP)


def test_phases_start_and_advance_only_in_order():
    check(Trigger.START, S.IDLE, S(PHASES[0]))
    for a, b in zip(PHASES[:-1], PHASES[1:], strict=True):
        check(Trigger.START, S(a), S(b))
        check(Trigger.ADVANCE, S(a), S(b))
    with pytest.raises(IllegalTransition, match="the next is"):
        check(Trigger.ADVANCE, S(PHASES[0]), S(PHASES[2]))  # a phase skipped
    with pytest.raises(IllegalTransition, match="the next is"):
        check(Trigger.START, S.IDLE, S(PHASES[1]))
    with pytest.raises(IllegalTransition):
        check(Trigger.START, S.DONE, S(PHASES[0]))  # a done run is reset first


def test_a_removal_starts_at_reach_from_done_advances_in_order_and_ends_done_after_place():
    check(Trigger.START, S.DONE, S.REACH)
    for a, b in zip(REMOVAL_PHASES[:-1], REMOVAL_PHASES[1:], strict=True):
        check(Trigger.START, S(a), S(b))
        check(Trigger.ADVANCE, S(a), S(b))
    check(Trigger.DONE, S.PLACE, S.DONE)
    check(Trigger.RESUME, S.STOPPED, S.EXTRACT)
    for st in REMOVAL_PHASES:
        check(Trigger.HOLD, S(st), S.HOLD)
        check(Trigger.FAULT, S(st), S.FAULT)
        check(Trigger.ABORT, S(st), S.STOPPED)
    with pytest.raises(IllegalTransition, match="the next is REACH"):
        check(Trigger.START, S.DONE, S.DETACH)  # a removal begins at REACH
    with pytest.raises(IllegalTransition):
        check(Trigger.START, S.IDLE, S.REACH)  # only a done installation has a segment locked to take out
    with pytest.raises(IllegalTransition, match="last phase"):
        check(Trigger.ADVANCE, S.RETRACT, S.REACH)  # an installation's run ends at DONE
    with pytest.raises(IllegalTransition, match="last phase"):
        check(Trigger.START, S.PLACE, S.PERCEIVE)
    with pytest.raises(IllegalTransition):
        check(Trigger.DONE, S.EXTRACT, S.DONE)


@pytest.mark.parametrize(("trigger", "frm", "to"), [
    (Trigger.RESET, S.HOLD, S.IDLE),  # on hold a worker waits: abort or e-stop first
    (Trigger.RESET, S.RECOVERY, S.IDLE),
    (Trigger.SCENE_RESET, S.ESTOP, S.IDLE),  # the latch is released by Reset alone
    (Trigger.RECOVER, S.ESTOP, S.RECOVERY),
    (Trigger.RECOVER, S.IDLE, S.RECOVERY),
    (Trigger.DONE, S(PHASES[-2]), S.DONE),
    (Trigger.REFUSE, S(PHASES[0]), S.STOPPED),
    (Trigger.ABORT, S.IDLE, S.STOPPED),
    (Trigger.FAULT, S.DONE, S.FAULT),
    (Trigger.RECOVERED, S.STOPPED, S.IDLE),
])
def test_illegal_transitions_are_refused(trigger, frm, to):
    with pytest.raises(IllegalTransition, match=str(trigger)):
        check(trigger, frm, to)


def test_an_approval_returns_where_the_hold_began():
    check(Trigger.APPROVE, S.HOLD, S.PICK, held_from=S.PICK)
    with pytest.raises(IllegalTransition):
        check(Trigger.APPROVE, S.HOLD, S.INSERT, held_from=S.PICK)


def test_every_trigger_has_a_rule_and_the_rows_name_states():
    assert set(TABLE) == set(Trigger)
    rows = table_rows()
    assert {r["trigger"] for r in rows} == {t.value for t in Trigger}
    assert all(set(r["from"]) <= {s.value for s in S} and r["doc"] for r in rows)


def test_every_state_change_in_the_machine_names_its_trigger():
    """No change of state bypasses the table: the machine assigns ``state`` only in
    ``_set_state`` (and once at start-up)."""
    import inspect

    from manway.server.task import machine

    src = inspect.getsource(machine.TaskMachine)
    assigned = [ln.strip() for ln in src.splitlines() if "self.state = " in ln]
    assert sorted(assigned) == ["self.state = TaskState.FAULT", "self.state = TaskState.IDLE", "self.state = to"]
