"""The record: runs (filtered), their replay axis and report, the run log, its chain's
check and signed head, and the console's metrics."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Path, Query
from fastapi.responses import HTMLResponse, Response

from manway.server.api import schemas as s
from manway.server.api.deps import READ, READ_ERRORS, Idem, Svc, errors
from manway.server.view.report_render import report_html, report_pdf

router = APIRouter(prefix="/api", tags=["history"], dependencies=READ, responses=READ_ERRORS)

ROW_ID_MAX = 2**63 - 1  # SQLite's INTEGER: larger ids are 422, not a database overflow
RunId = Annotated[int, Path(ge=1, le=ROW_ID_MAX)]
Hex64 = Annotated[str, Query(pattern="^[0-9a-f]{64}$")]


Outcome = Literal["DONE", "FAULT", "ESTOP", "INTERRUPTED", "OPEN"]
Time = Annotated[float | None, Query(ge=0, le=1e11, allow_inf_nan=False)]
Name = Annotated[str | None, Query(min_length=1, max_length=80)]
PDF = {200: {"content": {"application/pdf": {"schema": {"type": "string", "format": "binary"}}}}}


@router.get("/runs", response_model=list[s.RunSummary])
def get_runs(svc: Svc, outcome: Annotated[Outcome | None, Query(description="OPEN: not ended")] = None,
             since: Annotated[Time, Query(description="started at or after (Unix time [s])")] = None,
             until: Annotated[Time, Query(description="started at or before (Unix time [s])")] = None,
             site: Annotated[Name, Query(description="the site's name")] = None,
             station: Annotated[Name, Query(description="the station that started it")] = None) -> list:
    """The runs in the log, those matching every filter given: when each started and ended,
    how it ended (its first terminal state, never rewritten; ``INTERRUPTED`` when the
    service stopped during it), its site and the station that started it."""
    return svc.runs(outcome, since, until, site, station)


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


@router.get("/runs/{run_id}/timeline", response_model=s.RunTimeline, responses=errors(404))
def get_run_timeline(run_id: RunId, svc: Svc) -> s.RunTimeline:
    """The run's replay axis: each trajectory sample's time from 0 and phase, and the run's
    events (phases, holds and decisions, stops, faults, recoveries) placed on it."""
    return svc.run_timeline(run_id)


@router.get("/runs/{run_id}/report", response_class=HTMLResponse, responses={**errors(404), 200: {
    "content": {"text/html": {"schema": {"type": "string", "format": "binary"}}}}})
def get_run_report(run_id: RunId, svc: Svc) -> HTMLResponse:
    """The run's report as a printable HTML page: outcome, who started it, the site, phases,
    figures (seating error, clearance, times), holds and decisions, stops, recoveries, and
    the log's signed head and chain check now."""
    return HTMLResponse(report_html(svc.run_report(run_id)), headers={"Cache-Control": "no-store"})


@router.get("/runs/{run_id}/report.json", response_model=s.RunReport, responses=errors(404))
def get_run_report_json(run_id: RunId, svc: Svc) -> s.RunReport:
    """The run's report's content (what the HTML and the PDF lay out)."""
    return svc.run_report(run_id)


@router.get("/runs/{run_id}/report.pdf", response_class=Response, responses={**errors(404), **PDF})
def get_run_report_pdf(run_id: RunId, svc: Svc) -> Response:
    """The run's report as an A4 PDF (its document info names the run and its outcome)."""
    return Response(report_pdf(svc.run_report(run_id)), media_type="application/pdf",
                    headers={"Content-Disposition": f'attachment; filename="manway-run-{run_id}.pdf"',
                             "Cache-Control": "no-store"})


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
