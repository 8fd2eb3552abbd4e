"""RETRACT: back out along the inserted path, verified again, then to the home pose.

Resumed after a stop, it rejoins that reversed path where the arm stands."""

from __future__ import annotations

import numpy as np

from manway.server.task.context import PhaseContext
from manway.server.task.models import Phase, RetractResult, ReversedPath
from manway.server.task.paths import Leg, remaining
from manway.server.task.phases.common import MOVE_SPEED, at_home, keyframe_q, move_and_wait

LEAVE_M = 0.03  # TCP travel off the released dam's face checked without the dam (the cups touch it)


def retract_legs(path: np.ndarray, margin_m: float) -> list[Leg]:
    """The inserted joint path (K, 6) [rad] reversed, as legs: its first ``LEAVE_M`` of TCP
    travel with the released dam left out of the query and no margin (the cups start on
    its face), the rest with ``margin_m``."""
    from manway.twin.kinematics import tcp_pose

    rev = np.asarray(path, float)[::-1]
    tcp = tcp_pose(rev)[:, :3, 3]
    near = np.linalg.norm(tcp - tcp[0], axis=1) < LEAVE_M
    k = max(1, int(np.argmin(near)) if not near.all() else len(rev) - 1)
    legs = [Leg(rev[: k + 1], 0.0, MOVE_SPEED, ignore_free_dam=True, label="off the dam")]
    if k < len(rev) - 1:
        legs.append(Leg(rev[k:], margin_m, MOVE_SPEED, label="back out of the man-way"))
    return legs


def inserted_path(ctx: PhaseContext) -> np.ndarray | None:
    """The joint path INSERT ran in this run (the full verified one when it is known)."""
    plan = ctx.scratch.get("insert_plan")
    if plan is not None:
        return plan[0].qs
    inserted = ctx.results.get(Phase.INSERT)
    return None if inserted is None else np.array(inserted.trajectory_q)


def retract(ctx: PhaseContext) -> RetractResult:
    """Back out along the inserted path (reversed and verified again, see
    :func:`retract_legs`) from where the arm stands, then to the home pose."""
    ctx.check_cancel()
    reversed_path = None
    path = inserted_path(ctx)
    if path is not None and len(path) >= 2 and not at_home(ctx):
        with ctx.sim.access() as twin:
            q = twin.state().q
        legs = remaining(retract_legs(path, ctx.motion.margin_m), q)
        ran = ctx.motion.run_legs(legs, ctx.cancel, ctx.compartment_w)
        leave = sum(len(leg.qs) for leg in legs if leg.margin_m == 0)
        reversed_path = ReversedPath(points=ran["points"], leave_points=leave, min_clearance_m=ran["min_clearance_m"])
    return RetractResult(reversed=reversed_path, home=move_and_wait(ctx, keyframe_q(ctx, "home")))
