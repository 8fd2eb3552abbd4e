"""PICK: take the dam off its stand with the suction gripper (the ``pick`` component).

:func:`planning.pick.plan_pick`, executed segment by segment, the vacuum on before the
descent, the seal and the hold checked.
"""

from __future__ import annotations

from server.task.context import PhaseContext
from server.task.models import Phase, PickResult, PickSegments
from server.task.phases.common import calibrated_frame, component, move_and_wait, run_verified
from twin.errors import VerificationError


def pick(ctx: PhaseContext) -> PickResult:
    """Take the dam off its stand with the suction gripper."""
    return component(ctx, "pick")(ctx)


class Pick:
    """PICK: :func:`planning.pick.plan_pick` (approach, descent onto the grip face, lift,
    carry to the policy's start pose, every segment verified), executed segment by segment
    with the vacuum switched on before the descent; the seal and the hold are checked."""

    def __init__(self):
        from planning import passage, pick

        self.pick, self.home = pick, passage.HOME_Q

    def __call__(self, ctx: PhaseContext) -> PickResult:
        from twin.transforms import planar

        comp = ctx.result(Phase.PERCEIVE).compartment_w.array()
        expected = self.pick.nominal_face_w(planar(*comp))
        m = ctx.motion
        # look down at the stand from above, and locate the dam where it actually lies
        with ctx.sim.access() as twin:
            t_world_arm = twin.arm_base_transform()
            q_now = twin.state().q_ref
        move_and_wait(ctx, self.pick.look_configuration(t_world_arm, expected, q_now, flip=True))
        face = self.pick.locate_dam(calibrated_frame(ctx).point_cloud("world"), expected)
        offset = face[:3, 3] - expected[:3, 3]
        with m.exclusive(ctx.compartment_w) as checker:
            with ctx.sim.access() as twin:
                t_world_arm = twin.arm_base_transform()
                q0 = twin.state().q_ref
            plan = self.pick.plan_pick(checker, t_world_arm, face, q0, self.home, m.margin_m, flips=(True, False))
        run_verified(ctx, plan.approach)
        with ctx.sim.access() as twin:
            twin.gripper_on()
        run_verified(ctx, plan.descend)
        with ctx.sim.access() as twin:
            ok, gap, tilt = twin.seal_check()
            sealed = twin.state().sealed
        if not sealed:
            raise VerificationError(f"no seal on the dam's grip face (worst cup gap {gap * 1000:.1f} mm, "
                                    f"tilt {tilt:.1f} deg)")
        ctx.emit("sealed", gap_m=gap, tilt_deg=tilt)
        run_verified(ctx, plan.lift)
        run_verified(ctx, plan.carry)
        with ctx.sim.access() as twin:
            state = twin.dam_state()
        if state != "held":
            raise VerificationError(f"the dam was lost during the lift or carry; it is {state}")
        summary = plan.summary()
        return PickResult(segments=PickSegments(**summary["segments"]), grip_tcp_w=tuple(summary["grip_tcp_w"]),
                          seal_gap_m=gap, seal_tilt_deg=tilt, dam_state=state,
                          dam_located_offset_m=tuple(offset.round(4).tolist()))

