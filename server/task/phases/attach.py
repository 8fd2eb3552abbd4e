"""ATTACH: measure the dam at the seat, correct it or refuse, lock it within the seating tolerance.

The seat takes a segment within :data:`twin.constants.ATTACH_TOL_M` / ``ATTACH_TOL_DEG``
(3 mm / 1 deg: the dam's seal ring must stay on the nozzle's face and its locking pins
engage; see ``twin/constants.py``). Before releasing, ATTACH measures the dam's pose
against the attach pose from what the console knows, never the twin's truth: the base
localised standing (:mod:`server.task.localise`; fused with INSERT's look where the two
agree, i.e. the base did not move in between), the arm's measured joint angles through
the kinematics, the grasp as PICK measured it at the seal (the located grip face against
the TCP) and the seat where the perceived compartment has it. Beyond half the tolerance (the other
half is the measurement's own uncertainty) it corrects by one small straight joint move
onto the attach pose's IK, verified like every motion, and measures again; a dam still
off, or off by more than :data:`CORRECT_MAX_M` / :data:`CORRECT_MAX_DEG`, is a FAULT that
names the numbers, and nothing is released. The seat's own lock (``Twin.try_attach``, the
truth) decides what *seated* is, with the same tolerance: a lock it refuses is a FAULT
too, the vacuum kept on.
"""

from __future__ import annotations

import numpy as np

from manway.server.task.context import PhaseContext
from manway.server.task.models import AttachResult, Phase, SeatCorrection
from manway.twin import constants as c
from manway.twin.errors import VerificationError

CORRECT_MAX_M, CORRECT_MAX_DEG = 0.015, 3.0  # a correction larger than this is no small move: refuse
CORRECT_SPEED = 0.05  # fraction of the velocity limits for the correction


def grasp_of(ctx: PhaseContext) -> np.ndarray:
    """(3,) the held dam's centre in the tool frame [m] as PICK measured it (nominal without
    a PICK in this run)."""
    from manway.planning import passage as ps

    pick = ctx.results.get(Phase.PICK)
    return ps.NOMINAL_GRASP_M.copy() if pick is None else np.array(pick.grasp_offset_m, float)


def measured_error(base_c: np.ndarray, q: np.ndarray, grasp_m: np.ndarray) -> tuple[float, float]:
    """The dam's error to its attach pose as the console measures it: position [m] of its
    centre and the tool's angle [deg] to the attach orientation, from the joints ``q`` (6,)
    [rad] through the kinematics with the base at ``base_c`` (x, y, yaw in C, as
    localised) and the dam at ``grasp_m`` in the tool frame (PICK's measurement)."""
    from manway.planning import passage as ps

    pts, rot = ps.PassageScene.nominal(tuple(base_c)).points_and_tool_c(np.asarray(q, float))
    return ps.dam_error(pts[0, 2], rot[0], grasp_m)


def _correct(ctx: PhaseContext, comp: np.ndarray, base_w: np.ndarray, base_c: np.ndarray, q: np.ndarray,
             grasp_m: np.ndarray, before: tuple[float, float]) -> SeatCorrection:
    """One straight joint move onto the IK that puts the dam at its attach pose, from
    ``q``, verified with the base as localised (``base_w``) against the perceived
    compartment, then run."""
    from manway.planning import passage as ps
    from manway.planning.ik_numeric import solve_ik_numeric
    from manway.planning.trajectory import verify

    pose = ps.PassageScene.nominal(tuple(base_c)).target_pose_arm(ps.grasp_target_c(grasp_m))
    goal = solve_ik_numeric(pose, q)
    if goal is None:
        raise VerificationError(f"the dam is {before[0] * 1000:.1f} mm / {before[1]:.2f} deg from its attach pose "
                                "and no IK reaches the attach pose from here; nothing released")
    n = max(2, int(np.ceil(np.max(np.abs(goal - q)) / np.deg2rad(0.5))) + 1)
    path = q + np.linspace(0.0, 1.0, n)[:, None] * (goal - q)
    with ctx.motion.exclusive(comp) as checker:
        checker.set_base_pose(*base_w)
        traj = verify(path, checker, speed=CORRECT_SPEED)
    ctx.check_cancel()
    ctx.motion.execute(traj, speed=CORRECT_SPEED, label="seat correction")
    ctx.motion.wait_idle(traj.duration_s + 5.0, ctx.cancel)
    return SeatCorrection(before_m=before[0], before_deg=before[1], duration_s=traj.duration_s, points=len(traj.qs),
                          min_clearance_m=traj.min_clearance_m)


