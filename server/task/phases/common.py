"""Helpers every phase uses: its component, keyframes, verified moves and waits."""

from __future__ import annotations

import mujoco
import numpy as np

from server.task.context import PhaseContext
from twin.errors import UnavailableError

MOVE_SPEED = 0.5  # fraction of the velocity limits for the phases' joint moves


def component(ctx: PhaseContext, name: str):
    comp = ctx.extras.get("components")
    if comp is None:
        raise UnavailableError(f"{name} not available: no components loaded")
    return comp.get(name)


def keyframe_q(ctx: PhaseContext, key: str) -> np.ndarray:
    with ctx.sim.access() as twin:
        k = mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_KEY, key)
        return twin.model.key_qpos[k][twin.ids.arm_qpos].copy()


def move_and_wait(ctx: PhaseContext, q, speed: float = MOVE_SPEED) -> dict:
    """A verified joint move, then wait (cancellable) until the arm is at rest."""
    ctx.check_cancel()
    res = ctx.motion.move_joints(q, speed)
    ctx.motion.wait_idle(res["duration_s"] + 5.0, ctx.cancel)
    with ctx.sim.access() as twin:
        res["q_reached"] = twin.state().q.tolist()
    return res


def run_verified(ctx: PhaseContext, traj) -> float:
    """Hand a verified trajectory to the twin and wait (cancellable) until it is done."""
    from planning.trajectory import execute

    ctx.check_cancel()
    with ctx.sim.access() as twin:
        ctx.motion._require_idle(twin)
        dur = execute(twin, traj)
    ctx.motion.wait_idle(dur + 5.0, ctx.cancel)
    return dur


def yaw_of(rot: np.ndarray) -> float:
    """The yaw [rad] of a rotation matrix (3, 3) about the world z axis."""
    return float(np.arctan2(rot[1, 0], rot[0, 0]))

