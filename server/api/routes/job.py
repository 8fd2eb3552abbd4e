"""The whole job: the procedure a job would run at the site in force (server/task/procedure.py),
and the job itself, run by the task machine (server/task/job.py): start it, read its
progress, resume it from the step where it stopped, cancel it."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query
from pydantic import Field

from manway.server.api.deps import (
    COMMAND,
    COMMAND_ERRORS,
    READ,
    READ_ERRORS,
    Idem,
    OptionalIdemKey,
    Svc,
    errors,
    idempotent,
)
from manway.server.api.schemas import Strict
from manway.server.task.job import JobStatus
from manway.server.task.procedure import JobKind, Procedure

router = APIRouter(prefix="/api/job", tags=["job"])


class JobStart(Strict):
    kind: Literal["install", "remove", "full"] = Field(
        "install", description="install (onto empty seats, from IDLE); remove (the segments an installation at "
                               "the man-way put in place, last in first out, from where it left the machine: "
                               "DONE); full (the installation, then the removal)")
    manways: list[str] | None = Field(None, max_length=4, description=(
        "the man-ways, in the order the installation visits them; none: the site's job man-way (the only "
        "one the machine works at yet)"))


@router.get("", response_model=JobStatus, dependencies=READ, responses=READ_ERRORS)
def get_job(svc: Svc) -> JobStatus:
    """The job's progress: its procedure, each step's state (pending, running, done, stopped,
    failed), times, attempts and reason, the step where it stopped, the segments it has put
    in place, and whether (and how) it can be resumed now."""
    return svc.job_status()


@router.post("/start", response_model=JobStatus, dependencies=COMMAND, responses={**COMMAND_ERRORS, **errors(404)})
def post_job(body: JobStart, svc: Svc, idem: Idem, key: OptionalIdemKey = None) -> JobStatus:
    """Start a job: the machine runs its steps (the seven phases for the first segment, then
    the hand-over and PICK .. RETRACT for each next one; a removal's REACH, DETACH, EXTRACT,
    PLACE per segment, last in first out, each segment taken back from its slot onto its
    seat first), with the operator holds as set (``/api/task/holds``). 409 while a job has
    not ended, or an install or full job unless the task is IDLE with the seats empty, or a
    remove job unless it is DONE with the dam's segments in place; 422 for a man-way other
    than the site's job man-way; 404 for a
    man-way the site has not."""
    return idempotent(idem, key, "job", body.model_dump(mode="json"),
                      lambda: svc.job_start(body.kind, body.manways))


@router.post("/resume", response_model=JobStatus, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_job_resume(svc: Svc, idem: Idem, key: OptionalIdemKey = None) -> JobStatus:
    """Go on from the step where the job stopped: the machine's resume recovery where it is
    offered, or, from IDLE (the run reset, the service restarted and acknowledged), that
    step's segment again from the man-way's measurements. 409 with the reason otherwise
    (``GET /api/job`` -> ``resume_why_not``)."""
    return idempotent(idem, key, "job/resume", {}, svc.job_resume)


@router.post("/cancel", response_model=JobStatus, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_job_cancel(svc: Svc) -> JobStatus:
    """End the job where it stands (nothing moves; 409 while the machine runs)."""
    return svc.job_cancel()


@router.get("/procedure", response_model=Procedure, dependencies=READ, responses={**READ_ERRORS, **errors(404)})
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
