"""``manway bench planners``: the learned policy against RRTConnect and PRM* through the man-way.

Targets are drawn from the documented region (:func:`planning.passage.sample_targets`)
with ``--seed`` (training draws from its own generator, seed 1). A method succeeds on a
target when its path passes :func:`planning.trajectory.verify` (every densely
interpolated point collision-free with the 10 mm margin, limits held) and ends with the
TCP within 10 mm of the target. ``collisions`` counts the targets whose path collided (the
policy's rollout or the verification). Planning time is the time that produced the path
(policy rollout + final approach, or OMPL solve + simplify); verification is timed apart.
The OMPL planners run on the first ``--ompl-targets`` targets (default min(N, 10)),
because each failure costs its whole budget. Figures go to ``--out DIR`` when given.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

BUDGETS_S = (1.0, 5.0)
PLAN_MARGIN_M = 0.015  # the RL environment's margin; verification uses 10 mm



def _failed(planning_ms: float, collided: bool = False) -> dict:
    """The row of a target a method did not solve."""
    return dict(success=False, collided=collided, planning_ms=planning_ms, length=None, clearance=None,
                verify_ms=None)

def _summary(rows: list[dict]) -> dict:
    ok = [r for r in rows if r["success"]]
    times = [r["planning_ms"] for r in rows]
    return {"targets": len(rows), "success_rate": len(ok) / max(1, len(rows)),
            "collisions": int(sum(r["collided"] for r in rows)),
            "planning_ms": {"median": float(np.median(times)) if times else None,
                            "max": float(np.max(times)) if times else None},
            "path_length_rad": {"median": float(np.median([r["length"] for r in ok])) if ok else None},
            "min_clearance_m": float(min(r["clearance"] for r in ok)) if ok else None,
            "verify_ms": {"median": float(np.median([r["verify_ms"] for r in rows if r["verify_ms"] is not None]))
                          if any(r["verify_ms"] is not None for r in rows) else None}}


def _verify(path, scene, ckv, target) -> tuple[bool, bool, float | None, float | None, float]:
    """(success, collided, length, clearance, verify_ms)."""
    from planning.trajectory import verify
    from twin.errors import VerificationError

    t0 = time.perf_counter()
    try:
        tr = verify(path, ckv)
    except VerificationError as e:
        return False, "collides" in str(e), None, None, 1e3 * (time.perf_counter() - t0)
    ms = 1e3 * (time.perf_counter() - t0)
    end = np.linalg.norm(scene.tcp_c(tr.qs[-1])[0] - target)
    return bool(end < 0.010), False, tr.path_length_rad, tr.min_clearance_m, ms


def bench_planners(args) -> dict:
    from planning import figures
    from planning import passage as ps
    from planning.ompl_planners import plan
    from planning.ppo_planner import PolicyPlanner
    from planning.train_policy import POLICY_DIR, load_policy, training_logs
    from twin.errors import PlanningError, StateError

    n = int(getattr(args, "targets", None) or 100)
    seed = int(getattr(args, "seed", 0) or 0)
    n_ompl = getattr(args, "ompl_targets", None)
    n_ompl = min(n, 10) if n_ompl is None else int(n_ompl)
    scene = ps.PassageScene.nominal()
    ckp, ckv = scene.checker(PLAN_MARGIN_M), scene.checker(0.010)
    targets = ps.sample_targets(np.random.default_rng(seed + 1000), n)
    methods: dict[str, dict] = {}
    tcp_paths: dict[str, list[np.ndarray]] = {}
    extra: dict[str, dict] = {}
    for name in ("ppo_waypoint", "ppo_waypoint_clone", "ppo_no_waypoint", "ppo_waypoint_paper"):
        if not (POLICY_DIR / f"{name}.pt").exists():
            print(f"{name}: no committed policy, skipped", file=sys.stderr)
            continue
        try:  # ppo_waypoint_clone: the demonstrations cloned, before PPO (what PPO started from)
            policy, cfg = load_policy(name)
        except StateError as e:  # e.g. trained against an older collision model: refused
            print(f"{name}: not benchmarked: {e}", file=sys.stderr)
            extra[name] = {"refused": str(e)}
            continue
        planner = PolicyPlanner(policy, cfg)
        alone_planner = PolicyPlanner(policy, cfg, final_approach=False)
        rows, dists, passed, alone, used = [], [], [], [], []
        drawn = name in ("ppo_waypoint", "ppo_no_waypoint")  # the others are benchmarked, not drawn
        if drawn:
            tcp_paths[name] = []
        for i, p in enumerate(targets):
            try:
                res = planner.plan(p)
            except PlanningError:
                rows.append(_failed(np.nan))
                continue
            solo = alone_planner.plan(p)  # the policy alone, all its frames, no final approach
            dists.append(solo.policy_distance_m)
            passed.append(solo.passed_waypoint)
            alone.append(solo.policy_distance_m < 0.010 and not solo.collided)
            used.append(res.approach)
            if i < 5 and drawn:
                tcp_paths[name].append(res.tcp_c)
            if res.collided:
                rows.append(_failed(1e3 * res.planning_s, collided=True))
                continue
            ok, col, length, clear, vms = _verify(res.path, scene, ckv, p)
            rows.append(dict(success=ok, collided=col, planning_ms=1e3 * res.planning_s, length=length,
                             clearance=clear, verify_ms=vms))
        methods[name] = _summary(rows)
        extra[name] = {"policy_alone_within_10mm": float(np.mean(alone)) if alone else 0.0,
                       "policy_alone_waypoint_passed": float(np.mean(passed)) if passed else 0.0,
                       "policy_alone_closest_approach_m": {
                           "median": float(np.median(dists)) if dists else None,
                           "max": float(np.max(dists)) if dists else None},
                       "final_approach_used": float(np.mean(used)) if used else 0.0}
        print(f"{name}: {methods[name]['success_rate']:.2f} success, {extra[name]}", file=sys.stderr)
    goals = []
    for p in targets[:n_ompl]:
        try:
            goals.append(ps.goal_configuration(scene, ckp, p))
        except PlanningError:
            goals.append(None)
    runs = [(pl, b, None, f"{pl}_{b:.0f}s") for pl in ("rrtconnect", "prmstar") for b in BUDGETS_S]
    runs.append(("rrtconnect", 5.0, 0.5, "rrtconnect_range0.5_5s"))  # tuned: shorter extensions
    for planner, budget, range_rad, key in runs:
        rows = []
        for i, (p, g) in enumerate(zip(targets[:n_ompl], goals, strict=True)):
            if g is None:
                rows.append(_failed(1e3 * budget))
                continue
            r = plan(planner, ckp, ps.HOME_Q, g, budget, seed=seed + i, resolution_rad=0.02,
                     range_rad=range_rad)
            if not r.exact:
                rows.append(_failed(1e3 * r.planning_s))
                continue
            ok, col, length, clear, vms = _verify(r.path, scene, ckv, p)
            rows.append(dict(success=ok, collided=col, planning_ms=1e3 * r.planning_s, length=length,
                             clearance=clear, verify_ms=vms))
        methods[key] = _summary(rows)
        print(f"{key}: {methods[key]['success_rate']:.2f} success on {n_ompl}", file=sys.stderr)
    out = getattr(args, "out", None)
    if out is not None:  # the figures, only where asked (never into the package)
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        if tcp_paths:
            figures.trajectories(tcp_paths, targets[:5], out / "passage_trajectories.png")
        figures.reward_curves(training_logs(), out / "passage_reward_curves.png")
        figures.success_bars({k: v["success_rate"] for k, v in methods.items()}, out / "passage_success.png",
                             {k: v["targets"] for k, v in methods.items()})
    return {"targets": n, "seed": seed, "methods": methods, "policy_details": extra,
            "machine": "2-core shared CPU box"}
