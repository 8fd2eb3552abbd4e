"""``manway bench planners``: the learned passage policies against fair OMPL set-ups.

Targets are drawn from the documented region (:func:`planning.passage.sample_targets`)
with ``--seed`` + 1000 (training and validation draw from streams of their own). Every
method's path goes through the same :func:`planning.trajectory.verify` (every densely
interpolated point, 5 mrad apart, collision-free with the 10 mm margin, limits and
velocities held); a method succeeds on a target when its verified path ends within 10 mm
and 3 deg of the target pose.

- **Learned methods** run as INSERT runs them (:func:`planning.passage_motion.plan_passage_motion`):
  the policy alone, then the final approach, then the windowed RRTConnect (5 s) as
  verified fallbacks; ``method_used`` counts which one carried the dam, and
  ``policy_alone_success_rate`` is the share the policy's own frames reached (within 10 mm
  / 3 deg, no collision at its 15 mm training margin, verified). ``collisions``: targets on
  which the policy's own rollout collided at 15 mm. ``planning_ms``: the time that produced
  the path used (the rollout plus any fallbacks tried); ``policy_ms`` / ``policy_cpu_ms``:
  the rollout alone, wall and CPU time.
- **OMPL** (:mod:`planning.ompl_planners`), on the first ``--ompl-targets`` targets (default
  min(N, 20)), start home, goal the attach pose's IK, validity the twin's checker at 15 mm,
  OMPL re-seeded per run (``--seed`` + target index), simplified path verified and the
  raw path when the simplified one fails. Two set-ups: *window* (the per-target joint
  window ``[min(home, goal) - pi/2, max(home, goal) + pi/2]`` within the limits, range
  0.1 rad, edges checked every 0.01 rad) and *default* (the paper-like one: the whole
  joint box, OMPL's own range, edges every 0.01 rad). ``collisions``: exact paths that
  failed verification by a collision (simplified and raw). Budgets are CPU time of the
  planning process (``time.process_time``: on this shared 2-core machine the wall clock
  gives a planner a share of its budget that depends on what else runs; PRM and PRM* run on
  the wall clock, :data:`planning.ompl_planners.WALL_CLOCK_ONLY`); ``planning_ms``
  is the wall time of solve plus simplification, ``cpu_ms`` its CPU time, and
  ``collision_queries`` the validity checks it made.

``--out DIR`` writes the figures there (nothing is written without it):
``passage_success_time.png`` (success against planning time, the paper's Fig. 13
extended, on CPU time), ``passage_success.png`` (bars), ``passage_trajectories.png`` (TCP paths) and
``passage_reward_curves.png`` (the PPO runs' training curves, from their logs).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

LEARNED = ("passage_dagger", "ppo_waypoint", "ppo_waypoint_clone", "ppo_no_waypoint", "ppo_waypoint_paper")
WINDOW = dict(bounds="window", range_rad=0.1, resolution_rad=0.01)
DEFAULT = dict(bounds="limits", range_rad=None, resolution_rad=0.01)
# (row, planner, budget [s], set-up): the fair rows, then the paper-like defaults
OMPL_RUNS = (
    *[(f"rrtconnect_window_{b:.0f}s", "rrtconnect", b, WINDOW) for b in (1.0, 5.0)],
    *[(f"lbkpiece1_window_{b:.0f}s", "lbkpiece1", b, WINDOW) for b in (1.0, 5.0, 30.0)],
    *[(f"aorrtc_window_{b:.0f}s", "aorrtc", b, WINDOW) for b in (1.0, 5.0)],
    *[(f"{p}_{b:.0f}s", p, b, DEFAULT) for p in ("rrtconnect", "prmstar") for b in (1.0, 5.0)],
)
PLAN_MARGIN_M = 0.015  # the RL environment's margin; verification uses 10 mm


def _summary(rows: list[dict]) -> dict:
    ok = [r for r in rows if r["success"]]
    times = [r["planning_ms"] for r in rows if r["planning_ms"] is not None]
    ver = [r["verify_ms"] for r in rows if r.get("verify_ms") is not None]

    def med(xs):
        return float(np.median(xs)) if xs else None

    return {"targets": len(rows), "success_rate": len(ok) / max(1, len(rows)),
            "collisions": int(sum(r["collided"] for r in rows)),
            "planning_ms": {"median": med(times), "max": float(np.max(times)) if times else None},
            "path_length_rad": {"median": med([r["length"] for r in ok])},
            "min_clearance_m": float(min(r["clearance"] for r in ok)) if ok else None,
            "clearance_m": {"median": med([r["clearance"] for r in ok])},
            "verify_ms": {"median": med(ver)}}


def _end_ok(scene, traj, target) -> bool:
    from manway.planning import passage as ps
    from manway.planning.env import tool_angle_rad

    pts, rot = scene.points_and_tool_c(traj.qs[-1:])
    return bool(np.linalg.norm(pts[0, 2] - target) < ps.SUCCESS_RADIUS_M
                and np.degrees(tool_angle_rad(rot)[0]) < ps.SUCCESS_ANGLE_DEG)


def _learned(name, targets, scene, ckv, seed, log) -> tuple[dict, dict, list] | None:
    from manway.planning.passage_motion import METHODS, plan_passage_motion
    from manway.planning.ppo_planner import PolicyPlanner
    from manway.planning.train_policy import POLICY_DIR, load_policy
    from manway.twin.errors import PlanningError, StateError

    if not (POLICY_DIR / f"{name}.pt").exists():
        log(f"{name}: no committed policy, skipped")
        return None
    try:
        policy, cfg = load_policy(name)
    except StateError as e:
        log(f"{name}: not benchmarked: {e}")
        return {"refused": str(e)}, {}, []
    planner = PolicyPlanner(policy, cfg)
    rows, used, dists, angles, passed, policy_ms, policy_cpu_ms, tcp = [], [], [], [], [], [], [], []
    for i, p in enumerate(targets):
        t0 = time.perf_counter()
        try:
            mo = plan_passage_motion(planner, ckv, p, seed=seed + i)
        except PlanningError:
            mo = None
        total_s = time.perf_counter() - t0
        ro = mo.rollout if mo is not None else planner.rollout(p)
        dists.append(float(ro.dists.min()))
        j = int(np.argmin(ro.dists))
        angles.append(float(ro.angles[j]))
        passed.append(ro.passed)
        policy_ms.append(1e3 * ro.policy_s)
        policy_cpu_ms.append(1e3 * ro.policy_cpu_s)
        if i < 5:
            tcp.append(ro.tcp)
        if mo is None:
            used.append("none")
            rows.append(dict(success=False, collided=ro.collided, planning_ms=1e3 * total_s,
                             length=None, clearance=None, verify_ms=None, alone=False))
            continue
        used.append(mo.method_used)
        tr = mo.trajectory
        ok = _end_ok(scene, tr, p)
        rows.append(dict(success=ok, collided=ro.collided, planning_ms=1e3 * mo.planning_s,
                         length=tr.path_length_rad, clearance=tr.min_clearance_m,
                         verify_ms=1e3 * (total_s - mo.planning_s), alone=ok and mo.method_used == "policy"))
    s = _summary(rows)
    s["policy_alone_success_rate"] = float(np.mean([r["alone"] for r in rows]))
    s["method_used"] = {m: used.count(m) for m in (*METHODS, "none")}
    s["policy_ms"] = {"median": float(np.median(policy_ms)), "max": float(np.max(policy_ms))}
    s["policy_cpu_ms"] = {"median": float(np.median(policy_cpu_ms)), "max": float(np.max(policy_cpu_ms))}
    alone_ms = [t for t, r in zip(policy_cpu_ms, rows, strict=True) if r["alone"]]
    detail = {"policy_alone_within_10mm": float(np.mean(np.array(dists) < 0.010)),
              "policy_alone_waypoint_passed": float(np.mean(passed)),
              "policy_alone_closest_approach_m": {"median": float(np.median(dists)), "max": float(np.max(dists))},
              "policy_alone_angle_at_closest_deg": {"median": float(np.median(angles)),
                                                   "max": float(np.max(angles))},
              "policy_alone_cpu_ms": alone_ms}
    log(f"{name}: success {s['success_rate']:.2f}, policy alone {s['policy_alone_success_rate']:.2f}, "
        f"method_used {s['method_used']}, policy {s['policy_ms']['median']:.1f} ms median")
    return s, detail, tcp


def _ompl_row(planner, budget, setup, targets, goals, scene, ckp, ckv, seed) -> tuple[dict, list[float]]:
    from manway.planning.ompl_planners import plan, verify_plan
    from manway.twin.errors import VerificationError

    rows, solved_s, raw_used, cpu_ms, checks = [], [], 0, [], []
    for i, (p, g) in enumerate(zip(targets, goals, strict=True)):
        if g is None:
            rows.append(dict(success=False, collided=False, planning_ms=1e3 * budget, length=None, clearance=None))
            continue
        r = plan(planner, ckp, _home(), g, budget, seed=seed + i, clock="cpu", **setup)
        cpu_ms.append(1e3 * r.cpu_s)
        checks.append(r.checks)
        if not r.exact:
            rows.append(dict(success=False, collided=False, planning_ms=1e3 * r.planning_s, length=None,
                             clearance=None))
            continue
        t0 = time.perf_counter()
        try:
            tr, which = verify_plan(r, ckv)
        except VerificationError as e:
            rows.append(dict(success=False, collided="collides" in str(e), planning_ms=1e3 * r.planning_s,
                             length=None, clearance=None, verify_ms=1e3 * (time.perf_counter() - t0)))
            continue
        raw_used += which == "raw" and r.path is not r.raw_path
        ok = _end_ok(scene, tr, p)
        rows.append(dict(success=ok, collided=False, planning_ms=1e3 * r.planning_s, length=tr.path_length_rad,
                         clearance=tr.min_clearance_m, verify_ms=1e3 * (time.perf_counter() - t0)))
        if ok:
            solved_s.append(r.cpu_s)
    s = _summary(rows)
    s["cpu_ms"] = {"median": float(np.median(cpu_ms)) if cpu_ms else None,
                   "max": float(np.max(cpu_ms)) if cpu_ms else None}
    s["collision_queries"] = {"median": float(np.median(checks)) if checks else None}
    from manway.planning.ompl_planners import WALL_CLOCK_ONLY

    s["setup"] = {"planner": planner, "budget_s": budget,
                  "budget_clock": "wall" if planner in WALL_CLOCK_ONLY else "cpu", "margin_m": PLAN_MARGIN_M,
                  "seeded_per_run": True,
                  "window_pad_rad": round(np.pi / 2, 4) if setup["bounds"] == "window" else None, **setup}
    s["raw_path_used"] = int(raw_used)
    return s, solved_s


def _home():
    from manway.planning import passage as ps

    return ps.HOME_Q


def bench_planners(args) -> dict:
    from manway.planning import figures
    from manway.planning import passage as ps
    from manway.twin.errors import PlanningError

    def log(m):
        print(m, file=sys.stderr, flush=True)

    load0 = os.getloadavg()[0]
    n = int(getattr(args, "targets", None) or 100)
    seed = int(getattr(args, "seed", 0) or 0)
    n_ompl = getattr(args, "ompl_targets", None)
    n_ompl = min(n, 20) if n_ompl is None else int(n_ompl)
    out = getattr(args, "out", None)
    scene = ps.PassageScene.nominal()
    ckp, ckv = scene.checker(PLAN_MARGIN_M), scene.checker(0.010)
    targets = ps.sample_targets(np.random.default_rng(seed + 1000), n)
    methods: dict[str, dict] = {}
    extra: dict[str, dict] = {}
    tcp_paths: dict[str, list[np.ndarray]] = {}
    curves: dict[str, dict] = {}
    for name in LEARNED:
        res = _learned(name, targets, scene, ckv, seed, log)
        if res is None:
            continue
        s, detail, tcp = res
        if "refused" in s:
            extra[name] = s
            continue
        methods[name], extra[name] = s, detail
        if name in ("passage_dagger", "ppo_waypoint", "ppo_no_waypoint"):
            tcp_paths[name] = tcp
        if name in ("passage_dagger", "ppo_waypoint"):
            curves[f"{name} (policy alone)"] = {"times_s": [t / 1e3 for t in detail["policy_alone_cpu_ms"]],
                                                "targets": n, "ls": "-"}
    q_seed = np.vstack([ps.goal_configuration(scene, scene.checker(0.0), ps.TARGET_SITE_C), ps.GOAL_SEED_Q])
    goals = []
    for p in targets[:n_ompl]:
        try:
            goals.append(ps.goal_configuration(scene, ckp, p, seeds=q_seed))
        except PlanningError:
            goals.append(None)
    for key, planner, budget, setup in OMPL_RUNS if n_ompl > 0 else ():
        s, solved = _ompl_row(planner, budget, setup, targets[:n_ompl], goals, scene, ckp, ckv, seed)
        methods[key] = s
        log(f"{key}: {s['success_rate']:.2f} success on {n_ompl}, planning median "
            f"{s['planning_ms']['median']:.0f} ms, raw paths used {s['raw_path_used']}")
        label = f"{planner} ({setup['bounds']})"
        cv = curves.setdefault(label, {"times_s": [], "targets": n_ompl, "budgets": {},
                                       "ls": "-" if setup["bounds"] == "window" else "--", "_budget": 0.0})
        cv["budgets"][budget] = s["success_rate"]
        if budget > cv["_budget"]:  # the step curve from the longest budget
            cv["times_s"], cv["_budget"] = solved, budget
    if out:
        out_dir = Path(out)
        figures.success_vs_time({k: {kk: vv for kk, vv in v.items() if kk != "_budget"} for k, v in curves.items()},
                                out_dir / "passage_success_time.png")
        if tcp_paths:
            figures.trajectories(tcp_paths, targets[:5], out_dir / "passage_trajectories.png")
        figures.success_bars({k: v["success_rate"] for k, v in methods.items()}, out_dir / "passage_success.png",
                             {k: v["targets"] for k, v in methods.items()})
        from manway.planning.train_policy import training_logs

        runs = ("ppo_waypoint_paper", "ppo_no_waypoint", "ppo_waypoint")
        logs = {k: v for k, v in training_logs().items() if k in runs}
        figures.reward_curves(logs, out_dir / "passage_reward_curves.png")
        log(f"figures in {out_dir}")
    return {"targets": n, "seed": seed, "ompl_targets": n_ompl, "methods": methods, "policy_details": extra,
            "machine": "2-core shared CPU box", "load_1min": [round(load0, 2), round(os.getloadavg()[0], 2)]}
