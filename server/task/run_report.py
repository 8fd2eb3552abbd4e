"""A past run's report: what an operator, a reviewer or an auditor reads of one run.

:func:`build_report` turns the run log's rows of one run (and the log's signed head and
check, at the time of the report) into a :class:`RunReport`: the outcome, who started it,
the site, the holds and the operator's decisions, the stops, the recoveries, the headline
figures of each phase (seating error, clearance, times) and the log's verification head.
:mod:`server.view.report_render` lays it out as HTML (print CSS) and as PDF.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

from manway.server.runlog import TERMINAL, LogRow

Outcome = Literal["DONE", "FAULT", "ESTOP", "INTERRUPTED", "OPEN"]

# the headline figures of each phase: (label, payload keys from the result's top, scale, unit)
FIGURES: dict[str, tuple[tuple[str, tuple[str, ...], float, str], ...]] = {
    "PERCEIVE": (("compartment error against the twin", ("error_vs_twin_m",), 1000.0, "mm"),
                 ("heading error against the twin", ("yaw_error_vs_twin_deg",), 1.0, "deg"),
                 ("ICP RMSE", ("rmse_m",), 1000.0, "mm")),
    "PLAN_BASE": (("robust feasibility", ("robust_feasibility",), 1.0, ""),),
    "NAVIGATE": (("base error on the floor", ("translation_error_m",), 1000.0, "mm"),
                 ("base heading error", ("yaw_error_deg",), 1.0, "deg")),
    "PICK": (("seal gap", ("seal_gap_m",), 1000.0, "mm"),),
    "INSERT": (("verified minimum clearance", ("verification", "min_clearance_m"), 1000.0, "mm"),
               ("dam to its attach pose after the passage", ("attach_error_m",), 1000.0, "mm")),
    "ATTACH": (("seating error", ("position_error_m",), 1000.0, "mm"),
               ("seating angle error", ("angle_error_deg",), 1.0, "deg"),
               ("seating tolerance", ("tolerance_m",), 1000.0, "mm")),
    "RETRACT": (),
}


class Figure(BaseModel):
    phase: str
    label: str
    value: float = Field(description="in ``unit``")
    unit: str


class PhaseLine(BaseModel):
    phase: str
    ok: bool = Field(description="the phase finished (false: it failed, ``error`` says why)")
    wall_s: float | None = Field(description="wall time of the phase [s]")
    error: str | None


class HoldLine(BaseModel):
    ts: float = Field(description="when the run stopped at the hold (Unix time [s])")
    point: str = Field(description="after_perceive or before_insert")
    summary: str = Field(description="what the hold panel said")
    decision: str | None = Field(description="approve or refuse; null: no decision in this run")
    reason: str | None = Field(description="the operator's reason, as logged")
    decided_ts: float | None
    by: str | None = Field(description="the station that decided (and its client)")


class StopLine(BaseModel):
    ts: float
    kind: str = Field(description="estop, abort, link_lost or a state (FAULT, STOPPED)")
    detail: str
    by: str | None


class RecoveryLine(BaseModel):
    ts: float
    action: str
    ok: bool | None = Field(description="null: no result logged for it")
    detail: str
    by: str | None


class VerificationHead(BaseModel):
    """The log's signed head and check at the time of the report (``GET /api/log/head``)."""

    rows: int
    head_hash: str
    time: float
    signature: str
    chain_ok: bool = Field(description="the whole log passed its keyed hash-chain check")
    reason: str | None
    first_row: int = Field(description="this run's first log row id")
    last_row: int = Field(description="this run's last log row id")


class RunReport(BaseModel):
    """One past run, as its report shows it."""

    run_id: int
    outcome: Outcome = Field(description="the run's first terminal state (OPEN while it runs)")
    outcome_reason: str | None
    started: float = Field(description="Unix time [s]")
    ended: float = Field(description="Unix time [s]")
    duration_s: float
    site: str | None = Field(description="the site's name and man-way")
    site_sha256: str | None
    started_by: str | None = Field(description="the station (and client) whose command started the run")
    phases: list[PhaseLine]
    holds: list[HoldLine]
    stops: list[StopLine]
    recoveries: list[RecoveryLine]
    figures: list[Figure]
    head: VerificationHead


def _by(payload: dict) -> str | None:
    by = payload.get("by")
    if not isinstance(by, dict) or "station" not in by:
        return None
    return f"{by['station']} ({by.get('client', '?')})"


def _stop_detail(p: dict) -> str:
    if p.get("reason"):
        return str(p["reason"])
    via = "the stop line" if p.get("via") == "stop_line" else "the console"
    lat = p.get("latency_ms")
    return f"via {via}" + (f", zero velocity {float(lat):.1f} ms after it was received" if lat is not None else "")


