"""A phase table whose every phase is a real verified joint move of the twin: the task
machine's rules (transitions, e-stops, holds, restarts) tested whatever the phases do.

Each phase answers with its own result model (the machine refuses anything else), filled
from the real move and the twin's own truth: the compartment where the twin has it, the
base where it stands. The components themselves are tested in their own modules.
"""

import numpy as np

from manway.server.task.localise import estimate
from manway.server.task.models import (
    PHASES,
    AttachResult,
    ErrorRates,
    Frame,
    InsertResult,
    IrmStats,
    NavigateResult,
    PassageVerification,
    PerceiveResult,
    Phase,
    PickResult,
    PickSegments,
    PlanBaseResult,
    Pose,
    RetractResult,
    Segment,
    in_c,
    world,
)
from manway.server.task.phases.common import move_and_wait
from manway.twin.transforms import planar_of
from tests.server.conftest import HOME_Q

SPEED = {}  # phase -> fraction of the velocity limits (slow where a test e-stops)
NO_ERROR = ErrorRates(translation_pct=0.0, orientation_pct=0.0)


def perceived_as_truth(twin) -> PerceiveResult:
    """PERCEIVE's result with the twin's own compartment pose (no perception run)."""
    t = twin.compartment_transform()
    return PerceiveResult(method="icp", compartment_w=world(planar_of(t)), pose_w=Pose.of(Frame.WORLD, t),
                          fitness=1.0, rmse_m=0.0, timing_ms={}, frames=1, fused_frames=0, rejected=[],
                          error_vs_twin_m=0.0, yaw_error_vs_twin_deg=0.0, error_rate_pct=NO_ERROR)


def _result(phase: Phase, twin, out, back):
    base, t_c = twin.base_pose(), twin.compartment_transform()
    seg = Segment(duration_s=out.duration_s, points=out.verification.samples, min_clearance_m=0.0)
    if phase == Phase.PERCEIVE:
        return perceived_as_truth(twin)
    if phase == Phase.PLAN_BASE:
        from manway.planning.irm import base_in_compartment

        stats = IrmStats(cells=0, yaw_samples=0, poses_evaluated=0, reachable_poses=0, ik_solutions=0,
                         feasible_poses=0, best_count=0, collision_checked_poses=0, collision_checks=0,
                         inferred_poses=0, levels=0, seconds_reach=0, seconds_collision=0, seconds_search=0, seconds=0)
        return PlanBaseResult(b_opt_c=in_c(base_in_compartment(planar_of(t_c), base)), p_star_w=world(base),
                              feasibility=1.0, robust_feasibility=1.0, q_opt=back.q_reached, cached=True, stats=stats)
    if phase == Phase.NAVIGATE:
        here = world(base)
        return NavigateResult(goal_w=here, final_pose_w=here, estimate_w=here, translation_error_m=0.0,
                              yaw_error_deg=0.0, sim_s=out.duration_s, corrections=0, path_length_m=0.0, contacts=0,
                              error_rate_pct=NO_ERROR, localised=estimate(np.array([base]), np.zeros(3),
                                                                          planar_of(t_c), 0.0)[1])
    if phase == Phase.PICK:
        return PickResult(segments=PickSegments(approach=seg, descend=seg, lift=seg, carry=seg),
                          grip_tcp_w=tuple(twin.tcp_pose()[0]), seal_gap_m=0.0, seal_tilt_deg=0.0,
                          dam_state=twin.dam_state(), dam_located_offset_m=(0.0, 0.0, 0.0))
    if phase == Phase.INSERT:
        ver = PassageVerification(collision_free=True, margin_m=0.01, min_clearance_m=0.01,
                                  points=out.verification.samples, path_length_rad=0.5)
        return InsertResult(policy="sweep", target_c=(0.0, 0.0, 0.0), planning_s=0.0, policy_distance_m=0.0,
                            passed_waypoint=False, method_used="policy", final_approach=False,
                            duration_s=out.duration_s, verification=ver,
                            planned_tcp_error_m=0.0, trajectory_q=[out.q_start, out.q_goal, back.q_goal],
                            base_before_c=in_c(base), replaced_base=None, attach_error_m=0.0, attach_error_deg=0.0)
    if phase == Phase.ATTACH:
        return AttachResult(locked=False, position_error_m=0.0, angle_error_deg=0.0)
    return RetractResult(reversed=None, home=back)


def sweep(phase: Phase):
    def handler(ctx):
        """A real phase: a verified joint move away from home and back."""
        q = list(HOME_Q)
        q[0] = 0.25
        out = move_and_wait(ctx, q, speed=SPEED.get(phase, 1.0))
        back = move_and_wait(ctx, HOME_Q, speed=SPEED.get(phase, 1.0))
        with ctx.sim.access() as twin:
            return _result(phase, twin, out, back)
    return handler


SWEEP = {p: sweep(p) for p in PHASES}
