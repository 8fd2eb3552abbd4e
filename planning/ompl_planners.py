"""Sampling-based baselines (OMPL 2.x bindings) in joint space, set up fairly.

Same problem as the learned policy: validity = the twin's :class:`CollisionChecker` (dam
held, self-collision included) with the planner's margin, start = home, goal = the IK
configuration of the attach pose. Only *exact* solutions count; an approximate one is a
failure. What a run depends on, and how it is fixed here:

- **Bounds** (``bounds="window"``, the default): per joint the *window*
  :func:`joint_window`, ``[min(q_start, q_goal) - pad, max(q_start, q_goal) + pad]`` with
  ``pad`` = :data:`WINDOW_PAD_RAD` (pi / 2), clipped to the M1013 limits. It is computed
  per query from its start and goal alone (nothing hand-picked per target), and keeps a
  quarter turn of room beyond the straight line in every joint. ``bounds="limits"``: the
  whole joint box (+-360 deg on five joints, joint 3 +-160 deg), the paper-like default,
  360-400 times the volume of a window.
- **Range** ``range_rad``: the longest tree extension; :data:`FAIR_RANGE_RAD` (0.1 rad) by
  default, None keeps OMPL's own (20 % of the space's extent: 5.7 rad in the full box).
- **Edge resolution** ``resolution_rad`` [rad]: edges are checked at points at most this
  far apart (OMPL's longest valid segment, in the joint-space Euclidean distance).
- **Seed**: OMPL's generator is re-seeded before every run (``seed`` + 1), so a run is
  repeatable for its seed wherever it finishes before its budget.
- **Simplification**: the exact path is shortcut by OMPL's simplifier within what is left
  of the budget (at most 0.5 s); :class:`PlanResult` keeps the raw path too, so that a
  caller can verify the raw one when the simplified one fails (:func:`plan_verified`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from manway.twin import constants as c
from manway.twin.collision import CollisionChecker
from manway.twin.errors import InvalidInputError, UnknownNameError, VerificationError, check_finite

PLANNERS = ("rrtconnect", "prmstar", "lbkpiece1", "aorrtc", "kpiece1", "rrt", "bitstar", "prm")
# PRM and PRM* grow their roadmap in a second thread that also evaluates the termination
# condition: a Python condition (the CPU clock) deadlocks there with these bindings (seen:
# the second query hung), so they always run on OMPL's own wall clock (two threads: on a
# busy machine about the CPU a one-thread planner gets from its CPU budget)
WALL_CLOCK_ONLY = ("prm", "prmstar")
_WITH_RANGE = {"rrtconnect", "lbkpiece1", "aorrtc", "kpiece1", "rrt"}
WINDOW_PAD_RAD = float(np.pi / 2)
FAIR_RANGE_RAD = 0.1
FAIR_RESOLUTION_RAD = 0.01


@dataclass(frozen=True)
class PlanResult:
    """Outcome of one query: ``path`` (K, 6) [rad] (simplified when asked) and
    ``raw_path`` (the planner's own) when an exact solution was found."""

    planner: str
    exact: bool
    path: np.ndarray | None
    planning_s: float
    status: str
    raw_path: np.ndarray | None = None
    checks: int = 0  # validity (collision) queries made, simplification included
    cpu_s: float = 0.0  # CPU time of the search and simplification [s]


def joint_window(q_start: np.ndarray, q_goal: np.ndarray, pad_rad: float = WINDOW_PAD_RAD,
                 limits_rad: np.ndarray = c.JOINT_LIMITS_RAD) -> np.ndarray:
    """``(6, 2)`` per-joint bounds [rad]: ``[min(start, goal) - pad, max(start, goal) + pad]``
    clipped to ``limits_rad`` (6, 2). Raises InvalidInputError for a start or goal outside
    the limits or a negative pad."""
    qs = check_finite("q_start", q_start, (6,))
    qg = check_finite("q_goal", q_goal, (6,))
    lim = check_finite("limits_rad", limits_rad, (6, 2))
    if not (np.isfinite(pad_rad) and pad_rad >= 0):
        raise InvalidInputError(f"pad_rad must be >= 0 rad, got {pad_rad}")
    for name, q in (("q_start", qs), ("q_goal", qg)):
        bad = np.flatnonzero((q < lim[:, 0]) | (q > lim[:, 1]))
        if bad.size:
            i = int(bad[0])
            raise InvalidInputError(f"{name}[{i}] = {q[i]:.4f} rad is outside the limits "
                                    f"[{lim[i, 0]:.4f}, {lim[i, 1]:.4f}] rad")
    lo = np.maximum(np.minimum(qs, qg) - pad_rad, lim[:, 0])
    hi = np.minimum(np.maximum(qs, qg) + pad_rad, lim[:, 1])
    return np.column_stack([lo, hi])


def _make_planner(og, name: str, si):
    return {"rrtconnect": og.RRTConnect, "prmstar": og.PRMstar, "lbkpiece1": og.LBKPIECE1,
            "aorrtc": og.AORRTC, "kpiece1": og.KPIECE1, "rrt": og.RRT, "bitstar": og.BITstar,
            "prm": og.PRM}[name](si)


def _seed(ou, seed: int) -> None:
    # OMPL logs an error when the seed changes after sampling has started, yet re-seeds
    # its seed generator all the same: every planner built afterwards samples alike.
    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    ou.RNG.setSeed(int(seed) + 1)
    ou.setLogLevel(ou.LogLevel.LOG_ERROR)


def _states(p) -> np.ndarray:
    return np.array([[p.getState(k)[i] for i in range(6)] for k in range(p.getStateCount())])


def plan(planner: str, checker: CollisionChecker, q_start: np.ndarray, q_goal: np.ndarray,
         budget_s: float | None, seed: int = 0, resolution_rad: float = FAIR_RESOLUTION_RAD,
         simplify: bool | str = True, range_rad: float | None = FAIR_RANGE_RAD,
         bounds: str | np.ndarray = "window", max_checks: int | None = None,
         clock: str = "wall") -> PlanResult:
    """Plan from ``q_start`` to ``q_goal`` (6,) [rad] within ``budget_s`` [s] of wall time
    (see the module docstring for ``bounds``, ``range_rad``, ``resolution_rad``, ``seed``).
    ``bounds`` may also be an explicit (6, 2) array [rad]. ``max_checks`` instead bounds the
    search by its number of validity queries (``budget_s`` None): the same on a busy machine
    as on an idle one, so a seed gives the same result anywhere. ``clock="cpu"`` measures
    ``budget_s`` (search and simplification) in this process's CPU time
    (``time.process_time``), so that a planner gets its budget however busy the machine is
    (not PRM and PRM*: :data:`WALL_CLOCK_ONLY`); ``planning_s`` stays wall time, ``cpu_s``
    is the CPU time. ``simplify="max"`` shortens the path until OMPL's simplifier stops
    improving it, without a time limit (repeatable for a seed, unlike the time-bounded
    default)."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    if planner not in PLANNERS:
        raise UnknownNameError(f"no planner named {planner!r}; valid: {list(PLANNERS)}")
    if max_checks is not None:
        if budget_s is not None or not (isinstance(max_checks, (int, np.integer)) and max_checks > 0):
            raise InvalidInputError(f"max_checks must be a positive integer with budget_s None, got "
                                    f"{max_checks!r} and {budget_s!r}")
    elif budget_s is None or not (np.isfinite(budget_s) and budget_s > 0):
        raise InvalidInputError(f"budget_s must be > 0, got {budget_s}")
    if clock not in ("wall", "cpu"):
        raise InvalidInputError(f"clock must be 'wall' or 'cpu', got {clock!r}")
    if not (np.isfinite(resolution_rad) and 0 < resolution_rad <= 0.1):
        raise InvalidInputError(f"resolution_rad must be in (0, 0.1] rad, got {resolution_rad}")
    if range_rad is not None and not (np.isfinite(range_rad) and range_rad > 0):
        raise InvalidInputError(f"range_rad must be > 0 rad or None, got {range_rad}")
    if range_rad is not None and planner not in _WITH_RANGE:
        range_rad = None  # the roadmap planners and BIT* have no extension range
    q_start, q_goal = np.asarray(q_start, float), np.asarray(q_goal, float)
    if isinstance(bounds, str):
        if bounds == "window":
            box = joint_window(q_start, q_goal)
        elif bounds == "limits":
            box = np.array(c.JOINT_LIMITS_RAD, float)
        else:
            raise InvalidInputError(f"bounds must be 'window', 'limits' or a (6, 2) array, got {bounds!r}")
    else:
        box = check_finite("bounds", bounds, (6, 2))
    _seed(ou, seed)
    space = ob.RealVectorStateSpace(6)
    rb = ob.RealVectorBounds(6)
    for i, (lo, hi) in enumerate(box):
        rb.setLow(i, float(lo))
        rb.setHigh(i, float(hi))
    space.setBounds(rb)
    space.setLongestValidSegmentFraction(resolution_rad / space.getMaximumExtent())
    ss = og.SimpleSetup(space)
    buf = np.empty(6)
    calls = [0]

    def valid(state) -> bool:
        calls[0] += 1
        for i in range(6):
            buf[i] = state[i]
        return not checker.collides(buf)

    ss.setStateValidityChecker(valid)
    alg = _make_planner(og, planner, ss.getSpaceInformation())
    if range_rad is not None:
        alg.setRange(float(range_rad))
    ss.setPlanner(alg)
    start, goal = space.allocState(), space.allocState()
    for i in range(6):
        start[i], goal[i] = float(q_start[i]), float(q_goal[i])
    ss.setStartAndGoalStates(start, goal)
    t0, c0 = time.perf_counter(), time.process_time()
    cpu = clock == "cpu" and planner not in WALL_CLOCK_ONLY
    if max_checks is not None:
        status = ss.solve(ob.PlannerTerminationCondition(lambda: calls[0] >= max_checks))
    elif cpu:
        status = ss.solve(ob.PlannerTerminationCondition(lambda: time.process_time() - c0 >= budget_s))
    else:
        status = ss.solve(float(budget_s))
    exact = bool(ss.haveExactSolutionPath())
    path = raw = None
    if exact:
        raw = _states(ss.getSolutionPath())
        path = raw
        spent = (time.process_time() - c0) if cpu else (time.perf_counter() - t0)
        left = (budget_s or 0.0) - spent
        if simplify == "max":
            sol = ss.getSolutionPath()
            ss.getPathSimplifier().simplifyMax(sol)
            path = _states(sol)
        elif simplify and left > 0.01:
            if cpu:
                c1, limit = time.process_time(), min(left, 0.5)
                ss.simplifySolution(ob.PlannerTerminationCondition(lambda: time.process_time() - c1 >= limit))
            else:
                ss.simplifySolution(float(min(left, 0.5)))
            path = _states(ss.getSolutionPath())
    return PlanResult(planner, exact, path, time.perf_counter() - t0, str(status), raw, calls[0],
                      time.process_time() - c0)


def verify_plan(result: PlanResult, checker: CollisionChecker, **verify_kw):
    """The :class:`planning.trajectory.VerifiedTrajectory` of ``result``'s path, or of its
    raw path when the simplified one fails verification, and which one it is ("simplified"
    or "raw"). Raises VerificationError when neither passes (or there is no exact path)."""
    from manway.planning.trajectory import verify

    if not result.exact or result.path is None:
        raise VerificationError(f"{result.planner} found no exact path ({result.status})")
    try:
        return verify(result.path, checker, **verify_kw), ("raw" if result.path is result.raw_path else "simplified")
    except VerificationError:
        if result.raw_path is None or result.path is result.raw_path:
            raise
        return verify(result.raw_path, checker, **verify_kw), "raw"
