"""What a phase handler is given: :class:`PhaseContext`, and the handler's type."""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from manway.server.task.models import Phase, PhaseResultBase
from manway.server.task.motion import Motion
from manway.server.task.sim import Cancelled, SimLoop
from manway.server.task.watchdogs import ManwayGuard
from manway.twin.errors import StateError


@dataclass
class PhaseContext:
    """What a phase handler may use: the twin (through the loop), verified motion, the
    results of the earlier phases of this run, a cancel flag to check while working, and
    the man-way guard (None: no guard, e.g. in a test's own loop)."""

    sim: SimLoop
    motion: Motion
    results: dict[Phase, PhaseResultBase]
    cancel: threading.Event
    emit: Callable[..., None]
    extras: dict = field(default_factory=dict)  # loaded components (models), by name
    guard: ManwayGuard | None = None
    # what the phases of this run keep for a resume after a stop (plans, by name)
    scratch: dict = field(default_factory=dict)
    # an operator hold inside the phase: hold(point, summary, details) -> True to go on;
    # False when refused or cancelled (the machine has then stopped the run)
    hold: Callable[[str, str, dict], bool] = lambda point, summary, details: True
    resumed: bool = False  # this attempt resumes the phase after a stop
    run_id: int | None = None  # the task machine's run (what a plant model measured in it names)
    seated: tuple = ()  # the segments in place (twin.plant_model.SeatedSegment): in the plant model

    @property
    def compartment_w(self) -> np.ndarray | None:
        """Where this run perceived the compartment (x [m], y [m], yaw [rad] in W): what
        every motion of the run is verified against. None before PERCEIVE has a result."""
        per = self.results.get(Phase.PERCEIVE)
        return None if per is None else per.compartment_w.array()

    @property
    def plant_model(self):
        """This run's plant model (:class:`twin.plant_model.PlantModel`): PERCEIVE's, the
        design at the perceived pose where its result has none, the design prior before
        PERCEIVE."""
        from manway.twin.plant_model import PlantModel

        per = self.results.get(Phase.PERCEIVE)
        if per is None:
            plant = PlantModel.design_prior(site=self.sim.twin.site)
        else:
            plant = per.plant_model or PlantModel.design_prior(per.compartment_w.array(), self.sim.twin.site)
        return plant.with_segments(self.seated)

    def watching_manway(self):
        """``with ctx.watching_manway(): ...``: the man-way guard looks through the opening
        of the run's plant model at the perceived compartment while the block runs (a no-op
        without a guard)."""
        import contextlib

        comp = self.result(Phase.PERCEIVE).compartment_w.array()
        return contextlib.nullcontext() if self.guard is None else self.guard.watching(comp, self.plant_model)

    def check_cancel(self) -> None:
        if self.cancel.is_set():
            raise Cancelled("the phase was cancelled")

    def result(self, phase: Phase):
        """An earlier phase's result in this run, or StateError saying it has none."""
        if phase not in self.results:
            raise StateError(f"this phase needs the result of {phase}, which has none in this run")
        return self.results[phase]


Handler = Callable[[PhaseContext], PhaseResultBase]

