"""NAVIGATE: drive the base to p* (the ``navigation`` component).

:class:`planning.navigation.Navigator` drives the base, stepping the twin itself through
:meth:`server.task.sim.SimLoop.external`; the result carries the navigation error.
``POST /api/navigation/goto`` drives the same way as a service.
"""

from __future__ import annotations

import threading

import numpy as np

from manway.server.task import table4
from manway.server.task.context import PhaseContext
from manway.server.task.localise import localise
from manway.server.task.models import DriveResult, NavigateResult, Phase, world
from manway.server.task.phases.common import component
from manway.twin.errors import NotFoundError


def navigate(ctx: PhaseContext) -> NavigateResult:
    """Drive the base to b_opt; report the navigation error."""
    return component(ctx, "navigation")(ctx)


class Navigation:
    def __init__(self):
        from manway.planning.navigation import Navigator

        self.navigator = Navigator

    def drive(self, sim, goal_w: np.ndarray, compartment_w: np.ndarray,
              cancel: threading.Event | None = None, plant=None) -> tuple[DriveResult, list]:
        """Plan (refused before anything moves when the goal or the path is not free) and
        drive the base to ``goal_w`` (x [m], y [m], yaw [rad] in W) around the compartment
        at ``compartment_w`` (likewise) with ``plant``'s geometry (the run's plant model);
        returns the drive and its contacts."""
        with sim.external(cancel) as twin:
            res = self.navigator(twin).drive_to(goal_w, compartment_w, plant=plant)
        return DriveResult(goal_w=world(res.goal), final_pose_w=world(res.final_pose), estimate_w=world(res.estimate),
                           translation_error_m=res.translation_error_m, yaw_error_deg=res.yaw_error_deg,
                           sim_s=res.sim_seconds, corrections=res.corrections, path_length_m=res.path.length_m,
                           contacts=len(res.contacts)), list(res.contacts)

    def __call__(self, ctx: PhaseContext) -> NavigateResult:
        goal = ctx.result(Phase.PLAN_BASE).p_star_w.array()
        comp = ctx.result(Phase.PERCEIVE).compartment_w.array()
        with ctx.sim.access() as twin:
            start = twin.base_pose()
        drive, contacts = self.drive(ctx.sim, goal, comp, ctx.cancel, plant=ctx.plant_model)
        if contacts:
            raise NotFoundError(f"navigation touched the environment {len(contacts)} times: {contacts[:3]}")
        _, loc = localise(ctx.sim, comp, ctx.scratch, ctx.cancel)  # standing, as INSERT will plan on it
        return NavigateResult(**dict(drive), localised=loc,
                              error_rate_pct=table4.rate_record(start, goal, drive.final_pose_w.array()))
