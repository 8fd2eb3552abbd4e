"""The task state machine (Fig. 7): its state and results, running phases, operator holds.

``/task/run`` and ``/task/phases/{name}`` take an optional Idempotency-Key: the machine
refuses a second start while one runs (409), and ``/task/phases/{name}`` only starts the
phase that is next, so a blind retry of either cannot run a phase twice. ``/task/step``
requires one: a blind retry after its phase ended would start the next phase and move the
robot again.
"""

from __future__ import annotations

from fastapi import APIRouter

from manway.server.api import schemas as s
from manway.server.api.deps import (
    COMMAND,
    COMMAND_ERRORS,
    READ,
    READ_ERRORS,
    Idem,
    IdemKey,
    OptionalIdemKey,
    Svc,
    Wait,
    idempotent,
)

router = APIRouter(prefix="/api/task", tags=["task"])


@router.get("", response_model=s.TaskStatus, dependencies=READ, responses=READ_ERRORS)
def get_task(svc: Svc) -> s.TaskStatus:
    """The state, the next phase, the fault reason, every finished phase's result in this
    run, and the operator holds."""
    return svc.task()


@router.post("/step", response_model=s.TaskStatus, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_task_step(svc: Svc, idem: Idem, key: IdemKey, wait: Wait = False):
    """Start the next phase alone (from IDLE or a finished phase; 409 otherwise). Needs an
    Idempotency-Key: a retry with the same key replays the answer instead of starting the
    phase after it."""
    return idempotent(idem, key, "task/step", {"wait": wait}, lambda: svc.task_step(wait))


@router.post("/run", response_model=s.TaskStatus, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_task_run(svc: Svc, idem: Idem, key: OptionalIdemKey = None, wait: Wait = False):
    """Start every remaining phase, one after another, up to DONE (stopping at the holds)."""
    return idempotent(idem, key, "task/run", {"wait": wait}, lambda: svc.task_run(wait))


@router.post("/phases/{name}", response_model=s.TaskStatus, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_task_phase(name: s.Phase, svc: Svc, idem: Idem, key: OptionalIdemKey = None, wait: Wait = False):
    """Start phase ``name`` alone; it must be the next one (409 naming the next one otherwise)."""
    return idempotent(idem, key, f"task/phases/{name.value}", {"wait": wait}, lambda: svc.task_phase(name, wait))


@router.post("/holds", response_model=s.TaskStatus, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_task_holds(body: s.TaskHolds, svc: Svc) -> s.TaskStatus:
    """Set where a multi-phase run waits for the operator: a partial update, changing only
    the holds named. Allowed any time (nothing moves)."""
    return svc.task_holds(body.after_perceive, body.before_insert)


@router.post("/approve", response_model=s.TaskStatus, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_task_approve(svc: Svc, wait: Wait = False, body: s.Decision | None = None) -> s.TaskStatus:
    """Approve the current hold, with the reason (logged): the run goes on (409 when nothing
    is on hold)."""
    return svc.task_decide(True, wait, body.reason if body else "")


@router.post("/refuse", response_model=s.TaskStatus, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_task_refuse(svc: Svc, body: s.Decision | None = None) -> s.TaskStatus:
    """Refuse the current hold, with the reason (logged): the run is STOPPED, "stopped by
    the operator" (409 when nothing is on hold)."""
    return svc.task_decide(False, False, body.reason if body else "")


@router.post("/recover", response_model=s.TaskStatus, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_task_recover(body: s.Recover, svc: Svc) -> s.TaskStatus:
    """Run one of the recoveries offered after a stop (``GET /api/task`` -> ``recoveries``):
    409 with the reason when it does not fit now."""
    return svc.task_recover(body.action)


@router.post("/segment/hand-over", response_model=s.TaskStatus, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_task_hand_over(svc: Svc) -> s.TaskStatus:
    """Hand the segment this run locked to its slot, the next one on the staging rack (the
    twin's): from DONE only (409 with the reason otherwise); nothing moves. The segment, as
    ATTACH knew it, joins ``seated``: every later verification accounts for it. The next
    segment's run opens with this man-way's PERCEIVE, PLAN_BASE and NAVIGATE results (state
    NAVIGATE): its next phase is PICK."""
    return svc.task_hand_over()


@router.post("/abort", response_model=s.TaskStatus, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_task_abort(svc: Svc) -> s.TaskStatus:
    """Halt the running phase: FAULT ("aborted by the operator"); 409 when none runs."""
    return svc.task_abort()
