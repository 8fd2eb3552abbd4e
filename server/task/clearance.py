"""The man-way clearance, live: how close the arm and the held dam come to the compartment.

While the arm may be near the man-way (INSERT, RETRACT, a hold or a recovery), a thread
measures the robot's smallest distance to the compartment and the stand at
the arm's current configuration (the dam counts while it is held) with its own collision checker (the motion's is not
thread-safe), against the compartment where the robot believes it is, as the run's plant model has it. The page's
gauge and
the 3D view's label read :attr:`ClearanceWatch.now`; its alarm thresholds are the training
margin of the passage policy and the verification margin of every motion.
"""

from __future__ import annotations

import threading
import time

from manway.server.task.motion import Motion
from manway.server.task.sim import SimLoop

WATCHED = ("INSERT", "RETRACT", "HOLD", "RECOVERY", "STOPPED", "ESTOP", "FAULT", "ATTACH")
MAX_DISTANCE_M = 0.3  # farther than this reads as "clear"


def training_margin_m() -> float:
    """The passage policy's training margin [m] (:class:`planning.env.EnvConfig`)."""
    try:
        from manway.planning.env import EnvConfig

        return float(EnvConfig().margin_m)
    except ImportError:  # planning not installed
        return 0.015


class ClearanceWatch:
    """Samples the clearance at ``rate_hz`` while ``state()`` is one of :data:`WATCHED`."""

    def __init__(self, sim: SimLoop, motion: Motion, state, compartment_w=lambda: None, rate_hz: float = 10.0):
        self.sim, self.motion, self.state, self.period = sim, motion, state, 1.0 / rate_hz
        self.compartment_w = compartment_w  # () -> the run's perceived compartment (x, y, yaw [rad]) or None
        self.training_margin_m = training_margin_m()
        self.now: dict | None = None  # {"m", "wall_t", "sim_t"} or None when not watched
        self._checker = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="manway-clearance", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)

    def measure(self) -> float:
        """The clearance [m] now (at most :data:`MAX_DISTANCE_M`)."""
        from manway.twin.collision import CollisionChecker

        comp = self.compartment_w()  # before the sim lock: the machine's lock is never taken under it
        plant = self.motion.plant_model(comp)  # the run's plant model, as every verification
        with self.sim.access() as twin:
            if self._checker is None:
                self._checker = CollisionChecker(twin.model, self.motion.margin_m)
            self._checker.sync(twin.model, twin.data, comp)
            self._checker.apply_plant(plant)
            self._checker.ignore_free_dam(True)  # a dam on its seat or stand is not the man-way
            q = twin.state().q
            sim_t = twin.time
        return float(self._checker.clearance(q, MAX_DISTANCE_M)[0]), sim_t

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            if self.state() not in WATCHED:
                self.now = None
                continue
            try:
                m, sim_t = self.measure()
                self.now = {"m": m, "wall_t": time.time(), "sim_t": sim_t}
            except Exception:  # noqa: BLE001 - a reading, never fatal
                self.now = None

    def reading(self) -> dict:
        """For telemetry: the clearance now (or None) with its alarm thresholds [m]."""
        return {"now": self.now, "training_margin_m": self.training_margin_m,
                "verify_margin_m": self.motion.margin_m}
