"""The record: runs, the run log and its hash-chain check, and the console's metrics."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query

from server.api import schemas as s
from server.api.deps import READ, READ_ERRORS, Idem, Svc, errors

router = APIRouter(prefix="/api", tags=["history"], dependencies=READ, responses=READ_ERRORS)


@router.get("/runs", response_model=list[s.RunSummary])
def get_runs(svc: Svc) -> list:
    """Every run in the log: when it started and ended, and how it ended."""
    return svc.runs()


@router.get("/runs/{run_id}", response_model=s.RunOut, responses=errors(404))
def get_run(run_id: int, svc: Svc) -> dict:
    """One run: its phase results (typed, as in ``GET /api/task``), the failed phase, its
    state transitions and the commands given during it (404 when there is no such run)."""
    return svc.run(run_id)


@router.get("/runs/{run_id}/trajectory", response_model=s.RunTrajectory, responses=errors(404))
def get_run_trajectory(run_id: int, svc: Svc) -> s.RunTrajectory:
    """What the robot did in a run, sampled every 50 ms of simulated time while its phases
    ran: time, joints, TCP and base (404 when there is no such run)."""
    return svc.run_trajectory(run_id)


@router.get("/log", response_model=list[s.LogRowOut])
def get_log(svc: Svc, after: Annotated[int, Query(ge=0, description="rows with a larger id")] = 0,
            limit: Annotated[int, Query(ge=1, le=1000)] = 100,
            kind: Annotated[Literal["command", "state", "result", "event"] | None, Query()] = None) -> list:
    """The run log's rows in order (page with ``after``)."""
    return svc.log_rows(after, limit, kind)


@router.get("/log/verify", response_model=s.LogVerifyOut)
def get_log_verify(svc: Svc) -> dict:
    """Recompute the log's hash chain: a row edited, deleted or reordered is found."""
    return svc.verify_log()


@router.get("/metrics", response_model=s.MetricsOut)
def get_metrics(svc: Svc, idem: Idem) -> dict:
    """Uptime, run outcomes, e-stop and REST latencies, phase times, and the paper's
    Table 4 over the run history."""
    return {**svc.metrics(), "executions": idem.executions}
