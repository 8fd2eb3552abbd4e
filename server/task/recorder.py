"""The timed trajectory of a run: the twin sampled every ``period_s`` of simulated time
while a phase runs (time, joints, TCP, base), kept phase by phase.

The recorder is a step hook of the simulation loop (called under its lock, so a sample is
one consistent state); the console starts it when a phase starts and takes the samples
when the phase ends, to write them to the run log as one ``trajectory`` event row.
"""

from __future__ import annotations

import threading

import numpy as np

from manway.twin.twin import Twin

PERIOD_S = 0.05  # 20 samples per simulated second
MAX_SAMPLES = 20_000  # per phase: 1000 s of simulated time


class TrajectoryRecorder:
    def __init__(self, period_s: float = PERIOD_S, max_samples: int = MAX_SAMPLES):
        self.period_s, self.max_samples = period_s, max_samples
        self._lock = threading.Lock()
        self._phase: str | None = None
        self._next = 0.0
        self._samples: list[tuple] = []

    def start(self, phase: str) -> None:
        """Record from now on, as samples of ``phase`` (the previous ones are dropped)."""
        with self._lock:
            self._phase, self._next, self._samples = phase, 0.0, []

    def take(self) -> tuple[str | None, list[tuple]]:
        """Stop recording; the phase and its samples ``(t_s, q (6,), tcp_w (3,), base_w (3,))``."""
        with self._lock:
            out = self._phase, self._samples
            self._phase, self._samples = None, []
            return out

    def peek(self) -> tuple[str | None, list[tuple]]:
        """The samples so far of the phase being recorded, which goes on."""
        with self._lock:
            return self._phase, list(self._samples)

    def __call__(self, twin: Twin) -> None:
        if self._phase is None or twin.time < self._next or len(self._samples) >= self.max_samples:
            return
        if not self._samples or twin.time < self._samples[-1][0]:
            self._next = twin.time  # the first sample, or the twin was reset
        self._next += self.period_s
        d = twin.data
        sample = (float(twin.time), d.qpos[twin.ids.arm_qpos].round(6).tolist(),
                  d.site_xpos[twin.ids.tcp].round(5).tolist(), d.qpos[twin.ids.base_qpos].round(5).tolist())
        with self._lock:
            if self._phase is not None:
                self._samples.append(sample)


def to_payload(phase: str, samples: list[tuple], period_s: float) -> dict:
    """The samples as one run-log row (columns: times, joints [rad], TCP in W [m], base in
    W (x [m], y [m], yaw [rad]))."""
    t, q, tcp, base = zip(*samples, strict=True) if samples else ((), (), (), ())
    return {"phase": phase, "period_s": period_s, "t_s": list(t), "q": list(q), "tcp_w_m": list(tcp),
            "base_w": list(base)}


def from_payload(p: dict) -> list[tuple]:
    """The samples of a run-log row written by :func:`to_payload`."""
    return [(t, q, tcp, np.asarray(b, float)) for t, q, tcp, b in zip(p["t_s"], p["q"], p["tcp_w_m"], p["base_w"],
                                                                       strict=True)]
