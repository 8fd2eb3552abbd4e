"""The record: runs, the run log, its chain's check and signed head, and the console's metrics."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Path, Query

from manway.server.api import schemas as s
from manway.server.api.deps import READ, READ_ERRORS, Idem, Svc, errors

router = APIRouter(prefix="/api", tags=["history"], dependencies=READ, responses=READ_ERRORS)

ROW_ID_MAX = 2**63 - 1  # SQLite's INTEGER: larger ids are 422, not a database overflow
RunId = Annotated[int, Path(ge=1, le=ROW_ID_MAX)]
Hex64 = Annotated[str, Query(pattern="^[0-9a-f]{64}$")]


@router.get("/runs", response_model=list[s.RunSummary])
def get_runs(svc: Svc) -> list:
    """Every run in the log: when it started and ended, and how it ended (its first terminal
    state, never rewritten; ``INTERRUPTED`` when the service stopped during it)."""
    return svc.runs()


@router.get("/runs/{run_id}", response_model=s.RunOut, responses=errors(404))
def get_run(run_id: RunId, svc: Svc) -> dict:
    """One run: its phase results (typed, as in ``GET /api/task``), the failed phase, its
    state transitions and the commands given during it (404 when there is no such run)."""
    return svc.run(run_id)


@router.get("/runs/{run_id}/trajectory", response_model=s.RunTrajectory, responses=errors(404))
def get_run_trajectory(run_id: RunId, svc: Svc) -> s.RunTrajectory:
    """What the robot did in a run, sampled every 50 ms of simulated time while its phases
    ran: time, joints, TCP and base (404 when there is no such run)."""
    return svc.run_trajectory(run_id)


@router.get("/log", response_model=list[s.LogRowOut])
def get_log(svc: Svc, after: Annotated[int, Query(ge=0, le=ROW_ID_MAX, description="rows with a larger id")] = 0,
            limit: Annotated[int, Query(ge=1, le=1000)] = 100,
            kind: Annotated[Literal["command", "state", "result", "event"] | None, Query()] = None) -> list:
    """The run log's rows in order (page with ``after``)."""
    return svc.log_rows(after, limit, kind)


@router.get("/log/head", response_model=s.LogHeadOut)
def get_log_head(svc: Svc) -> dict:
    """The log's signed head (rows, last hash, time, HMAC signature): record it elsewhere and
    later give it to ``/api/log/verify/head`` to prove the log still reaches it."""
    return svc.log_head()


@router.get("/log/verify", response_model=s.LogVerifyOut)
def get_log_verify(svc: Svc) -> dict:
    """Check the file and every row's HMAC link: a row edited, deleted, inserted, reordered
    or re-hashed without the key is found; a damaged file answers ``ok: false`` with the
    reason."""
    return svc.verify_log()


@router.get("/log/verify/head", response_model=s.LogVerifyOut)
def get_log_verify_head(svc: Svc, rows: Annotated[int, Query(ge=0, le=ROW_ID_MAX)], head_hash: Hex64,
                        time: Annotated[float, Query(ge=0, le=1e11, allow_inf_nan=False)],
                        signature: Hex64) -> dict:
    """``/api/log/verify`` and a head recorded earlier (``GET /api/log/head``): the head must be
    this console's and the log must still reach it (a cut-off tail or a rewrite is found)."""
    return svc.verify_log({"rows": rows, "head_hash": head_hash, "time": time, "signature": signature})


@router.get("/metrics", response_model=s.MetricsOut)
def get_metrics(svc: Svc, idem: Idem) -> dict:
    """Uptime, run outcomes, e-stop and REST latencies, phase times, and the paper's
    Table 4 over the run history."""
    return {**svc.metrics(), "executions": idem.executions}
