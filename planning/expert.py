"""The passage expert: a wide-clearance reference path to any target, and its labels.

The expert that teaches the passage policy (:mod:`planning.dagger`) must give the right
action at any state the learner reaches, for any target of the region. It is built in
two parts:

- **the passage** (:func:`plan_passage`, once): the windowed RRTConnect of
  :mod:`planning.ompl_planners` from home to the *pre-seat* configuration of the attach
  site (the attach pose backed off :data:`PRE_BACKOFF_M` along the seat normal), planned
  with a wide validity margin (:data:`PASSAGE_MARGIN_M`, 50 mm, from the seat plate too:
  clearance first), its search bounded by a number of collision queries rather than wall
  time (:data:`PASSAGE_CHECKS`), and
  shortened by OMPL's simplifier at that margin until it stops improving (no time limit,
  so the same seeds give the same passage); of a few seeds the one with the fewest
  frames is kept. Every densely sampled point of it keeps the margin (checked here; a
  simplified path that does not is replaced by its raw path);
- **the last leg, per target** (:func:`target_path`): the passage's via points with the
  last one replaced by the target's own pre-seat configuration, then a straight joint
  line to the target's goal configuration (the IK of its attach pose), a near-straight
  plunge along the seat normal, sampled at :data:`PLUNGE_SPEED` of the frame limit so
  that the end is approached slowly. Targets whose changed segment comes closer than
  ``min_clearance_m`` to anything, or whose plunge does to anything but the seat plate it
  ends on, are refused (None), never bent.

Every target shares the passage, so the labels of neighbouring targets agree; only the
last leg tells them apart. :class:`PathExpert` follows such paths for a batch of
environment copies (vectorised :class:`planning.demos.TrackingExpert`): the action aims at
the path point after the nearest one in a window ahead of the progress so far, so a
perturbed state is led back onto the path, and at the end it converges on the goal
configuration (the proportional step, clipped to one frame).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from manway.planning import passage as ps
from manway.planning.demos import densify, path_frames
from manway.twin.collision import CollisionChecker
from manway.twin.errors import InvalidInputError, PlanningError, check_finite

PRE_BACKOFF_M = 0.08  # pre-seat pose: the attach pose backed off along the seat normal [m]
PASSAGE_MARGIN_M = 0.05  # validity margin the passage is planned with [m]
PLUNGE_SPEED = 0.5  # the last leg's frame spacing, a share of the frame limit
LEG_CLEARANCE_M = 0.03  # smallest clearance a target's own last leg may have [m]
PASSAGE_CHECKS = 400_000  # each seed's search budget in collision queries (~15 s idle), not wall time


@dataclass(frozen=True)
class Passage:
    """``vias`` (K, 6) [rad] from home to the nominal pre-seat configuration; its smallest
    clearance [m] (dense, 5 mrad), frames at full speed, and how it was found."""

    vias: np.ndarray
    min_clearance_m: float
    frames: float
    record: dict


def pre_seat_configuration(scene: ps.PassageScene, p_target_c: np.ndarray, q_goal: np.ndarray,
                           backoff_m: float = PRE_BACKOFF_M) -> np.ndarray | None:
    """The IK configuration [rad] (6,) of the attach pose at ``p_target_c`` [m] backed off
    ``backoff_m`` [m] along the seat normal, seeded at ``q_goal`` (the same branch); None
    when the solver does not converge."""
    from manway.planning.ik_numeric import solve_ik_numeric

    p = check_finite("p_target_c", p_target_c, (3,)) + scene.geometry.seat_normal_c * backoff_m
    return solve_ik_numeric(scene.target_pose_arm(p), np.asarray(q_goal, float))


def plan_passage(scene: ps.PassageScene, margin_m: float = PASSAGE_MARGIN_M, seeds=range(6),
                 max_checks: int = PASSAGE_CHECKS, log=print) -> Passage:
    """The shared passage (see the module docstring). Raises PlanningError when no seed
    gives a path that keeps ``margin_m`` [m]."""
    from manway.planning.ompl_planners import plan

    t0 = time.time()
    # the passage keeps the margin from the seat plate too (the dam is placed on it only at the end)
    ck_plan, ck0 = scene.checker(margin_m, seat_margin_m=margin_m), scene.checker(0.0)
    q_goal = ps.goal_configuration(scene, ck0, scene.geometry.target_site_c)
    q_pre = pre_seat_configuration(scene, scene.geometry.target_site_c, q_goal)
    if q_pre is None or ck_plan.in_collision(q_pre)[0]:
        raise PlanningError(f"the nominal pre-seat configuration is not clear by {margin_m} m")
    step = float(np.deg2rad(1.19))
    best, tries = None, []
    for s in seeds:
        r = plan("rrtconnect", ck_plan, ps.HOME_Q, q_pre, None, seed=int(s), simplify="max", max_checks=max_checks)
        if not r.exact:
            tries.append({"seed": int(s), "exact": False, "checks": r.checks, "planning_s": round(r.planning_s, 2)})
            continue
        # the simplified path, else the raw one, if it keeps the margin densely (the 10 mrad
        # edge checks leave ~1 mm between them)
        clear = [(kind, vias, float(ck0.clearance(densify(vias, 0.005), margin_m + 0.02, include_seat=True).min()))
                 for kind, vias in (("simplified", r.path), ("raw", r.raw_path))]
        clear = [x for x in clear if x[2] >= margin_m - 0.002]
        if not clear:
            tries.append({"seed": int(s), "exact": True, "clear": False})
            continue
        kind, vias, cl = clear[0]
        frames = path_frames(vias, step)
        tries.append({"seed": int(s), "exact": True, "path": kind, "frames": round(frames, 1),
                      "min_clearance_m": round(cl, 4), "checks": r.checks, "planning_s": round(r.planning_s, 2)})
        if best is None or frames < best.frames:
            best = Passage(vias, cl, frames, {})
        log(f"passage seed {s}: {kind}, {frames:.0f} frames, clearance {cl * 1000:.1f} mm, {r.planning_s:.1f} s")
    if best is None:
        raise PlanningError(f"no passage with {margin_m * 1000:.0f} mm clearance from seeds {list(seeds)}")
    rec = {"margin_m": margin_m, "pre_backoff_m": PRE_BACKOFF_M, "max_checks": max_checks, "tries": tries,
           "frames": round(best.frames, 1), "min_clearance_m": round(best.min_clearance_m, 4),
           "vias_rad": np.round(best.vias, 6).tolist(), "wall_s": round(time.time() - t0, 1)}
    return Passage(best.vias, best.min_clearance_m, best.frames, rec)


def target_path(passage_vias: np.ndarray, scene: ps.PassageScene, checker0: CollisionChecker,
                p_target_c: np.ndarray, q_goal_seed: np.ndarray,
                min_clearance_m: float = LEG_CLEARANCE_M,
                max_step_rad: float = float(np.deg2rad(1.19))) -> np.ndarray | None:
    """The expert's dense path (M, 6) [rad] from home to the target's goal configuration
    (see the module docstring); consecutive points at most one frame apart (half a frame
    on the plunge). ``checker0``: the scene's checker (any margin; clearance is measured).
    None when the target has no goal or pre-seat configuration, or its last leg comes
    closer than ``min_clearance_m`` [m]."""
    vias = check_finite("passage_vias", passage_vias)
    if vias.ndim != 2 or vias.shape[1] != 6 or len(vias) < 2:
        raise InvalidInputError(f"passage_vias must have shape (K >= 2, 6), got {vias.shape}")
    try:
        q_goal = ps.goal_configuration(scene, checker0, p_target_c, seeds=np.atleast_2d(q_goal_seed))
    except PlanningError:
        return None
    q_pre = pre_seat_configuration(scene, p_target_c, q_goal)
    if q_pre is None or np.max(np.abs(q_pre - vias[-1])) > 0.5:
        return None
    lead = densify(np.vstack([vias[:-1], q_pre]), max_step_rad)
    plunge = densify(np.vstack([q_pre, q_goal]), max_step_rad * PLUNGE_SPEED)
    # the changed segment keeps the clearance from everything, the plunge from all but the
    # seat plate it ends on (and never overlaps it)
    reach = min_clearance_m + 0.01
    lead_in = densify(np.vstack([vias[-2], q_pre]), 0.01)
    if checker0.clearance(lead_in, reach, include_seat=True).min() < min_clearance_m:
        return None
    if (checker0.clearance(plunge, reach).min() < min_clearance_m
            or checker0.clearance(plunge, reach, include_seat=True).min() < 0.0):
        return None
    return np.vstack([lead, plunge[1:]])


class PathExpert:
    """Follows one dense path per environment copy (paths padded with their last point):
    the action at ``q`` aims at the point after the nearest one within ``window`` points
    ahead of the progress so far, in units of ``max_step_rad``, clipped to [-1, 1]."""

    def __init__(self, paths: list[np.ndarray], max_step_rad: float, window: int = 12):
        if not paths:
            raise InvalidInputError("PathExpert needs at least one path")
        n_max = max(len(p) for p in paths)
        self.paths = np.stack([np.vstack([p, np.repeat(p[-1:], n_max - len(p), axis=0)]) for p in paths])
        self.lengths = np.array([len(p) for p in paths])
        self.max_step_rad, self.window = float(max_step_rad), int(window)
        self.progress = np.zeros(len(paths), int)

    def reset(self, idx) -> None:
        self.progress[np.asarray(idx, int)] = 0

    def act(self, q: np.ndarray) -> np.ndarray:
        """Actions (n, 6) for the copies' joint angles ``q`` (n, 6) [rad]."""
        q = np.asarray(q, float)
        n, length = len(q), self.paths.shape[1]
        rows = np.arange(n)[:, None]
        cols = np.minimum(self.progress[:, None] + np.arange(self.window)[None], length - 1)
        seg = self.paths[rows, cols]  # (n, window, 6)
        j = cols[np.arange(n), np.argmin(np.max(np.abs(seg - q[:, None]), axis=2), axis=1)]
        self.progress = j
        aim = self.paths[np.arange(n), np.minimum(j + 1, self.lengths - 1)]
        return np.clip((aim - q) / self.max_step_rad, -1.0, 1.0)
