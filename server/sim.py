"""The simulation loop: steps the twin in its own thread at a real-time factor."""

from __future__ import annotations

import threading
import time

from twin import constants as c
from twin.twin import Twin


class SimLoop:
    """Owns the twin; every access from other threads goes through ``lock``."""

    def __init__(self, twin: Twin, realtime_factor: float = 1.0, tick_s: float = 0.01):
        self.twin = twin
        self.lock = threading.RLock()
        self.realtime_factor = realtime_factor
        self.tick_s = tick_s  # wall time between control ticks
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="manway-sim", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        steps = max(1, round(self.tick_s / c.TIMESTEP_S))
        next_t = time.perf_counter()
        while not self._stop.is_set():
            with self.lock:
                self.twin.step(steps)
            if self.realtime_factor > 0:
                next_t += steps * c.TIMESTEP_S / self.realtime_factor
                delay = next_t - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
                else:
                    next_t = time.perf_counter()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
