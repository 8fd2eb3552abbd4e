"""Sampling-based baselines (OMPL 2.x bindings): RRTConnect and PRM* in joint space.

Same problem as the learned policy: the six joints within the M1013 position limits
(``JOINT_LIMITS_RAD``: +-360 deg, joint 3 +-160 deg), validity = the twin's
:class:`CollisionChecker` (dam held, self-collision included) with the planner's margin,
motion checks at ``resolution_rad`` along each edge, start = home, goal = the IK
configuration of the attach pose. Only *exact* solutions count; an approximate one is a
failure. The path is shortcut by OMPL's simplifier within the same budget and must then
pass :func:`planning.trajectory.verify`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from twin import constants as c
from twin.collision import CollisionChecker
from twin.errors import InvalidInputError, UnknownNameError

PLANNERS = ("rrtconnect", "prmstar")
_SEEDED = False


@dataclass(frozen=True)
class PlanResult:
    """Outcome of one query: ``path`` (K, 6) [rad] when an exact solution was found."""

    planner: str
    exact: bool
    path: np.ndarray | None
    planning_s: float
    status: str


def plan(planner: str, checker: CollisionChecker, q_start: np.ndarray, q_goal: np.ndarray,
         budget_s: float, seed: int = 0, resolution_rad: float = 0.01, simplify: bool = True,
         range_rad: float | None = None) -> PlanResult:
    """Plan from ``q_start`` to ``q_goal`` (6,) [rad] within ``budget_s`` [s] of wall time.
    ``range_rad``: the longest tree extension (OMPL's default is 20 % of the space's
    extent, 5.7 rad here); only for RRTConnect."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    if planner not in PLANNERS:
        raise UnknownNameError(f"no planner named {planner!r}; valid: {list(PLANNERS)}")
    if not (np.isfinite(budget_s) and budget_s > 0):
        raise InvalidInputError(f"budget_s must be > 0, got {budget_s}")
    q_start, q_goal = np.asarray(q_start, float), np.asarray(q_goal, float)
    global _SEEDED
    if not _SEEDED:  # OMPL takes one seed per process, before its first sample
        ou.RNG.setSeed(int(seed) + 1)
        _SEEDED = True
    ou.setLogLevel(ou.LogLevel.LOG_ERROR)
    space = ob.RealVectorStateSpace(6)
    bounds = ob.RealVectorBounds(6)
    for i, (lo, hi) in enumerate(c.JOINT_LIMITS_RAD):
        bounds.setLow(i, float(lo))
        bounds.setHigh(i, float(hi))
    space.setBounds(bounds)
    extent = space.getMaximumExtent()
    space.setLongestValidSegmentFraction(resolution_rad / extent)
    ss = og.SimpleSetup(space)
    buf = np.empty(6)

    def valid(state) -> bool:
        for i in range(6):
            buf[i] = state[i]
        return not bool(checker.in_collision(buf)[0])

    ss.setStateValidityChecker(valid)
    si = ss.getSpaceInformation()
    alg = og.RRTConnect(si) if planner == "rrtconnect" else og.PRMstar(si)
    if range_rad is not None:
        if planner != "rrtconnect":
            raise InvalidInputError("range_rad applies to rrtconnect only")
        alg.setRange(float(range_rad))
    ss.setPlanner(alg)
    start, goal = space.allocState(), space.allocState()
    for i in range(6):
        start[i], goal[i] = float(q_start[i]), float(q_goal[i])
    ss.setStartAndGoalStates(start, goal)
    t0 = time.perf_counter()
    status = ss.solve(float(budget_s))
    exact = bool(ss.haveExactSolutionPath())
    path = None
    if exact:
        left = budget_s - (time.perf_counter() - t0)
        if simplify and left > 0.01:
            ss.simplifySolution(float(min(left, 0.5)))
        p = ss.getSolutionPath()
        path = np.array([[p.getState(k)[i] for i in range(6)] for k in range(p.getStateCount())])
    return PlanResult(planner, exact, path, time.perf_counter() - t0, str(status))
