"""The paper's Table 4 quantities: error rates (Eqs. 23-24) and success shares.

Used by the console for each run (in the PERCEIVE and NAVIGATE results, and over the
run history) and by the campaign for its trials, so both report the same figures.
"""

from __future__ import annotations

import statistics

import numpy as np

from manway.server.task.models import ErrorRates
from manway.twin.transforms import wrap_angle

MIN_YAW_FOR_RATE_RAD = np.deg2rad(1.0)  # a yaw error rate needs a yaw to compare against


def error_rates(start, truth, estimate) -> tuple[float, float | None]:
    """The paper's error rates (Eqs. 23-24) [%]: |d* - d| / d for the distance from ``start``
    to ``truth`` (d) and to ``estimate`` (d*), and |psi* - psi| / |psi| for the yaw from start
    to each (None when |psi| < 1 deg). Planar poses (x [m], y [m], yaw [rad])."""
    s, t, e = (np.asarray(v, float) for v in (start, truth, estimate))
    d, d_star = np.hypot(*(t[:2] - s[:2])), np.hypot(*(e[:2] - s[:2]))
    psi, psi_star = float(wrap_angle(t[2] - s[2])), float(wrap_angle(e[2] - s[2]))
    yaw = abs(psi_star - psi) / abs(psi) * 100 if abs(psi) >= MIN_YAW_FOR_RATE_RAD else None
    return float(abs(d_star - d) / d * 100), yaw


def rate_record(start, truth, estimate) -> ErrorRates:
    """The error rates [%] of :func:`error_rates` as a record (orientation None, see there)."""
    t, y = error_rates(start, truth, estimate)
    return ErrorRates(translation_pct=round(t, 4), orientation_pct=None if y is None else round(y, 4))


OPERATOR_STOP = "OPERATOR"  # a run stopped by the operator (refused at a hold, aborted)


def outcome(last_state: str | None, reason: str | None) -> str | None:
    """A run's outcome for Table 4: its last state, or ``OPERATOR`` when the operator
    stopped it (a refusal at a hold, an abort: not a failure of the task, counted apart)."""
    if last_state == "STOPPED" and str(reason or "").startswith("stopped by the operator"):
        return OPERATOR_STOP
    return last_state


def history(results: list[tuple[int, str, dict]], outcomes: dict[int, str]) -> dict:
    """Table 4 over the run history: ``results`` are (run_id, phase, result payload) rows of
    the run log, ``outcomes`` each run's :func:`outcome`. Mean error rates [%] over the runs
    that have them (None if none), the trajectory and task successes as [k, n] (runs the
    operator stopped left out of the task's), and ``operator_stopped``, their number."""
    def mean_of(phase: str, key: str) -> float | None:
        v = [p["error_rate_pct"][key] for _, ph, p in results
             if ph == phase and p.get("ok") and (p.get("error_rate_pct") or {}).get(key) is not None]
        return round(statistics.fmean(v), 4) if v else None

    inserts = {rid: p.get("ok", False) for rid, ph, p in results if ph == "INSERT"}
    # a crash is a try; STOPPED here is the outcome of a run stopped otherwise than by the operator
    ended = [s for s in outcomes.values() if s in ("DONE", "FAULT", "ESTOP", "STOPPED", "INTERRUPTED")]
    return {"perception_translation_pct": mean_of("PERCEIVE", "translation_pct"),
            "perception_orientation_pct": mean_of("PERCEIVE", "orientation_pct"),
            "navigation_translation_pct": mean_of("NAVIGATE", "translation_pct"),
            "navigation_orientation_pct": mean_of("NAVIGATE", "orientation_pct"),
            "trajectory_success": [sum(inserts.values()), len(inserts)],
            "task_success": [ended.count("DONE"), len(ended)],
            "operator_stopped": sum(1 for s in outcomes.values() if s == OPERATOR_STOP)}
