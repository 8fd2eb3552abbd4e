"""The record: runs, the run log and its hash-chain check, and the console's metrics."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from server.api import schemas as s
from server.api.deps import READ, Idem, Svc

router = APIRouter(prefix="/api", tags=["history"], dependencies=READ)


@router.get("/runs", response_model=list[s.RunSummary])
def get_runs(svc: Svc) -> list:
    return svc.runs()


@router.get("/runs/{run_id}", response_model=s.RunOut, responses={404: {"model": s.ErrorOut}})
def get_run(run_id: int, svc: Svc) -> dict:
    return svc.run(run_id)


@router.get("/log", response_model=list[s.LogRowOut])
def get_log(svc: Svc, after: Annotated[int, Query(ge=0)] = 0, limit: Annotated[int, Query(ge=1, le=1000)] = 100,
            kind: Annotated[str | None, Query(pattern="^(command|state|result|event)$")] = None) -> list:
    return svc.log_rows(after, limit, kind)


@router.get("/log/verify", response_model=s.LogVerifyOut)
def get_log_verify(svc: Svc) -> dict:
    return svc.verify_log()


@router.get("/metrics", response_model=s.MetricsOut)
def get_metrics(svc: Svc, idem: Idem) -> dict:
    return {**svc.metrics(), "executions": idem.executions}
