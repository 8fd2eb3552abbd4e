"""Thin REST routes: parse a pydantic model, call one console method, return its model.

Command routes depend on ``require_token``; motion commands also take an
``Idempotency-Key`` header and run once per key. Read-only routes depend on
``require_read``.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Header, Query, Request
from fastapi.responses import JSONResponse

from server import schemas as s
from server.console import Console
from server.security import require_read, require_token

ERR = {401: {"model": s.ErrorOut}, 409: {"model": s.ErrorOut}, 422: {"model": s.ErrorOut}}
IdemKey = Annotated[str, Header(alias="Idempotency-Key", description="one key per command; a retry runs once")]
Wait = Annotated[bool, Query(description="answer when the phases have finished")]


async def console(request: Request) -> Console:
    return request.app.state.console


Svc = Annotated[Console, Depends(console)]

health = APIRouter(tags=["health"])
read = APIRouter(prefix="/api", tags=["read"], dependencies=[Depends(require_read)])
command = APIRouter(prefix="/api", tags=["command"], dependencies=[Depends(require_token)], responses=ERR)


def _idempotent(svc: Console, key: str, scope: str, payload, fn) -> JSONResponse:
    status, body, replayed = svc.idem.execute(key, scope, payload, fn)
    return JSONResponse(body, status_code=status, headers={"Idempotency-Replayed": str(replayed).lower()})


# --- health and reads ---------------------------------------------------------------------
@health.get("/api/health", response_model=s.Health)
def get_health(svc: Svc) -> dict:
    return {"status": "ok", "sim_running": svc.sim.running, "task_state": svc.machine.state.value}


@read.get("/state", response_model=s.StateOut)
def get_state(svc: Svc) -> dict:
    return svc.state()


@read.get("/task", response_model=s.TaskOut)
def get_task(svc: Svc) -> dict:
    return svc.task()


@read.get("/components", response_model=dict[str, s.ComponentOut])
def get_components(svc: Svc) -> dict:
    return svc.components.status()


@read.get("/runs", response_model=list[s.RunSummary])
def get_runs(svc: Svc) -> list:
    return svc.runs()


@read.get("/runs/{run_id}", response_model=s.RunOut, responses={404: {"model": s.ErrorOut}})
def get_run(run_id: int, svc: Svc) -> dict:
    return svc.run(run_id)


@read.get("/log", response_model=list[s.LogRowOut])
def get_log(svc: Svc, after: Annotated[int, Query(ge=0)] = 0, limit: Annotated[int, Query(ge=1, le=1000)] = 100,
            kind: Annotated[str | None, Query(pattern="^(command|state|result|event)$")] = None) -> list:
    return svc.log_rows(after, limit, kind)


@read.get("/log/verify", response_model=s.LogVerifyOut)
def get_log_verify(svc: Svc) -> dict:
    return svc.verify_log()


@read.get("/metrics", response_model=s.MetricsOut)
def get_metrics(svc: Svc) -> dict:
    return svc.metrics()


# --- commands -----------------------------------------------------------------------------
@command.post("/estop", response_model=s.EStopOut)
async def post_estop(svc: Svc, request: Request) -> dict:
    # on the event loop, not the thread pool: a stop never queues behind busy workers
    return svc.estop(request.state.t_received)


@command.post("/reset", response_model=s.TaskOut)
def post_reset(svc: Svc) -> dict:
    return svc.reset()


@command.post("/scene/reset", response_model=s.SceneOut)
def post_scene_reset(body: s.SceneReset, svc: Svc) -> dict:
    return svc.reset_scene(body.seed)


@command.post("/gripper", response_model=s.GripperOut)
def post_gripper(body: s.Gripper, svc: Svc, key: IdemKey) -> JSONResponse:
    return _idempotent(svc, key, "gripper", body.model_dump(), lambda: svc.gripper(body.on))


@command.post("/arm/move", response_model=s.JointMoveOut)
def post_arm_move(body: s.JointMove, svc: Svc, key: IdemKey) -> JSONResponse:
    return _idempotent(svc, key, "arm/move", body.model_dump(), lambda: svc.move_joints(body.q, body.speed))


@command.post("/base/move", response_model=s.BaseMoveOut)
def post_base_move(body: s.BaseMove, svc: Svc, key: IdemKey) -> JSONResponse:
    return _idempotent(svc, key, "base/move", body.model_dump(),
                       lambda: svc.move_base(body.v, body.omega, body.duration_s))


@command.post("/policy/execute", response_model=s.PolicyOut, responses={503: {"model": s.ErrorOut}})
def post_policy_execute(body: s.PolicyExecute, svc: Svc, key: IdemKey) -> JSONResponse:
    return _idempotent(svc, key, "policy/execute", body.model_dump(),
                       lambda: svc.policy_execute(body.target_c, body.speed))


@command.post("/task/step", response_model=s.TaskOut)
def post_task_step(svc: Svc, key: IdemKey, wait: Wait = False) -> JSONResponse:
    return _idempotent(svc, key, "task/step", {"wait": wait}, lambda: svc.task_step(wait))


@command.post("/task/run", response_model=s.TaskOut)
def post_task_run(svc: Svc, key: IdemKey, wait: Wait = False) -> JSONResponse:
    return _idempotent(svc, key, "task/run", {"wait": wait}, lambda: svc.task_run(wait))


@command.post("/task/phases/{name}", response_model=s.TaskOut, responses={404: {"model": s.ErrorOut}})
def post_task_phase(name: str, svc: Svc, key: IdemKey, wait: Wait = False) -> JSONResponse:
    return _idempotent(svc, key, f"task/phases/{name}", {"wait": wait}, lambda: svc.task_phase(name, wait))


@command.post("/task/holds", response_model=s.TaskOut)
def post_task_holds(body: s.TaskHolds, svc: Svc) -> dict:
    return svc.task_holds(body.after_perceive, body.before_insert)


@command.post("/task/approve", response_model=s.TaskOut)
def post_task_approve(svc: Svc) -> dict:
    return svc.task_decide(True)


@command.post("/task/refuse", response_model=s.TaskOut)
def post_task_refuse(svc: Svc) -> dict:
    return svc.task_decide(False)


@command.post("/task/abort", response_model=s.TaskOut)
def post_task_abort(svc: Svc) -> dict:
    return svc.task_abort()