def _dig(payload: dict, keys: tuple[str, ...]) -> float | None:
    v = payload
    for k in keys:
        if not isinstance(v, dict) or k not in v:
            return None
        v = v[k]
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def build_report(run_id: int, rows: list[LogRow], head: dict, verify: dict) -> RunReport:
    """The report of run ``run_id`` from its log rows (in id order, all of one run), the
    log's signed head (``RunLog.head()``) and its check (``RunLog.verify()``).

    Raises ValueError when ``rows`` is empty or holds another run's row."""
    if not rows:
        raise ValueError(f"run {run_id} has no log rows")
    if any(r.run_id != run_id for r in rows):
        raise ValueError(f"rows of another run given for run {run_id}")
    states = [r for r in rows if r.kind == "state"]
    final = next((r for r in states if r.payload.get("to") in TERMINAL), None)
    site = next((r for r in rows if r.kind == "event" and r.name == "site"), None)
    phases, figures = [], []
    for r in rows:
        if r.kind != "result":
            continue
        p = r.payload
        wall = p.get("wall_s")
        phases.append(PhaseLine(phase=r.name, ok=bool(p.get("ok")), wall_s=float(wall) if wall is not None else None,
                                error=None if p.get("ok") else str(p.get("error", ""))))
        if p.get("ok"):
            for label, keys, scale, unit in FIGURES.get(r.name, ()):
                v = _dig(p, keys)
                if v is not None:
                    figures.append(Figure(phase=r.name, label=label, value=round(v * scale, 3), unit=unit))
    holds: list[HoldLine] = []
    for r in rows:
        if r.kind == "event" and r.name == "hold":
            holds.append(HoldLine(ts=r.ts, point=str(r.payload.get("point")), summary=str(r.payload.get("summary", "")),
                                  decision=None, reason=None, decided_ts=None, by=None))
        elif r.kind == "event" and r.name == "decision":
            open_ = next((h for h in reversed(holds) if h.point == r.payload.get("point") and h.decision is None), None)
            if open_ is not None:
                open_.decision, open_.reason = str(r.payload.get("decision")), str(r.payload.get("reason", ""))
                open_.decided_ts, open_.by = r.ts, _by(r.payload)
    stops = [StopLine(ts=r.ts, kind=r.name, detail=_stop_detail(r.payload), by=_by(r.payload))
             for r in rows if r.kind == "command" and r.name in ("estop", "task_abort", "link_lost")]
    stops += [StopLine(ts=r.ts, kind=str(r.payload.get("to")), detail=str(r.payload.get("reason") or ""),
                       by=_by(r.payload))
              for r in states if r.payload.get("to") in ("FAULT", "ESTOP", "STOPPED", "INTERRUPTED")]
    stops.sort(key=lambda s: s.ts)
    recoveries: list[RecoveryLine] = []
    for r in rows:
        if r.kind == "event" and r.name == "recovery":
            recoveries.append(RecoveryLine(ts=r.ts, action=str(r.payload.get("action")), ok=None,
                                           detail=str(r.payload.get("detail") or ""), by=_by(r.payload)))
        elif r.kind == "event" and r.name == "recovery_result":
            act = r.payload.get("action")
            open_ = next((x for x in reversed(recoveries) if x.action == act and x.ok is None), None)
            if open_ is not None:
                open_.ok = bool(r.payload.get("ok"))
                if not open_.ok:
                    open_.detail = f"{open_.detail} - failed: {r.payload.get('error', '')}".strip(" -")
    start = next((r for r in states if r.payload.get("from") == "IDLE"), states[0] if states else rows[0])
    name = site.payload.get("name") if site else None
    return RunReport(
        run_id=run_id, outcome=final.payload["to"] if final else "OPEN",
        outcome_reason=(final.payload.get("reason") if final else None),
        started=rows[0].ts, ended=rows[-1].ts, duration_s=round(rows[-1].ts - rows[0].ts, 3),
        site=f"{name} (man-way {site.payload.get('manway')})" if name else None,
        site_sha256=site.payload.get("sha256") if site else None, started_by=_by(start.payload),
        phases=phases, holds=holds, stops=stops, recoveries=recoveries, figures=figures,
        head=VerificationHead(rows=int(head["rows"]), head_hash=str(head["head_hash"]), time=float(head["time"]),
                              signature=str(head["signature"]), chain_ok=bool(verify.get("ok")),
                              reason=verify.get("reason"), first_row=rows[0].id, last_row=rows[-1].id))
