"""The record: runs, the run log, its chain's check and signed head, and the console's metrics."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query

from server.api import schemas as s
from server.api.deps import READ, Idem, Svc
from twin.errors import InvalidInputError

ROW_ID_MAX = 2**63 - 1  # SQLite's INTEGER
HEX64 = "^[0-9a-f]{64}$"

router = APIRouter(prefix="/api", tags=["history"], dependencies=READ)


@router.get("/runs", response_model=list[s.RunSummary])
def get_runs(svc: Svc) -> list:
    return svc.runs()


@router.get("/runs/{run_id}", response_model=s.RunOut, responses={404: {"model": s.ErrorOut}})
def get_run(run_id: Annotated[int, Path(ge=1, le=ROW_ID_MAX)], svc: Svc) -> dict:
    return svc.run(run_id)


@router.get("/log", response_model=list[s.LogRowOut])
def get_log(svc: Svc, after: Annotated[int, Query(ge=0, le=ROW_ID_MAX)] = 0,
            limit: Annotated[int, Query(ge=1, le=1000)] = 100,
            kind: Annotated[str | None, Query(pattern="^(command|state|result|event)$")] = None) -> list:
    return svc.log_rows(after, limit, kind)


@router.get("/log/head", response_model=s.LogHeadOut)
def get_log_head(svc: Svc) -> dict:
    """The log's signed head: record it elsewhere, and later pass it to ``/api/log/verify``
    to prove the log still reaches it (a cut-off tail or a rewrite is detected)."""
    return svc.log_head()


@router.get("/log/verify", response_model=s.LogVerifyOut, responses={422: {"model": s.ErrorOut}})
def get_log_verify(svc: Svc,
                   head_rows: Annotated[int | None, Query(ge=0, le=ROW_ID_MAX)] = None,
                   head_hash: Annotated[str | None, Query(pattern=HEX64)] = None,
                   head_time: Annotated[float | None, Query(ge=0, le=1e11, allow_inf_nan=False)] = None,
                   head_signature: Annotated[str | None, Query(pattern=HEX64)] = None) -> dict:
    """Check the file, every row's HMAC link and, given a recorded head (all four
    ``head_*``), that the log still reaches it. A damaged log answers ``ok: false`` with the reason."""
    given = [v is not None for v in (head_rows, head_hash, head_time, head_signature)]
    if any(given) and not all(given):
        raise InvalidInputError("a recorded head needs all of head_rows, head_hash, head_time and head_signature")
    head = {"rows": head_rows, "head_hash": head_hash, "time": head_time, "signature": head_signature} \
        if all(given) else None
    return svc.verify_log(head)


@router.get("/metrics", response_model=s.MetricsOut)
def get_metrics(svc: Svc, idem: Idem) -> dict:
    return {**svc.metrics(), "executions": idem.executions}
