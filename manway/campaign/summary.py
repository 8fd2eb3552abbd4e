"""A campaign's summary: Table 4's rows beside the paper's, intervals, failures and times."""

from __future__ import annotations

import math

import numpy as np

from manway.server.task.models import PHASES

PAPER = {"perception_translation_pct": 4.66, "perception_orientation_pct": 2.16,
         "navigation_translation_pct": 0.95, "navigation_orientation_pct": 4.49,
         "trajectory_success_pct": 100.0, "task_success_pct": 92.0}


def wilson_ci95(k: int, n: int) -> list[float]:
    """95 % Wilson score interval of a success rate k / n, in percent."""
    if n == 0:
        return [0.0, 100.0]
    z = 1.959963984540054
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return [round(100 * max(0.0, mid - half), 2), round(100 * min(1.0, mid + half), 2)]



def _stats(values) -> dict:
    v = [x for x in values if x is not None]
    if not v:
        return {"mean": None, "median": None, "max": None, "n": 0}
    return {"mean": round(float(np.mean(v)), 5), "median": round(float(np.median(v)), 5),
            "max": round(float(np.max(v)), 5), "n": len(v)}


def summarise(records: list[dict]) -> dict:
    """The campaign's JSON: Table 4's rows, absolute errors, failures, times, intervals."""
    n = len(records)
    per = [r["perception"] for r in records if "perception" in r]
    nav = [r["navigation"] for r in records if "navigation" in r]
    traj_k = sum(bool(r.get("trajectory_success")) for r in records)
    before_insert = ("PERCEIVE", "PLAN_BASE", "NAVIGATE", "PICK")
    reached_insert = sum(1 for r in records if r.get("failed_phase") not in before_insert)
    task_k = sum(bool(r.get("task_success")) for r in records)
    failures: dict[str, int] = {p: 0 for p in PHASES}
    for r in records:
        if r.get("failed_phase"):
            failures[r["failed_phase"]] += 1
    failures["harness"] = sum(1 for r in records if r.get("outcome") == "ERROR")
    done = [r for r in records if r.get("outcome") == "DONE"]

    def mean(rows, key):
        v = [x[key] for x in rows if x.get(key) is not None]
        return round(float(np.mean(v)), 4) if v else None

    return {
        "trials": n,
        "perception_error_rate": {"translation_pct": mean(per, "translation_pct"),
                                  "orientation_pct": mean(per, "orientation_pct")},
        "navigation_error_rate": {"translation_pct": mean(nav, "translation_pct"),
                                  "orientation_pct": mean(nav, "orientation_pct")},
        "trajectory_success_pct": round(100 * traj_k / max(reached_insert, 1), 2),
        "task_success_pct": round(100 * task_k / max(n, 1), 2),
        "task_success_ci95": wilson_ci95(task_k, n),
        "trajectory_success_ci95": wilson_ci95(traj_k, reached_insert),
        "sim_task_s": {k: v for k, v in _stats([r["sim_task_s"] for r in done]).items() if k in ("median", "max")},
        "wall_s_per_trial": {k: v for k, v in _stats([r["wall_s"] for r in records]).items()
                             if k in ("median", "max")},
        "phase_failures": failures,
        "absolute_errors": {
            "perception_translation_m": _stats([p["translation_m"] for p in per]),
            "perception_yaw_deg": _stats([p["yaw_deg"] for p in per]),
            "navigation_translation_m": _stats([x["translation_m"] for x in nav]),
            "navigation_yaw_deg": _stats([x["yaw_deg"] for x in nav]),
            "placement_vs_true_b_opt_m": _stats([x["placement_vs_true_b_opt_m"] for x in nav]),
            "attach_error_m": _stats([r.get("attach_error_m") for r in done]),
        },
        "method_used": {"counts": {m: sum(1 for r in records if r.get("method_used") == m)
                                   for m in ("policy", "final_approach", "rrtconnect")},
                        "per_trial": {str(r["seed"]): r.get("method_used") for r in records}},
        "collisions": sum(1 for r in records if r.get("contact_ticks")),
        "fault_outcomes": {k: sum(1 for r in records if r.get("fault_outcome") == k)
                           for k in ("success", "recovered", "safe_stop", "unsafe")},
        "unnoticed_drops": sum(1 for r in records if r.get("dam_state") == "loose"
                               and "drop" not in str(r.get("reason")) and r.get("outcome") != "ESTOP"),
        "faster_than_real_time": sum(1 for r in records if r.get("wall_s") and r.get("sim_task_s")
                                     and r["wall_s"] < r["sim_task_s"]),
        "paper": PAPER,
    }
