"""Navigation as a service: drive the base to a pose with the task's navigator."""

from __future__ import annotations

from fastapi import APIRouter

from manway.server.api import schemas as s
from manway.server.api.deps import COMMAND, COMMAND_ERRORS, Idem, IdemKey, Svc, errors, idempotent

router = APIRouter(prefix="/api/navigation", tags=["navigation"])


@router.post("/goto", response_model=s.DriveResult, dependencies=COMMAND, responses={**COMMAND_ERRORS, **errors(503)})
def post_goto(body: s.NavigationGoto, svc: Svc, idem: Idem, key: IdemKey):
    """Plan a path around the compartment and drive the base to the goal (tracked with the
    localiser, aligned at the end), answering when it stands there: the drive and its
    error against the goal. The goal and the path are checked before anything moves (422);
    refused while a phase runs, the arm moves or the console is e-stopped (409); an e-stop
    during the drive stops it (409). Takes as long as the drive in simulated time."""
    return idempotent(idem, key, "navigation/goto", body.model_dump(mode="json"), lambda: svc.navigate_to(body.goal))
