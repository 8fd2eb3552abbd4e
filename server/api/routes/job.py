"""The whole job: the procedure a job would run at the site in force (server/task/procedure.py)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from manway.server.api.deps import READ, READ_ERRORS, Svc, errors
from manway.server.task.procedure import JobKind, Procedure

router = APIRouter(prefix="/api/job", tags=["job"], dependencies=READ, responses=READ_ERRORS)


@router.get("/procedure", response_model=Procedure, responses=errors(404))
def get_procedure(svc: Svc, kind: JobKind = JobKind.INSTALL,
                  manway: Annotated[list[str] | None, Query(max_length=4, description=(
                      "the man-ways, in the order the installation visits them (repeat the "
                      "parameter); none: the site's job man-way"))] = None) -> Procedure:
    """The steps of a ``kind`` job (``install``, ``remove``, ``full``) on the chosen man-ways
    of the site in force, in order, as the operator reads them: at each man-way PERCEIVE,
    PLAN_BASE, NAVIGATE, then per segment PICK, INSERT, ATTACH, RETRACT (the removal: REACH,
    DETACH, EXTRACT, PLACE, last segment first). 404 names the site's man-ways when one is
    unknown; 422 when one is asked twice or a nozzle has fewer seats than the dam segments."""
    return svc.procedure(kind, manway)
