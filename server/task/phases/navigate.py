"""NAVIGATE: drive the base to p* (the ``navigation`` component).

:class:`planning.navigation.Navigator` drives the base, stepping the twin itself through
:meth:`server.task.sim.SimLoop.external`; the result carries the navigation error.
"""

from __future__ import annotations

from server.task import table4
from server.task.context import PhaseContext
from server.task.phases.common import component
from twin.errors import NotFoundError


def navigate(ctx: PhaseContext) -> dict:
    """Drive the base to b_opt; report the navigation error."""
    return component(ctx, "navigation")(ctx)


class Navigation:
    def __init__(self):
        from planning.navigation import Navigator

        self.navigator = Navigator

    def __call__(self, ctx: PhaseContext) -> dict:
        goal = ctx.require("PLAN_BASE", "p_star_w")
        comp = ctx.require("PERCEIVE", "compartment_w")
        with ctx.sim.access() as twin:
            start = twin.base_pose()
        with ctx.sim.external(ctx.cancel) as twin:
            res = self.navigator(twin).drive_to(goal, comp)
        if res.contacts:
            raise NotFoundError(f"navigation touched the environment {len(res.contacts)} times: {res.contacts[:3]}")
        return {"goal_w": res.goal.tolist(), "final_pose_w": res.final_pose.tolist(),
                "estimate_w": res.estimate.tolist(), "translation_error_m": res.translation_error_m,
                "yaw_error_deg": res.yaw_error_deg, "sim_seconds": res.sim_seconds,
                "corrections": res.corrections, "path_m": res.path.length_m, "contacts": len(res.contacts),
                "error_rate_pct": table4.rate_record(start, res.goal, res.final_pose)}  # Table 4

