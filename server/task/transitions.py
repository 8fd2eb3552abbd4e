"""The task machine's transitions as data: which trigger may take which state where.

:class:`server.task.machine.TaskMachine` names a :class:`Trigger` with every change of
state and :func:`check` holds it to :data:`TABLE`; a change the table does not list is a
defect of the machine, raised as :class:`IllegalTransition` (the fuzz tests drive random
command sequences through it). The e-stop is listed from every state, so the table can
never refuse it. Phases advance only in the order of their run's sequence: an installation
(:data:`PHASES`) starts at its first phase from IDLE or at the one after the last finished,
a removal (:data:`REMOVAL_PHASES`) at REACH from DONE (the machine checks that a segment is
locked on its seat), and the worker moves to the next; DONE after RETRACT or PLACE.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from manway.server.task.models import PHASES, REMOVAL_PHASES, TaskState
from manway.twin.errors import ManwayError

S = TaskState
PHASE_STATES = frozenset(S(p) for p in PHASES + REMOVAL_PHASES)
ANY = frozenset(S)
AT_REST = frozenset({S.IDLE, S.DONE, S.FAULT, S.STOPPED, *PHASE_STATES})  # no worker: a phase shown is finished
RUNNING = frozenset({S.HOLD, S.RECOVERY, *PHASE_STATES})  # where a worker may be running


class IllegalTransition(ManwayError):
    """The machine tried a change of state its table does not allow (a defect)."""


class Trigger(StrEnum):
    """What changes the task's state."""

    START = "start"  # step, run_phase or run: the next phase
    RESUME = "resume"  # a recovery that resumes the interrupted phases
    ADVANCE = "advance"  # the worker moves on to the next phase of a run
    HOLD = "hold"  # the run waits for the operator
    APPROVE = "approve"  # ... who lets it go on where it held
    REFUSE = "refuse"  # ... or stops it
    DONE = "done"  # the last phase finished
    FAULT = "fault"  # a phase or a recovery failed, or the commanding link was lost
    ABORT = "abort"  # the operator stopped what was running
    ESTOP = "estop"  # the protective stop, from anywhere
    RESET = "reset"  # the latch released, or the run ended
    SCENE_RESET = "scene_reset"  # the simulated scene replaced
    RECOVER = "recover"  # retract or put back, from a stop
    RECOVERED = "recovered"  # ... and its end
    NEXT_SEGMENT = "next_segment"  # the segment handed to its slot: the next one's run, from PICK


@dataclass(frozen=True)
class Rule:
    """``trigger`` takes a state in ``sources`` to one in ``targets``."""

    trigger: Trigger
    sources: frozenset[TaskState]
    targets: frozenset[TaskState]
    doc: str


TABLE: dict[Trigger, Rule] = {r.trigger: r for r in (
    Rule(Trigger.START, frozenset({S.IDLE, S.DONE, *PHASE_STATES}), PHASE_STATES,
         "from IDLE to the first phase, from DONE (a segment locked on its seat) to REACH (a removal), or from "
         "a finished phase to the next one"),
    Rule(Trigger.RESUME, frozenset({S.STOPPED, S.FAULT}), PHASE_STATES,
         "a stopped run goes on with the phase it was interrupted in (or the next)"),
    Rule(Trigger.ADVANCE, PHASE_STATES, PHASE_STATES, "a run's next phase"),
    Rule(Trigger.HOLD, PHASE_STATES, frozenset({S.HOLD}), "the run waits for the operator"),
    Rule(Trigger.APPROVE, frozenset({S.HOLD}), PHASE_STATES, "back to the phase that held"),
    Rule(Trigger.REFUSE, frozenset({S.HOLD}), frozenset({S.STOPPED}), "the operator refused: stopped"),
    Rule(Trigger.DONE, frozenset({S(PHASES[-1]), S(REMOVAL_PHASES[-1])}), frozenset({S.DONE}),
         "the last phase finished (RETRACT of an installation, PLACE of a removal)"),
    Rule(Trigger.FAULT, RUNNING, frozenset({S.FAULT}), "a running phase or recovery failed or lost its link"),
    Rule(Trigger.ABORT, RUNNING, frozenset({S.STOPPED}), "the operator aborted what ran"),
    Rule(Trigger.ESTOP, ANY, frozenset({S.ESTOP}), "the protective stop: from every state"),
    Rule(Trigger.RESET, frozenset({S.ESTOP, *AT_REST}), frozenset({S.IDLE, S.STOPPED}),
         "from ESTOP: the latch released (STOPPED when a run was interrupted); else the run ends (IDLE)"),
    Rule(Trigger.SCENE_RESET, AT_REST, frozenset({S.IDLE}), "the scene replaced, the run ended"),
    Rule(Trigger.RECOVER, frozenset({S.STOPPED, S.FAULT}), frozenset({S.RECOVERY}),
         "retract home or put the dam back"),
    Rule(Trigger.RECOVERED, frozenset({S.RECOVERY}), frozenset({S.STOPPED, S.FAULT}),
         "the recovery ended (STOPPED) or failed (FAULT)"),
    Rule(Trigger.NEXT_SEGMENT, frozenset({S.DONE}), frozenset({S.NAVIGATE}),
         "the locked segment handed to its slot: the next segment's run, with the man-way's PERCEIVE, PLAN_BASE "
         "and NAVIGATE, goes on from PICK"),
)}


def _next(state: TaskState) -> TaskState | None:
    seq = REMOVAL_PHASES if state.value in REMOVAL_PHASES else PHASES
    i = seq.index(state.value)
    return S(seq[i + 1]) if i + 1 < len(seq) else None


def check(trigger: Trigger, frm: TaskState, to: TaskState, held_from: TaskState | None = None) -> None:
    """Raise :class:`IllegalTransition` unless :data:`TABLE` lets ``trigger`` take ``frm``
    to ``to``; phases only in their order (``held_from``: the state a hold began in, where
    an approval returns)."""
    rule = TABLE.get(trigger)
    if rule is None or frm not in rule.sources or to not in rule.targets:
        raise IllegalTransition(f"{trigger} cannot take the task from {frm} to {to}")
    order = None
    if trigger in (Trigger.START, Trigger.ADVANCE):
        order = S(PHASES[0]) if frm == S.IDLE else S(REMOVAL_PHASES[0]) if frm == S.DONE else _next(frm)
    elif trigger == Trigger.APPROVE:
        order = held_from
    if trigger in (Trigger.START, Trigger.ADVANCE) and order is None:
        raise IllegalTransition(f"{trigger} cannot take the task from {frm} to {to}: {frm} is its run's last phase")
    if order is not None and to != order:
        raise IllegalTransition(f"{trigger} cannot take the task from {frm} to {to}: the next is {order}")


def table_rows() -> list[dict]:
    """The table for people (the docs, the API): trigger, from, to and what it means."""
    order = list(S)
    return [{"trigger": r.trigger.value, "from": sorted((s.value for s in r.sources), key=lambda v: order.index(S(v))),
             "to": sorted((s.value for s in r.targets), key=lambda v: order.index(S(v))), "doc": r.doc}
            for r in TABLE.values()]
