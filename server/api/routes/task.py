"""The task state machine (Fig. 7): its state and results, running phases, operator holds."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from server.api import schemas as s
from server.api.deps import COMMAND, COMMAND_ERRORS, READ, Idem, IdemKey, Svc, Wait, idempotent

router = APIRouter(prefix="/api/task", tags=["task"])


@router.get("", response_model=s.TaskOut, dependencies=READ)
def get_task(svc: Svc) -> dict:
    return svc.task()


@router.post("/step", response_model=s.TaskOut, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_task_step(svc: Svc, idem: Idem, key: IdemKey, wait: Wait = False) -> JSONResponse:
    return idempotent(idem, key, "task/step", {"wait": wait}, lambda: svc.task_step(wait))


@router.post("/run", response_model=s.TaskOut, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_task_run(svc: Svc, idem: Idem, key: IdemKey, wait: Wait = False) -> JSONResponse:
    return idempotent(idem, key, "task/run", {"wait": wait}, lambda: svc.task_run(wait))


@router.post("/phases/{name}", response_model=s.TaskOut, dependencies=COMMAND,
             responses={**COMMAND_ERRORS, 404: {"model": s.ErrorOut}})
def post_task_phase(name: str, svc: Svc, idem: Idem, key: IdemKey, wait: Wait = False) -> JSONResponse:
    return idempotent(idem, key, f"task/phases/{name}", {"wait": wait}, lambda: svc.task_phase(name, wait))


@router.post("/holds", response_model=s.TaskOut, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_task_holds(body: s.TaskHolds, svc: Svc) -> dict:
    return svc.task_holds(body.after_perceive, body.before_insert)


@router.post("/approve", response_model=s.TaskOut, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_task_approve(svc: Svc) -> dict:
    return svc.task_decide(True)


@router.post("/refuse", response_model=s.TaskOut, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_task_refuse(svc: Svc) -> dict:
    return svc.task_decide(False)


@router.post("/abort", response_model=s.TaskOut, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_task_abort(svc: Svc) -> dict:
    return svc.task_abort()
