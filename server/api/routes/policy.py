"""The trained passage policy as a manual command: plan, verify and run a passage."""

from __future__ import annotations

from fastapi import APIRouter

from manway.server.api import schemas as s
from manway.server.api.deps import COMMAND, COMMAND_ERRORS, Idem, IdemKey, Svc, errors, idempotent

router = APIRouter(prefix="/api", tags=["policy"])


@router.post("/policy/execute", response_model=s.PassageResult, dependencies=COMMAND,
             responses={**COMMAND_ERRORS, **errors(503)})
def post_policy_execute(body: s.PolicyExecute, svc: Svc, idem: Idem, key: IdemKey):
    """Run the trained passage policy from home to a target in C, its path verified against
    the live scene before it starts. Only in the scene it was trained for (the base at
    ``planning.passage.BASE_POSE_C`` within 2 cm / 1 deg, the arm at home): 409 otherwise;
    503 when no policy is installed."""
    return idempotent(idem, key, "policy/execute", body.model_dump(),
                      lambda: svc.policy_execute(body.target_c, body.speed))
