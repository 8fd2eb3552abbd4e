"""A phase table whose every phase is a real verified joint move of the twin: the task
machine's rules (transitions, e-stops, holds, restarts) tested whatever the phases do."""

from server.task.machine import PHASES
from server.task.phases.common import move_and_wait
from tests.server.conftest import HOME_Q

SPEED = {}  # phase -> fraction of the velocity limits (slow where a test e-stops)


def sweep(phase):
    def handler(ctx):
        """A real phase: a verified joint move away from home and back."""
        q = list(HOME_Q)
        q[0] = 0.25
        out = move_and_wait(ctx, q, speed=SPEED.get(phase, 1.0))
        back = move_and_wait(ctx, HOME_Q, speed=SPEED.get(phase, 1.0))
        return {"reached": back["q_reached"], "verified_samples": out["verification"]["samples"]}
    return handler


SWEEP = {p: sweep(p) for p in PHASES}
