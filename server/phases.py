"""The phase handlers of the task, one function per phase, registered in ``HANDLERS``.

A handler uses only real components: the twin through the loop, verified motion, and the
trained models and planners that :mod:`server.components` finds installed. A phase whose
component is missing raises UnavailableError with the reason, so the task ends in FAULT
saying what is missing; nothing is ever filled in with a canned result.
"""

from __future__ import annotations

import mujoco
import numpy as np

from server.task import PhaseContext
from twin.errors import UnavailableError, VerificationError

MOVE_SPEED = 0.5  # fraction of the velocity limits for the phases' joint moves


def _component(ctx: PhaseContext, name: str):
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


def perceive(ctx: PhaseContext) -> dict:
    """Estimate the compartment pose from the D435i (pose and confidence)."""
    return _component(ctx, "perception")(ctx)


def plan_base(ctx: PhaseContext) -> dict:
    """Choose the base pose b_opt from the inverse reachability map."""
    return _component(ctx, "base_placement")(ctx)


def navigate(ctx: PhaseContext) -> dict:
    """Drive the base to b_opt; report the navigation error."""
    return _component(ctx, "navigation")(ctx)


def pick(ctx: PhaseContext) -> dict:
    """Take the dam off its stand with the suction gripper."""
    return _component(ctx, "pick")(ctx)


def insert(ctx: PhaseContext) -> dict:
    """Carry the dam through the man-way to the attach pose (the policy), verified."""
    return _component(ctx, "policy")(ctx)


def attach(ctx: PhaseContext) -> dict:
    """Lock the dam to the nozzle seat if it is within tolerance, then release the vacuum."""
    ctx.check_cancel()
    with ctx.sim.access() as twin:
        if twin.dam_state() != "held":
            raise VerificationError(f"attach needs the dam held by the gripper; it is {twin.dam_state()}")
        res = twin.try_attach()
        if res.locked:
            twin.gripper_off()
    out = {"locked": res.locked, "position_error_m": res.position_error_m, "angle_error_deg": res.angle_error_deg}
    if not res.locked:
        raise VerificationError(f"attach check failed: {res.position_error_m * 1000:.1f} mm / "
                                f"{res.angle_error_deg:.2f} deg from the attach pose (tolerance 10 mm / 3 deg)")
    ctx.emit("attached", **out)
    return out


LEAVE_M = 0.03  # TCP travel off the released dam's face checked without the dam (the cups touch it)


def retract(ctx: PhaseContext) -> dict:
    """Back out along the inserted path (reversed and verified again: its first
    ``LEAVE_M`` of TCP travel with the released dam left out of the query and no margin,
    as the cups start on its face; the rest with the full margin), then to the home pose."""
    from planning.trajectory import verify
    from server.components import run_verified
    from twin.kinematics import tcp_pose

    ctx.check_cancel()
    out: dict = {}
    path = ctx.results.get("INSERT", {}).get("trajectory_q")
    if path:
        m = ctx.motion
        with ctx.sim.access() as twin:
            rev = np.array([twin.state().q_ref, *path[::-1][1:]])
        tcp = tcp_pose(rev)[:, :3, 3]
        near = np.linalg.norm(tcp - tcp[0], axis=1) < LEAVE_M
        k = max(1, int(np.argmin(near)) if not near.all() else len(rev) - 1)
        with m._lock:
            with ctx.sim.access() as twin:
                m.checker.sync(twin.model, twin.data)
            m.checker.ignore_free_dam(True)
            try:
                leave = verify(rev[: k + 1], m.checker, 0.0, MOVE_SPEED)
            finally:
                m.checker.ignore_free_dam(False)
            back = verify(rev[k:], m.checker, m.checker.margin_m, MOVE_SPEED) if k < len(rev) - 1 else None
        run_verified(ctx, leave)
        if back is not None:
            run_verified(ctx, back)
        out["reversed"] = {"points": len(rev), "leave_points": k + 1,
                           "min_clearance_m": None if back is None else back.min_clearance_m}
    out["home"] = move_and_wait(ctx, keyframe_q(ctx, "home"))
    return out


HANDLERS = {
    "PERCEIVE": perceive,
    "PLAN_BASE": plan_base,
    "NAVIGATE": navigate,
    "PICK": pick,
    "INSERT": insert,
    "ATTACH": attach,
    "RETRACT": retract,
}
