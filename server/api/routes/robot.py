"""The robot: its state now, and the manual commands (gripper, arm, base), each verified."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from server.api import schemas as s
from server.api.deps import COMMAND, COMMAND_ERRORS, READ, Idem, IdemKey, Svc, idempotent

router = APIRouter(prefix="/api", tags=["robot"])


@router.get("/state", response_model=s.StateOut, dependencies=READ)
def get_state(svc: Svc) -> dict:
    return svc.state()


@router.post("/gripper", response_model=s.GripperOut, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_gripper(body: s.Gripper, svc: Svc, idem: Idem, key: IdemKey) -> JSONResponse:
    return idempotent(idem, key, "gripper", body.model_dump(), lambda: svc.gripper(body.on))


@router.post("/arm/move", response_model=s.JointMoveOut, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_arm_move(body: s.JointMove, svc: Svc, idem: Idem, key: IdemKey) -> JSONResponse:
    return idempotent(idem, key, "arm/move", body.model_dump(), lambda: svc.move_joints(body.q, body.speed))


@router.post("/base/move", response_model=s.BaseMoveOut, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_base_move(body: s.BaseMove, svc: Svc, idem: Idem, key: IdemKey) -> JSONResponse:
    return idempotent(idem, key, "base/move", body.model_dump(),
                      lambda: svc.move_base(body.v, body.omega, body.duration_s))
