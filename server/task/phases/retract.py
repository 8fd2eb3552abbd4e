"""RETRACT: back out along the inserted path, verified again, then to the home pose."""

from __future__ import annotations

import numpy as np

from server.task.context import PhaseContext
from server.task.models import Phase, RetractResult, ReversedPath
from server.task.phases.common import MOVE_SPEED, keyframe_q, move_and_wait, run_verified

LEAVE_M = 0.03  # TCP travel off the released dam's face checked without the dam (the cups touch it)


def retract(ctx: PhaseContext) -> RetractResult:
    """Back out along the inserted path (reversed and verified again: its first
    ``LEAVE_M`` of TCP travel with the released dam left out of the query and no margin,
    as the cups start on its face; the rest with the full margin), then to the home pose."""
    from planning.trajectory import verify
    from twin.kinematics import tcp_pose

    ctx.check_cancel()
    reversed_path = None
    inserted = ctx.results.get(Phase.INSERT)
    path = None if inserted is None else inserted.trajectory_q
    if path:
        m = ctx.motion
        with ctx.sim.access() as twin:
            rev = np.array([twin.state().q_ref, *path[::-1][1:]])
        tcp = tcp_pose(rev)[:, :3, 3]
        near = np.linalg.norm(tcp - tcp[0], axis=1) < LEAVE_M
        k = max(1, int(np.argmin(near)) if not near.all() else len(rev) - 1)
        with m.exclusive(ctx.compartment_w) as checker:
            checker.ignore_free_dam(True)
            try:
                leave = verify(rev[: k + 1], checker, 0.0, MOVE_SPEED)
            finally:
                checker.ignore_free_dam(False)
            back = verify(rev[k:], checker, m.margin_m, MOVE_SPEED) if k < len(rev) - 1 else None
        run_verified(ctx, leave)
        if back is not None:
            run_verified(ctx, back)
        reversed_path = ReversedPath(points=len(rev), leave_points=k + 1,
                                     min_clearance_m=None if back is None else back.min_clearance_m)
    return RetractResult(reversed=reversed_path, home=move_and_wait(ctx, keyframe_q(ctx, "home")))
