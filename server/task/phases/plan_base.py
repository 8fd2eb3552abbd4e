"""PLAN_BASE: the base pose b_opt from the inverse reachability map (``base_placement``).

:func:`planning.irm.cached_search` for the attach target (fixed in C by the compartment's
design), placed by the perceived pose (Eq. 11). The search is in C, so one result serves
every run. ``POST /api/irm/compute`` runs the same search as a service.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from manway.server.task.context import PhaseContext
from manway.server.task.models import (
    Frame,
    IrmCell,
    IrmGrid,
    IrmMap,
    IrmOut,
    Phase,
    PlanBaseResult,
    Pose,
    ScoreStats,
    in_c,
    world,
)
from manway.server.task.phases.common import component
from manway.twin.errors import NotFoundError


def plan_base(ctx: PhaseContext) -> PlanBaseResult:
    """Choose the base pose b_opt from the inverse reachability map."""
    return component(ctx, "base_placement")(ctx)


class BasePlacement:
    def __init__(self):
        from manway.planning import irm

        self.irm = irm
        self._lock = threading.Lock()  # one search at a time: each takes the CPU for seconds
        self.last = None  # (IRMResult, IrmGrid, margin_m) of the last search, for the heat map

    def search(self, sim, margin_m: float, target_c: np.ndarray | None = None, grid=None, cache: bool = True,
               plant=None):
        """The IRM search for ``target_c`` (4 x 4 in C [m]; default: the attach target, the
        MJCF site ``target``) over ``grid`` (:class:`planning.irm.BaseGrid`; default the
        paper's), with a fresh collision checker synced to the twin's robot, the compartment
        that of ``plant`` (a :class:`twin.plant_model.PlantModel`, its pose and geometry;
        None: the design prior) and keeping ``margin_m``. With ``cache`` the result is kept
        for the process per geometry (the task's search); returns (``IRMResult``, whether it
        came from the cache)."""
        from manway.twin.collision import CollisionChecker
        from manway.twin.plant_model import PlantModel

        plant = PlantModel.design_prior(site=sim.twin.site) if plant is None else plant
        with sim.access() as twin:
            target = self.irm.target_in_compartment(twin) if target_c is None else target_c
            checker = CollisionChecker(twin.model, margin_m)
            checker.sync(twin.model, twin.data, plant.compartment_w)
            checker.apply_plant(plant)
        with self._lock:
            t0 = time.perf_counter()
            # the attach target's b_opt: the passage policy's base pose wherever it is as robust as the best
            from manway.planning.passage import BASE_POSE_C

            prefer = BASE_POSE_C if target_c is None else None
            res = (self.irm.cached_search if cache else self.irm.irm_search)(checker, target, grid, prefer_c=prefer)
            self.last = (res, IrmGrid(**{k: getattr(res.grid, k) for k in IrmGrid.model_fields}), margin_m)
            return res, cache and time.perf_counter() - t0 < 0.05

    def compute(self, sim, target_c: Pose | None, grid: IrmGrid, margin_m: float, compartment_w=None,
                plant=None) -> IrmOut:
        """``POST /api/irm/compute``: the search for ``target_c`` (in C; None: the attach
        target) over ``grid``, keeping ``margin_m`` [m]; b_opt placed in W by
        ``compartment_w`` (x [m], y [m], yaw [rad]) when given. The task's own search (the
        attach target, the paper's grid, the console's margin) comes from the cache. The
        compartment's geometry is ``plant``'s (the run's plant model; None: the design prior)."""
        g = self.irm.BaseGrid(**grid.model_dump())  # InvalidInputError (422) names a bad range
        res, cached = self.search(sim, margin_m, None if target_c is None else target_c.transform(), g,
                                  cache=target_c is None and grid == IrmGrid(), plant=plant)
        i = res.b_opt_index
        cells = res.cell_scores()
        return IrmOut(target_c=Pose.of(Frame.COMPARTMENT, res.target_c), grid=grid, margin_m=margin_m,
                      b_opt_c=in_c(res.b_opt),
                      p_star_w=None if compartment_w is None else world(self.irm.world_base_pose(compartment_w,
                                                                                                  res.b_opt)),
                      feasibility=float(res.feasibility[i]), robust_feasibility=float(res.robust[i]),
                      q_opt=res.q_opt.tolist(),
                      scores=ScoreStats(feasible_share=float((res.counts > 0).mean()),
                                        mean_feasibility=float(res.feasibility.mean()),
                                        best_cell_score=float(cells.max()), mean_cell_score=float(cells.mean()),
                                        max_robust=float(res.robust.max())),
                      stats=res.stats, cached=cached)

    def _last(self):
        if self.last is None:
            raise NotFoundError("no IRM map yet: POST /api/irm/compute, or run PLAN_BASE")
        return self.last

    def heatmap(self, compartment_w=None) -> IrmMap:
        """``GET /api/irm/map``: the last search's heat map, cell by cell (in W too when
        ``compartment_w`` is given)."""
        res, grid, _ = self._last()
        cells = [IrmCell(x_m=c["x"], y_m=c["y"], x_w_m=c.get("wx"), y_w_m=c.get("wy"), score=c["score"],
                         mean=c["mean"], cell_score=c["cell_score"], robust=c["robust"], yaw_deg=c["yaw_deg"])
                 for c in res.heatmap_cells(compartment_w)]
        return IrmMap(target_c=Pose.of(Frame.COMPARTMENT, res.target_c), grid=grid, b_opt_c=in_c(res.b_opt),
                      b_opt_w=None if compartment_w is None else world(self.irm.world_base_pose(compartment_w,
                                                                                                 res.b_opt)),
                      cells=cells)

    def heatmap_png(self) -> bytes:
        """``GET /api/irm/map.png``: the last search's heat map drawn as Fig. 5a."""
        import io

        res, _, _ = self._last()
        buf = io.BytesIO()
        self.irm.save_heatmap_png(res, buf)  # a figure of its own: no lock (the search's lock is for the CPU)
        return buf.getvalue()

    def __call__(self, ctx: PhaseContext) -> PlanBaseResult:
        from manway.twin.plant_model import PlantModel

        per = ctx.result(Phase.PERCEIVE)
        comp = per.compartment_w.array()
        ctx.check_cancel()
        # in C: one search serves every run on the same geometry (the run's plant model). The
        # man-way's stand, for the job's seat, on the nozzle without the segments in place:
        # the stand the first segment's run planned (the next segments' runs keep it), so a
        # run after a reset or a restart mid-job stands where the job stood; the segments in
        # place are in every verification of the motions (INSERT's passage onto its seat)
        plant = per.plant_model or PlantModel.design_prior(comp, ctx.sim.twin.site)
        res, cached = self.search(ctx.sim, ctx.motion.margin_m, plant=plant)
        i = res.b_opt_index
        return PlanBaseResult(b_opt_c=in_c(res.b_opt), p_star_w=world(self.irm.world_base_pose(comp, res.b_opt)),
                              feasibility=float(res.feasibility[i]), robust_feasibility=float(res.robust[i]),
                              q_opt=res.q_opt[0].tolist() if len(res.q_opt) else None, cached=cached,
                              stats=res.stats)
