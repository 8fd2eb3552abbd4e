"""The passage as INSERT and the bench run it: the learned policy alone, verified fallbacks.

:func:`plan_passage_motion` tries, in order, and returns the first path that passes
:func:`planning.trajectory.verify` (every densely interpolated point clear by the
checker's margin, limits and velocities held), naming it in ``method_used``:

1. ``"policy"``: the policy's own frames, when it alone ended within 10 mm / 3 deg of the
   target without a collision (:meth:`planning.ppo_planner.PolicyPlanner.policy_path`);
2. ``"final_approach"``: the policy's path to 0.10 m of the target, then the IK line
   (:meth:`~planning.ppo_planner.PolicyPlanner.approach_path`);
3. ``"rrtconnect"``: the fair windowed RRTConnect of :mod:`planning.ompl_planners` (15 mm
   planning margin) from the start to the attach pose's IK, its search bounded by
   :data:`FALLBACK_MAX_CHECKS` validity queries and its path simplified to the end (a seed
   gives the same path on a busy host as on an idle one), or by ``fallback_budget_s`` of
   wall time where a caller asks for one.

Nothing moves unless one of them verifies; when none does, PlanningError names why each
failed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from manway.planning import passage as ps
from manway.planning.ompl_planners import plan as ompl_plan
from manway.planning.ompl_planners import verify_plan
from manway.planning.ppo_planner import PolicyPlanner, Rollout
from manway.planning.trajectory import VerifiedTrajectory, verify
from manway.twin.collision import CollisionChecker
from manway.twin.errors import PlanningError, VerificationError

METHODS = ("policy", "final_approach", "rrtconnect")
FALLBACK_BUDGET_S = 5.0  # a caller's wall-time budget for RRTConnect (the default bounds it by queries)
# RRTConnect's search bounded by its validity queries, not by wall time: the passage to the
# second seat of testbed_two (outside the policy's region) is RRTConnect's alone, and a 5 s
# wall budget, in a console beside the sim loop on a loaded 2-core host, passed in 4.4-5.6 s
# and sometimes ran out ('no exact path in 5 s', issue #26); a passing search made 28,324
# queries (2.3 s of CPU). About four times that: a search that finds its path stops there.
FALLBACK_MAX_CHECKS = 120_000
PLAN_MARGIN_M = 0.015  # the planner's validity margin (the policy's training margin)
# INSERT's planned end must sit within half the seating tolerance (twin.constants.ATTACH_TOL_M,
# 3 mm / 1 deg): the other half is left to the base's localisation (~1 mm at the seat), the
# perceived compartment (~1 mm) and the arm's tracking. The policy settles within ~1-3 mm
# of its target, so a frame further off is finished by the final approach (on the IK).
PLAN_TOL_M, PLAN_TOL_DEG = 0.0015, 0.5


@dataclass(frozen=True)
class PassageMotion:
    """The verified passage, the method that produced it, the policy's rollout, the time
    spent planning [s] (every try, verification excluded), each try's outcome (its
    ``planning_s`` and, where a path was verified, ``verify_s``) and ``verify_s``: the time
    [s] of the verification of the path returned (:func:`planning.trajectory.verify`, the
    dense check at the checker's margin; for RRTConnect :func:`verify_plan`, the raw path's
    too where the simplified one fails), not that of the tries rejected before it."""

    trajectory: VerifiedTrajectory
    method_used: str
    rollout: Rollout
    planning_s: float
    tries: tuple[dict, ...]
    verify_s: float = 0.0


def plan_passage_motion(planner: PolicyPlanner, checker: CollisionChecker, target_c: np.ndarray,
                        q_start: np.ndarray | None = None, speed: float = 1.0,
                        fallback_budget_s: float | None = None, seed: int = 0,
                        accept_m: float = ps.SUCCESS_RADIUS_M, accept_deg: float = ps.SUCCESS_ANGLE_DEG,
                        goal_seeds: np.ndarray | None = None) -> PassageMotion:
    """See the module docstring. ``checker`` verifies (at its own margin) and, for the
    RRTConnect fallback, plans at :data:`PLAN_MARGIN_M`; ``q_start`` (6,) [rad] replaces
    the path's first point (the arm's pose, within the caller's tolerance of home);
    ``accept_m`` / ``accept_deg``: how near the target the policy's own last frame must be
    for its path to be taken as it is (default the task's 10 mm / 3 deg; INSERT asks for
    :data:`PLAN_TOL_M` / :data:`PLAN_TOL_DEG`, else the final approach ends on the target's
    IK). Where the base stands is the planner's (:meth:`PolicyPlanner.set_base`): the
    fallbacks' goal IK is taken there too, from ``goal_seeds`` (K, 6) [rad] in turn (None:
    :data:`planning.passage.GOAL_SEED_Q` alone). ``fallback_budget_s`` None: RRTConnect's
    search is bounded by :data:`FALLBACK_MAX_CHECKS` validity queries (the same on any host);
    a number [s] bounds it by wall time instead."""
    target = np.asarray(target_c, float)
    tries: list[dict] = []
    planning_s = 0.0
    ro = planner.rollout(target)
    planning_s += ro.policy_s

    def attempt(method: str, path: np.ndarray | None, why_none: str, spent_s: float):
        if path is None:
            tries.append({"method": method, "ok": False, "reason": why_none, "planning_s": spent_s})
            return None
        path = path.copy()
        if q_start is not None:
            path[0] = q_start
        t0 = time.perf_counter()
        try:
            traj = verify(path, checker, speed=speed)
        except VerificationError as e:
            tries.append({"method": method, "ok": False, "reason": f"verification: {e}", "planning_s": spent_s,
                          "verify_s": time.perf_counter() - t0})
            return None
        tries.append({"method": method, "ok": True, "planning_s": spent_s, "verify_s": time.perf_counter() - t0})
        return traj

    own = planner.policy_path(ro, accept_m, accept_deg)
    traj = attempt("policy", None if own is None else own[0],
                   "the policy alone " + ("collided" if ro.collided else
                                          f"ended {ro.dists.min() * 1000:.1f} mm / {ro.angles.min():.2f} deg from "
                                          f"the target (it must within {accept_m * 1000:.1f} mm / {accept_deg:.1f} "
                                          "deg)"), ro.policy_s)
    if traj is not None:
        return PassageMotion(traj, "policy", ro, planning_s, tuple(tries), tries[-1]["verify_s"])
    t0 = time.perf_counter()
    try:
        fa = planner.approach_path(ro)
        why = "the policy never came within 0.10 m"
    except PlanningError as e:
        fa, why = None, str(e)
    spent = time.perf_counter() - t0
    planning_s += spent
    traj = attempt("final_approach", None if fa is None else fa[0], why, spent)
    if traj is not None:
        return PassageMotion(traj, "final_approach", ro, planning_s, tuple(tries), tries[-1]["verify_s"])
    t0 = time.perf_counter()
    saved = checker.margin_m
    checker.set_margin(PLAN_MARGIN_M)
    try:
        q0 = ps.HOME_Q if q_start is None else np.asarray(q_start, float)
        goal = ps.goal_configuration(planner.scene, checker, target, goal_seeds)
        if fallback_budget_s is None:
            res = ompl_plan("rrtconnect", checker, q0, goal, None, seed=seed, max_checks=FALLBACK_MAX_CHECKS,
                            simplify="max")
        else:
            res = ompl_plan("rrtconnect", checker, q0, goal, fallback_budget_s, seed=seed)
    except PlanningError as e:
        res, why = None, str(e)
    finally:
        checker.set_margin(saved)
    spent = time.perf_counter() - t0
    planning_s += spent
    verified_s = {}
    if res is not None and res.exact:
        t0 = time.perf_counter()
        try:
            traj, _ = verify_plan(res, checker, speed=speed)
            v = time.perf_counter() - t0
            tries.append({"method": "rrtconnect", "ok": True, "planning_s": spent, "verify_s": v})
            return PassageMotion(traj, "rrtconnect", ro, planning_s, tuple(tries), v)
        except VerificationError as e:
            why = f"verification: {e}"
            verified_s = {"verify_s": time.perf_counter() - t0}
    elif res is not None:
        bound = (f"{FALLBACK_MAX_CHECKS} validity queries" if fallback_budget_s is None
                 else f"{fallback_budget_s:.0f} s")
        why = f"no exact path in {bound} ({res.status})"
    tries.append({"method": "rrtconnect", "ok": False, "reason": why, "planning_s": spent, **verified_s})
    raise PlanningError("no verified passage: " + "; ".join(f"{t['method']}: {t['reason']}" for t in tries))
