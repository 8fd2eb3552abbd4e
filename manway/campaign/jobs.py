"""``manway evaluate --job install``: each trial a whole job (server/task/job.py), every segment
of the site's dam, on one randomised scene, scored against the twin's truth.

A job trial runs headless through the same console, task machine and job runner the operator
console uses (:class:`manway.campaign.trials.TrialRunner`'s console, lockstep), with no hold:
the job is started and runs to its end (done, or stopped at a step). Its record: the job's
success (done, every segment within the seating tolerance of its seat on the truth, no
contact), per segment its success and seating error, the contacts, the job's stops (an
operator's stops apart from the others), and the job's time in simulated and wall seconds;
with the last segment's run's Table 4 measures (perception and navigation against the truth,
:func:`manway.campaign.trials.score_trial`). :func:`summarise_jobs` is Table 4 per job.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from manway.campaign.summary import _stats, summarise, wilson_ci95
from manway.campaign.trials import SETTLE_S, TRIAL_TIMEOUT_S, score_trial
from manway.twin import constants as c
from manway.twin.transforms import rotation_angle_deg

JOB_KINDS = ("install", "remove", "full")
JOB_TIMEOUT_S = 3 * TRIAL_TIMEOUT_S  # wall seconds one job may take before it is ended as a failed trial
OPERATOR = ("e-stop", "operator", "refused", "cancelled")  # a stop that the operator (or the stop line) made


def segment_seat_error(twin, slot: int) -> tuple[float, float]:
    """The truth: the segment handed over to slot ``slot`` (its box in the compartment)
    against its seat's attach pose (m, deg)."""
    m, d = twin.model, twin.data
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"segment_slot_{slot}")
    seat = twin._seat_bodies[slot]
    rs = d.xmat[seat].reshape(3, 3)
    want = d.xpos[seat] + rs[:, 2] * (c.SEAT_STANDOFF_M + c.DAM_SIZE_M[2] / 2)
    rg = d.geom_xmat[g].reshape(3, 3)
    ang = min(rotation_angle_deg(rs, rg), rotation_angle_deg(rs @ np.diag([-1, -1, 1]), rg))
    return float(np.linalg.norm(d.geom_xpos[g] - want)), float(ang)


def stops_of(log, job_id: int) -> list[dict]:
    """The job's stops from the run log's job rows: each time it became stopped (or was
    interrupted), at which step, why, and whether the operator made it."""
    out, last = [], None
    for row in log.rows(kind="event", name="job", limit=100_000):
        p = row.payload
        if p.get("job_id") != job_id:
            continue
        st = p.get("state")
        if st in ("stopped", "interrupted") and last not in ("stopped", "interrupted"):
            prog = p.get("progress") or {}
            steps = prog.get("steps") or []
            cur = next((i for i, r in enumerate(steps) if r.get("state") != "done"), None)
            why = str(p.get("reason") or "")
            out.append({"step": cur, "reason": why[:200], "operator": any(w in why.lower() for w in OPERATOR)})
        last = st
    return out


def run_job(runner, seed: int, kind: str = "install") -> dict:
    """One job trial on ``runner`` (a :class:`TrialRunner`): a new scene from ``seed``, the
    ``kind`` job on the site's job man-way, to its end; its record (module doc)."""
    from manway.twin.errors import InvalidInputError

    if kind != "install":
        raise InvalidInputError(f"job: only 'install' jobs run yet (the removal is not implemented); got {kind!r}")
    con = runner.console
    if con.machine.state.value == "ESTOP":
        con.reset()
    con.reset_scene(int(seed), new_trial=True)
    runner.monitor.ticks, runner.monitor.first = 0, []
    with con.sim.access() as twin:
        scenario = twin.scenario
        truth_c, start = np.array(scenario.compartment_pose), np.array(scenario.robot_start)
        sim0 = twin.time
    t0 = time.perf_counter()
    con.job_start(kind, None)
    job = con.job_status()
    while time.perf_counter() - t0 < JOB_TIMEOUT_S:
        job = con.job_status()
        if job.state.value in ("done", "stopped", "cancelled", "interrupted") and not con.machine.busy:
            break
        time.sleep(0.05)
    finished = job.state.value in ("done", "stopped", "cancelled", "interrupted")
    wall = time.perf_counter() - t0
    if not finished and con.machine.busy:
        con.estop(time.perf_counter())  # a job past its time: stopped, scored as it stands
        con.machine.wait(60.0)
    task = con.task()
    n = job.progress.procedure.segments if job.progress is not None else 0
    with con.sim.access() as twin:
        sim_s = twin.time - sim0
        twin.step(int(SETTLE_S / c.TIMESTEP_S))
        dam_state = twin.dam_state()
        base_final = twin.base_pose()
        handed = set(twin.seated_slots())
        segs = []
        for k in range(n):
            if k in handed:
                e = segment_seat_error(twin, k)
            elif dam_state == "attached" and twin.current_seat() == k:
                e = twin.attach_error()
            else:
                e = None
            ok = e is not None and e[0] <= c.ATTACH_TOL_M and e[1] <= c.ATTACH_TOL_DEG
            segs.append({"segment": k, "seated": bool(ok),
                         "seating_error_m": None if e is None else round(float(e[0]), 5),
                         "seating_error_deg": None if e is None else round(float(e[1]), 4)})
        attach_err = twin.attach_error()
    rec = score_trial(seed, task, truth_c, start, base_final, dam_state, attach_err, sim_s, wall,
                      runner.monitor.ticks, list(runner.monitor.first), finished)
    stops = stops_of(con.log, job.job_id)
    steps = [] if job.progress is None else [r.state.value for r in job.progress.steps]
    rec.update({
        "job": kind, "job_id": job.job_id, "job_state": job.state.value, "job_reason": job.reason,
        "steps": len(steps), "steps_done": steps.count("done"),
        "stopped_at": None if job.stopped_at is None else job.progress.procedure.steps[job.stopped_at].text,
        "segments": segs, "operator_stops": sum(s["operator"] for s in stops),
        "other_stops": sum(not s["operator"] for s in stops), "stops": stops,
        "job_sim_s": round(float(sim_s), 3), "job_wall_s": round(float(wall), 3),
    })
    rec["job_success"] = (job.state.value == "done" and all(s["seated"] for s in segs) and rec["contact_ticks"] == 0)
    return rec


