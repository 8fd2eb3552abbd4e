"""PLAN_BASE: the base pose b_opt from the inverse reachability map (``base_placement``).

:func:`planning.irm.cached_search` for the attach target (fixed in C by the compartment's
design), placed by the perceived pose (Eq. 11). The search is in C, so one result serves
every run.
"""

from __future__ import annotations

import threading
import time

from server.task.context import PhaseContext
from server.task.phases.common import component


def plan_base(ctx: PhaseContext) -> dict:
    """Choose the base pose b_opt from the inverse reachability map."""
    return component(ctx, "base_placement")(ctx)


class BasePlacement:
    def __init__(self):
        from planning import irm

        self.irm = irm
        self._lock = threading.Lock()

    def __call__(self, ctx: PhaseContext) -> dict:
        from twin.collision import CollisionChecker

        comp = ctx.require("PERCEIVE", "compartment_w")
        with ctx.sim.access() as twin:
            target_c = self.irm.target_in_compartment(twin)  # the design's attach pose in C
            checker = CollisionChecker(twin.model, ctx.motion.checker.margin_m)
            checker.sync(twin.model, twin.data)
        ctx.check_cancel()
        with self._lock:
            t0 = time.perf_counter()
            res = self.irm.cached_search(checker, target_c)  # in C: one search serves every run
            cached = time.perf_counter() - t0 < 0.05
        p_star = self.irm.world_base_pose(comp, res.b_opt)
        i = res.b_opt_index
        return {"b_opt_c": res.b_opt.tolist(), "p_star_w": p_star.tolist(),
                "feasibility": float(res.feasibility[i]), "robust_feasibility": float(res.robust[i]),
                "q_opt": res.q_opt[0].tolist() if len(res.q_opt) else None, "cached": cached,
                "stats": {k: v for k, v in res.stats.items() if isinstance(v, (int, float, str))}}

