"""PICK: take the dam off its stand with the suction gripper (the ``pick`` component).

:func:`planning.pick.plan_pick`, executed segment by segment, the vacuum on before the
descent, the seal and the hold checked. Resumed after a stop with the dam already held,
it goes on along what is left of its lift and carry (verified again); with the dam still on
its stand, it starts over from where the arm is. :meth:`Pick.put_back` is the way back: the
held dam onto its stand, the vacuum off, the arm home (:func:`planning.pick.plan_place`).
"""

from __future__ import annotations

import numpy as np

from manway.server.task.context import PhaseContext
from manway.server.task.models import Phase, PickResult, PickSegments, Resumed
from manway.server.task.paths import Leg, remaining
from manway.server.task.phases.common import (
    MOVE_SPEED,
    calibrated_frame,
    component,
    keyframe_q,
    move_and_wait,
    run_verified,
)
from manway.twin import constants as c
from manway.twin.errors import PlanningError, StateError, VerificationError

SETTLE_S = 0.3  # simulated time the released dam is given to settle on its stand


def job_stand(ctx: PhaseContext) -> tuple:
    """The stand this run's job picks from, ``((x, y) in C [m], size [m])``: its site's
    stand nearest the job's man-way (:func:`twin.assets_gen.job_stand_c`; the testbed's
    without a site), the one the scene puts the dam on."""
    from manway.twin.assets_gen import job_stands_c

    return job_stands_c(ctx.sim.twin.site)[0]


def pick(ctx: PhaseContext) -> PickResult:
    """Take the dam off its stand with the suction gripper."""
    return component(ctx, "pick")(ctx)


def grasp_offset(face_w: np.ndarray, tcp_w: np.ndarray, tcp_quat_wxyz: np.ndarray) -> np.ndarray:
    """(3,) the held dam's centre in the tool frame [m], measured at the seal: the grip face
    as the camera located it (``face_w`` 4 x 4, its top face) against the TCP (``tcp_w``
    (3,) [m], ``tcp_quat_wxyz``). The cups seal anywhere within 4 mm of the face, so the dam
    hangs up to that much further along the tool axis than the nominal ``h / 2``; INSERT
    aims the dam, not the TCP, and ATTACH measures the dam with it."""
    from manway.twin.transforms import quat_to_mat

    centre = face_w[:3, 3] - face_w[:3, 2] * (c.DAM_SIZE_M[2] / 2)
    return quat_to_mat(np.asarray(tcp_quat_wxyz, float)).T @ (centre - np.asarray(tcp_w, float))


