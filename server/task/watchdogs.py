"""Watchdogs that run on every physics step and stop the motion when something goes wrong."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from manway.server.task.sim import SimLoop
from manway.twin.twin import Twin


class DropWatch:
    """The seal was lost while the vacuum is on (a part slipped off or a cup leaked): hold
    the arm and raise the alarm, so the phase ends in FAULT saying so; a drop never goes
    unnoticed."""

    def __init__(self, sim: SimLoop):
        self.sim = sim
        self.was_held = False

    def __call__(self, twin: Twin) -> None:
        held = bool(twin.data.eq_active[twin.ids.eq_suction])
        if self.was_held and not held and twin.vacuum_on:
            self.sim.raise_alarm(f"the dam dropped at t = {twin.time:.2f} s: the suction seal was lost "
                                 f"with the vacuum on (dam now {twin.dam_state()})")
        self.was_held = held


class ManwayGuard:
    """While it is watching (:meth:`watching`, e.g. during INSERT) and the arm carries the
    tool towards the man-way (the TCP still in front of the man-way's plane), look through
    the opening with the self-filtered depth stream every ``period_s`` of simulated time:
    depth points inside the opening (the tube of the man-way's radius less ``inset_m``,
    across the wall) are something in the way that planning did not know of. Then hold the
    arm and raise the alarm, before the tool reaches it: the phase ends in FAULT saying so.

    It looks where the robot believes the compartment is, as the robot believes it was built:
    the pose given to :meth:`watching` (x [m], y [m], yaw [rad] in the world, the run's
    perceived pose) and the opening of the run's plant model
    (:class:`twin.plant_model.PlantModel`; the design prior without one). The tube is the
    model's best estimate of the opening, not its conservative collision model: the guard
    must watch every place the arm may pass (a verified path keeps the margin inside the
    conservative opening, so inside this tube too), and its inset (15 mm: 3.6 sigma of the
    rim's position in a measured model) keeps the rim itself out of it. A 0.40 m man-way
    judged against the design's 0.45 m opening had its rim inside the tube: a false hold."""

    def __init__(self, sim: SimLoop, period_s: float = 0.1, inset_m: float = 0.015, min_points: int = 25):
        self.sim = sim
        self.period_s, self.inset_m, self.min_points = period_s, inset_m, min_points
        self._next = 0.0
        self._compartment_w: tuple[float, float, float] | None = None
        self._opening: tuple[float, float, float, float, float] | None = None  # y, z, r [m], x range [m]
        self.checks = 0

    @contextmanager
    def watching(self, compartment_w, plant=None) -> Iterator[None]:
        """Watch the man-way of the compartment at ``compartment_w`` while the block runs,
        its opening that of ``plant`` (a PlantModel; None: the design prior)."""
        from manway.twin.errors import check_finite
        from manway.twin.plant_model import PlantModel

        comp = tuple(float(v) for v in check_finite("compartment_w", compartment_w, (3,)))
        plant = PlantModel.design_prior(comp, self.sim.twin.site) if plant is None else plant
        x0 = plant.wall_x_m.value
        self._opening = (plant.manway_y_m.value, plant.manway_z_m.value,
                         plant.manway_diameter_m.value / 2 - self.inset_m, x0 - 0.02,
                         x0 + plant.wall_thickness_m.value + 0.02)
        self._compartment_w = comp
        try:
            yield
        finally:
            self._compartment_w = self._opening = None

    def __call__(self, twin: Twin) -> None:
        if twin.time < self._next - self.period_s:
            self._next = 0.0  # the twin was reset: simulated time started again
        comp, opening = self._compartment_w, self._opening
        if twin.time < self._next or comp is None or opening is None:
            return
        self._next = twin.time + self.period_s
        if not twin.arm_moving:
            return
        from manway.twin.transforms import planar

        t_wc = planar(*comp)
        tcp_c = (twin.tcp_pose()[0] - t_wc[:3, 3]) @ t_wc[:3, :3]
        if tcp_c[0] > 0.0:
            return  # the tool is through the plane: the opening is behind the camera
        self.checks += 1
        pts = (twin.guard_points() - t_wc[:3, 3]) @ t_wc[:3, :3]
        y0, z0, r_tube, x_lo, x_hi = opening
        r = np.hypot(pts[:, 1] - y0, pts[:, 2] - z0)
        inside = (pts[:, 0] > x_lo) & (pts[:, 0] < x_hi) & (r < r_tube)
        n = int(inside.sum())
        if n >= self.min_points:
            centre = np.round(pts[inside].mean(axis=0), 3).tolist()
            self.sim.raise_alarm(f"the man-way is obstructed: {n} depth points inside the opening "
                                 f"(centred at C {centre} m) at t = {twin.time:.2f} s; the arm holds in front of it")