def summarise_jobs(records: list[dict]) -> dict:
    """Table 4 per job: the jobs' success (and its 95 % interval), the segments seated within
    the tolerance, their seating errors on the truth, contacts, the stops (the operator's
    apart), the job's simulated and wall time; beside the per-run Table 4 rows of the last
    segment's run (:func:`manway.campaign.summary.summarise`)."""
    n = len(records)
    ok = sum(bool(r.get("job_success")) for r in records)
    segs = [s for r in records for s in r.get("segments", [])]
    seg_ok = sum(bool(s["seated"]) for s in segs)
    done = [r for r in records if r.get("job_state") == "done"]
    base = summarise(records)
    return {
        "jobs": n, "job": records[0].get("job") if records else None,
        "job_success_pct": round(100 * ok / max(n, 1), 2), "job_success_ci95": wilson_ci95(ok, n),
        "segments": len(segs), "segment_success_pct": round(100 * seg_ok / max(len(segs), 1), 2),
        "segment_success_ci95": wilson_ci95(seg_ok, len(segs)),
        "seating_error_m": _stats([s["seating_error_m"] for s in segs]),
        "seating_error_deg": _stats([s["seating_error_deg"] for s in segs]),
        "contacts": sum(1 for r in records if r.get("contact_ticks")),
        "operator_stops": sum(r.get("operator_stops", 0) for r in records),
        "other_stops": sum(r.get("other_stops", 0) for r in records),
        "stopped_at": {str(r["seed"]): r.get("stopped_at") for r in records if r.get("job_state") != "done"},
        "job_sim_s": {k: v for k, v in _stats([r.get("job_sim_s") for r in done]).items() if k in ("median", "max")},
        "job_wall_s": {k: v for k, v in _stats([r.get("job_wall_s") for r in records]).items()
                       if k in ("median", "max")},
        "perception_error_rate": base["perception_error_rate"],
        "navigation_error_rate": base["navigation_error_rate"],
        "trajectory_success_pct": base["trajectory_success_pct"],
        "harness_errors": sum(1 for r in records if r.get("outcome") == "ERROR"),
        "unnoticed_drops": base["unnoticed_drops"],
    }


def table4_job(summary: dict) -> str:
    """Table 4 per job as Markdown lines (what ``manway evaluate --job`` prints)."""
    s = summary

    def f(v, unit=""):
        return "–" if v is None else f"{v}{unit}"

    lo, hi = s["job_success_ci95"]
    rows = [("jobs", s["jobs"]),
            ("job success", f"{s['job_success_pct']} % (95 % CI {lo}-{hi})"),
            ("segments seated within tolerance", f"{s['segment_success_pct']} % of {s['segments']}"),
            ("seating error (median / max)", f"{f(s['seating_error_m']['median'], ' m')} / "
                                             f"{f(s['seating_error_m']['max'], ' m')}, "
                                             f"{f(s['seating_error_deg']['median'], ' deg')} / "
                                             f"{f(s['seating_error_deg']['max'], ' deg')}"),
            ("perception error (translation / orientation)",
             f"{f(s['perception_error_rate']['translation_pct'], ' %')} / "
             f"{f(s['perception_error_rate']['orientation_pct'], ' %')}"),
            ("navigation error (translation / orientation)",
             f"{f(s['navigation_error_rate']['translation_pct'], ' %')} / "
             f"{f(s['navigation_error_rate']['orientation_pct'], ' %')}"),
            ("jobs with a contact", s["contacts"]),
            ("stops: the operator's / others", f"{s['operator_stops']} / {s['other_stops']}"),
            ("job time, simulated (median / max)", f"{f(s['job_sim_s'].get('median'), ' s')} / "
                                                   f"{f(s['job_sim_s'].get('max'), ' s')}"),
            ("job time, wall (median / max)", f"{f(s['job_wall_s'].get('median'), ' s')} / "
                                              f"{f(s['job_wall_s'].get('max'), ' s')}")]
    return "\n".join(["| Table 4 per job | |", "|---|---|", *[f"| {k} | {v} |" for k, v in rows]])
