"""The trained passage policy as a manual command: plan, verify and run a passage."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from server.api import schemas as s
from server.api.deps import COMMAND, COMMAND_ERRORS, Idem, IdemKey, Svc, idempotent

router = APIRouter(prefix="/api", tags=["policy"])


@router.post("/policy/execute", response_model=s.PolicyOut, dependencies=COMMAND,
             responses={**COMMAND_ERRORS, 503: {"model": s.ErrorOut}})
def post_policy_execute(body: s.PolicyExecute, svc: Svc, idem: Idem, key: IdemKey) -> JSONResponse:
    return idempotent(idem, key, "policy/execute", body.model_dump(),
                      lambda: svc.policy_execute(body.target_c, body.speed))
