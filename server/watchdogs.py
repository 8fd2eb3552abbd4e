"""Watchdogs that run on every physics step and stop the motion when something goes wrong."""

from __future__ import annotations

from server.sim import SimLoop
from twin.twin import Twin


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
