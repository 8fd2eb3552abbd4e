"""What a phase handler is given: :class:`PhaseContext`, and the handler's type."""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

from server.task.motion import Motion
from server.task.sim import Cancelled, SimLoop
from twin.errors import StateError


@dataclass
class PhaseContext:
    """What a phase handler may use: the twin (through the loop), verified motion, the
    results of the earlier phases of this run, and a cancel flag to check while working."""

    sim: SimLoop
    motion: Motion
    results: dict[str, dict]
    cancel: threading.Event
    emit: Callable[..., None]
    extras: dict = field(default_factory=dict)  # loaded components (models), by name

    def check_cancel(self) -> None:
        if self.cancel.is_set():
            raise Cancelled("the phase was cancelled")

    def require(self, phase: str, key: str):
        """A value from an earlier phase's result, or StateError naming what is missing."""
        if phase not in self.results or key not in self.results[phase]:
            raise StateError(f"this phase needs {key!r} from {phase}, which has no result in this run")
        return self.results[phase][key]


Handler = Callable[[PhaseContext], dict]



Handler = Callable[[PhaseContext], dict]