def attach(ctx: PhaseContext) -> AttachResult:
    """Measure the dam at the seat, correct or refuse, lock it within the seating tolerance,
    then release the vacuum (module docstring)."""
    from manway.server.task.localise import fuse, localise

    ctx.check_cancel()
    with ctx.sim.access() as twin:
        if twin.dam_state() != "held":
            raise VerificationError(f"attach needs the dam held by the gripper; it is {twin.dam_state()}")
    comp = ctx.result(Phase.PERCEIVE).compartment_w.array()
    tol_m, tol_deg = c.ATTACH_TOL_M, c.ATTACH_TOL_DEG
    base_w, loc = localise(ctx.sim, comp, ctx.scratch, ctx.cancel)
    ins = ctx.results.get(Phase.INSERT)
    both = None if ins is None or ins.localised is None else fuse(ins.localised, loc, comp)
    if both is not None:  # the base stood where INSERT measured it: one estimate of both looks
        base_w, loc = both
    base_c = loc.pose_c.array()
    grasp = grasp_of(ctx)
    with ctx.sim.access() as twin:
        q = twin.state().q
    est = measured_error(base_c, q, grasp)
    correction = None
    if est[0] > tol_m / 2 or est[1] > tol_deg / 2:
        if est[0] > CORRECT_MAX_M or est[1] > CORRECT_MAX_DEG:
            raise VerificationError(f"the dam is {est[0] * 1000:.1f} mm / {est[1]:.2f} deg from its attach pose as "
                                    f"measured (seating tolerance {tol_m * 1000:.0f} mm / {tol_deg:.0f} deg; a "
                                    f"correction may be {CORRECT_MAX_M * 1000:.0f} mm / {CORRECT_MAX_DEG:.0f} deg); "
                                    "nothing released")
        correction = _correct(ctx, comp, base_w, base_c, q, grasp, est)
        with ctx.sim.access() as twin:
            q = twin.state().q
        est = measured_error(base_c, q, grasp)
        if est[0] > tol_m or est[1] > tol_deg:
            raise VerificationError(f"the dam is {est[0] * 1000:.1f} mm / {est[1]:.2f} deg from its attach pose as "
                                    f"measured after a correction (seating tolerance {tol_m * 1000:.0f} mm / "
                                    f"{tol_deg:.0f} deg); nothing released")
    with ctx.sim.access() as twin:
        res = twin.try_attach()
        if res.locked:
            twin.gripper_off()
    if not res.locked:
        # the record for evaluation keeps the truth beside the estimate (the run log's event)
        ctx.emit("attach_missed", estimated_error_m=est[0], estimated_error_deg=est[1],
                 true_error_m=res.position_error_m, true_error_deg=res.angle_error_deg)
        raise VerificationError(f"the seat did not take the dam: measured {est[0] * 1000:.1f} mm / {est[1]:.2f} deg "
                                f"from its attach pose, but the seat's lock (tolerance {tol_m * 1000:.0f} mm / "
                                f"{tol_deg:.0f} deg) did not engage; the vacuum stays on")
    out = AttachResult(locked=res.locked, position_error_m=res.position_error_m, angle_error_deg=res.angle_error_deg,
                       estimated_error_m=est[0], estimated_error_deg=est[1], tolerance_m=tol_m, tolerance_deg=tol_deg,
                       correction=correction, localised=loc)
    ctx.emit("attached", **out.model_dump(exclude={"phase", "wall_s", "localised", "correction"}))
    return out