class Pick:
    """PICK: :func:`planning.pick.plan_pick` (approach, descent onto the grip face, lift,
    carry to the policy's start pose, every segment verified), executed segment by segment
    with the vacuum switched on before the descent; the seal and the hold are checked."""

    def __init__(self):
        from manway.planning import passage, pick

        self.pick, self.home = pick, passage.HOME_Q

    def __call__(self, ctx: PhaseContext) -> PickResult:
        with ctx.sim.access() as twin:
            dam = twin.dam_state()
        if dam == "held":
            return self._resume_held(ctx)
        if dam != "on_stand":
            raise VerificationError(f"PICK needs the dam on its stand; it is {dam}")
        return self._pick(ctx)

    def _pick(self, ctx: PhaseContext) -> PickResult:
        from manway.twin.transforms import planar

        comp = ctx.result(Phase.PERCEIVE).compartment_w.array()
        expected = self.pick.nominal_face_w(planar(*comp), job_stand(ctx))
        m, p = ctx.motion, self.pick
        with ctx.sim.access() as twin:
            if twin.vacuum_on:  # left on by an interrupted descent that made no seal
                twin.gripper_off()
            t_world_arm = twin.arm_base_transform()
            q_now = twin.state().q_ref
        # look down at the stand from above, and locate the dam where it actually lies: the
        # flipped branch first (the testbed's); where its joint move is refused (a stand on the
        # other side of the man-way, two_42cm_thin's cold one: link 4 meets the camera's case
        # on the way), the other branch, each move verified before anything moves
        refused = []
        for flip in (True, False):
            try:
                move_and_wait(ctx, p.look_configuration(t_world_arm, expected, q_now, flip=flip))
                break
            except (PlanningError, VerificationError) as e:
                refused.append(f"{'flipped' if flip else 'straight'}: {e}")
        else:
            raise VerificationError(f"no verified move to look at the stand ({'; '.join(refused)})")
        frame = calibrated_frame(ctx)
        face = p.locate_dam(frame.point_cloud("world"), expected, frame.t_world_depth, frame.k_depth)
        offset = face[:3, 3] - expected[:3, 3]
        with m.exclusive(ctx.compartment_w) as checker:
            with ctx.sim.access() as twin:
                t_world_arm = twin.arm_base_transform()
                q0 = twin.state().q_ref
            plan = p.plan_pick(checker, t_world_arm, face, q0, self.home, m.margin_m, flips=(True, False))
        summary = plan.summary()
        ctx.scratch["pick_plan"] = plan
        ctx.scratch["pick_out"] = {"segments": PickSegments(**summary["segments"]),
                                   "grip_tcp_w": tuple(summary["grip_tcp_w"]),
                                   "dam_located_offset_m": tuple(offset.round(4).tolist())}
        run_verified(ctx, plan.approach, p.APPROACH_SPEED, label="approach")
        with ctx.sim.access() as twin:
            twin.gripper_on()
        run_verified(ctx, plan.descend, p.DESCENT_SPEED, ignore_free_dam=True, label="descent")
        with ctx.sim.access() as twin:
            ok, gap, tilt = twin.seal_check()
            sealed = twin.state().sealed
        if not sealed:
            raise VerificationError(f"no seal on the dam's grip face (worst cup gap {gap * 1000:.1f} mm, "
                                    f"tilt {tilt:.1f} deg)")
        ctx.emit("sealed", gap_m=gap, tilt_deg=tilt)
        with ctx.sim.access() as twin:
            tcp_p, tcp_q = twin.tcp_pose()  # the arm's joints through the kinematics, at the seal
        ctx.scratch["pick_out"].update(seal_gap_m=gap, seal_tilt_deg=tilt,
                                       grasp_offset_m=tuple(grasp_offset(face, tcp_p, tcp_q).round(5).tolist()))
        run_verified(ctx, plan.lift, p.DESCENT_SPEED * 3, label="lift")
        run_verified(ctx, plan.carry, p.APPROACH_SPEED, label="carry")
        return self._held_result(ctx)

    def _resume_held(self, ctx: PhaseContext) -> PickResult:
        """The dam is held already (a stop came after the seal): the rest of the lift and
        the carry from where the arm stands, verified again."""
        plan = ctx.scratch.get("pick_plan")
        if plan is None or "seal_gap_m" not in ctx.scratch.get("pick_out", {}):
            raise StateError("the dam is already held, by no pick of this run; put it back on its stand first")
        p = self.pick
        legs = [Leg(plan.lift.qs, plan.lift.margin_m, p.DESCENT_SPEED * 3, label="lift"),
                Leg(plan.carry.qs, plan.carry.margin_m, p.APPROACH_SPEED, label="carry")]
        with ctx.sim.access() as twin:
            q = twin.state().q
        ctx.check_cancel()
        ran = ctx.motion.run_legs(remaining(legs, q), ctx.cancel, ctx.compartment_w)
        return self._held_result(ctx, Resumed(legs=ran["legs"], points=ran["points"], duration_s=ran["duration_s"],
                                              min_clearance_m=ran["min_clearance_m"]))

    def _held_result(self, ctx: PhaseContext, resumed: Resumed | None = None) -> PickResult:
        with ctx.sim.access() as twin:
            state = twin.dam_state()
        if state != "held":
            raise VerificationError(f"the dam was lost during the lift or carry; it is {state}")
        return PickResult(**ctx.scratch["pick_out"], dam_state=state, resumed=resumed)

    def put_back(self, ctx: PhaseContext) -> dict:
        """Put the held dam back on its stand (by the perceived compartment), release it,
        check it lies there, and take the arm home the way the carry came; every segment
        verified before it moves. Raises PlanningError or VerificationError (nothing
        moved) when no verified way exists."""
        from manway.twin.transforms import make_transform, planar

        comp = ctx.result(Phase.PERCEIVE).compartment_w.array()
        m, p = ctx.motion, self.pick
        with m.exclusive(comp) as checker:
            with ctx.sim.access() as twin:
                if twin.dam_state() != "held":
                    raise StateError(f"putting the dam back needs it held by the gripper; it is {twin.dam_state()}")
                t_world_arm = twin.arm_base_transform()
                q0 = twin.state().q_ref
                tcp = make_transform(*twin.tcp_pose())
                dam = np.eye(4)
                dam[:3, :3] = twin.data.xmat[twin.ids.dam_body].reshape(3, 3)
                dam[:3, 3] = twin.data.xpos[twin.ids.dam_body]
            plan = p.plan_place(checker, t_world_arm, planar(*comp), np.linalg.inv(tcp) @ dam, q0, m.margin_m,
                                stand=job_stand(ctx))
        with ctx.sim.access() as twin:
            t0 = twin.time
        if plan.carry is not None:
            run_verified(ctx, plan.carry, p.APPROACH_SPEED, label="carry to the stand")
        if plan.lower is not None:
            run_verified(ctx, plan.lower, p.DESCENT_SPEED * 3, label="lower onto the stand")
        with ctx.sim.access() as twin:
            twin.gripper_off()
            t_rel = twin.time
        ctx.sim.wait_until(lambda t: t.time - t_rel >= SETTLE_S, SETTLE_S + 1.0, ctx.cancel)
        with ctx.sim.access() as twin:
            state = twin.dam_state()
        if state != "on_stand":
            raise VerificationError(f"the released dam does not lie on its stand; it is {state}")
        ctx.emit("dam_on_stand")
        # off the dam's face (the cups start on it: the free dam left out, no margin), up to
        # the pre-grasp height, back from the wall and home the way the carry came
        near = int(np.sum(plan.up_heights_m < 0.03))
        home = keyframe_q(ctx, "home")
        legs = [Leg(plan.up[: near + 1], 0.0, p.DESCENT_SPEED * 3, ignore_free_dam=True, label="off the dam"),
                Leg(plan.up[near:], m.margin_m, p.DESCENT_SPEED * 3, label="raise"),
                Leg(np.array([plan.up[-1], plan.high, plan.back, home]), m.margin_m, MOVE_SPEED, label="home")]
        ran = m.run_legs(legs, ctx.cancel, comp)
        with ctx.sim.access() as twin:
            took = twin.time - t0
        return {"dam_state": state, "sim_s": took, **ran}
