"""The robot: its state now, and the manual commands (gripper, arm, base), each verified.

Manual commands are refused (409) while a phase runs or the console is e-stopped; after
PERCEIVE they are verified against the run's perceived compartment, before it against
the twin's.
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
    idempotent,
)

router = APIRouter(prefix="/api", tags=["robot"])


@router.get("/state", response_model=s.RobotState, dependencies=READ, responses=READ_ERRORS)
def get_state(svc: Svc) -> s.RobotState:
    """The twin now: joints, base, TCP, gripper, dam, and the task's summary."""
    return svc.state()


@router.get("/keyframes", response_model=dict[str, s.JointVector], dependencies=READ, responses=READ_ERRORS)
def get_keyframes(svc: Svc) -> dict:
    """The MJCF's named arm poses (home, stow, perceive): joint_1..joint_6 [rad], e.g. for
    ``POST /api/arm/move``."""
    return svc.keyframes()


@router.post("/gripper", response_model=s.GripperOut, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_gripper(body: s.Gripper, svc: Svc, idem: Idem, key: OptionalIdemKey = None):
    """Switch the vacuum on (the cups seal on a face they touch) or off (release). A held dam
    is released only where something carries it (locked on the seat, resting on its stand);
    anywhere else the release is refused (409, naming where it would fall) unless
    ``emergency_release`` is set, which drops it there and logs that consequence."""
    return idempotent(idem, key, "gripper", body.model_dump(),
                      lambda: svc.gripper(body.on, body.emergency_release))


@router.post("/arm/move", response_model=s.JointMoveResult, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_arm_move(body: s.JointMove, svc: Svc, idem: Idem, key: IdemKey):
    """Move the arm to a joint goal along a straight joint-space line, checked for the
    limits (422, never clipped) and for collisions along the whole path first (422 naming
    the first contact; nothing moves). Answers when the move has started."""
    return idempotent(idem, key, "arm/move", body.model_dump(), lambda: svc.move_joints(body.q, body.speed))


@router.post("/base/move", response_model=s.BaseMoveResult, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_base_move(body: s.BaseMove, svc: Svc, idem: Idem, key: IdemKey):
    """Hold a twist (v, omega) for a duration, then ramp down: the predicted path checked
    for the speed limits and collisions first. Answers when the move has started."""
    return idempotent(idem, key, "base/move", body.model_dump(),
                      lambda: svc.move_base(body.v, body.omega, body.duration_s))
