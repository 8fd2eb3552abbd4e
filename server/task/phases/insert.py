"""INSERT: carry the dam through the man-way to the attach pose (the ``policy`` component).

The trained passage policy, its path verified by :func:`planning.trajectory.verify`
against the live scene, then executed; also behind ``POST /api/policy/execute``.
"""

from __future__ import annotations

import threading

import numpy as np

from server.task.context import PhaseContext
from server.task.models import (
    BaseReplacement,
    InsertResult,
    PassageResult,
    PassageVerification,
    Phase,
    in_c,
)
from server.task.phases.common import component
from twin.errors import NotFoundError
from twin.transforms import planar_error, planar_of


def insert(ctx: PhaseContext) -> InsertResult:
    """Carry the dam through the man-way to the attach pose (the policy), verified."""
    return component(ctx, "policy")(ctx)


# The policy's path is a chain of small steps whose direction changes from frame to frame;
# timed at half the velocity limits, those turns asked the wrist for more than its 50 N m and
# the arm fell 1 rad behind its reference (seen in a campaign). A quarter keeps it in hand.
INSERT_SPEED = 0.25


class Policy:
    """The trained passage policy (:class:`planning.ppo_planner.PolicyPlanner`): a joint
    path from home through the man-way to a target, verified by
    :func:`planning.trajectory.verify` against the live scene, then executed. The policy
    was trained for one scene (the nominal compartment, the base at
    ``planning.passage.BASE_POSE_C``), so it runs only there."""

    BASE_TOL_M, BASE_TOL_DEG, HOME_TOL_RAD = 0.02, 1.0, 0.01

    def __init__(self, names=("ppo_waypoint", "ppo_waypoint_paper")):
        from planning import passage, trajectory
        from planning.ppo_planner import PolicyPlanner
        from planning.train_policy import POLICY_DIR, load_policy

        have = [n for n in names if (POLICY_DIR / f"{n}.pt").exists()]
        if not have:
            raise FileNotFoundError(f"none of {list(names)} in {POLICY_DIR.name}/ (manway train policy)")
        self.name = have[0]
        policy, cfg = load_policy(self.name)
        self.planner = PolicyPlanner(policy, cfg)
        self.passage, self.trajectory = passage, trajectory
        self.base_pose_c = np.array(passage.BASE_POSE_C)  # where the policy was trained to stand, in C
        self._lock = threading.Lock()

    def base_in_c(self, twin, compartment_w=None) -> np.ndarray:
        """The base pose (x, y, yaw) in C, by ``compartment_w`` (perceived, x, y, yaw in W)
        or, for a manual command, the twin's compartment pose."""
        from planning.irm import base_in_compartment

        if compartment_w is None:
            compartment_w = planar_of(twin.compartment_transform())
        return base_in_compartment(compartment_w, twin.base_pose())

    def _check_scene(self, twin, compartment_w=None) -> None:
        from twin.errors import StateError

        want = self.base_pose_c
        base = self.base_in_c(twin, compartment_w)
        d, dyaw = planar_error(base, want)
        if d > self.BASE_TOL_M or dyaw > self.BASE_TOL_DEG:
            raise StateError(f"the policy {self.name} needs the base at {np.round(want, 3).tolist()} in C within "
                             f"{self.BASE_TOL_M * 100:.0f} cm / {self.BASE_TOL_DEG:.0f} deg; it is at "
                             f"{np.round(base, 3).tolist()} ({d * 100:.1f} cm, {dyaw:.1f} deg off)")
        q = twin.state().q_ref
        if np.max(np.abs(q - self.passage.HOME_Q)) > self.HOME_TOL_RAD:
            raise StateError("the policy starts from the home pose; move the arm home first")

    def _replace_base(self, ctx: PhaseContext, comp, before: np.ndarray, want: np.ndarray) -> BaseReplacement:
        """Turn in place to the wanted yaw, then drive along the heading to the wanted
        position (both verified moves); a held twist v for T s covers v T."""
        from twin.transforms import wrap_angle

        m = ctx.motion
        dyaw = float(wrap_angle(want[2] - before[2]))
        if abs(dyaw) > 1e-3:
            w = 0.2 * np.sign(dyaw)
            m.move_base(0.0, w, abs(dyaw) / 0.2, compartment_w=comp)
            m.wait_idle(30.0, ctx.cancel)
        with ctx.sim.access() as twin:
            now = self.base_in_c(twin, comp)
        d = want[:2] - now[:2]
        along = float(d @ np.array([np.cos(now[2]), np.sin(now[2])]))
        if abs(along) > 1e-3:
            v = 0.1 * np.sign(along)
            m.move_base(v, 0.0, abs(along) / 0.1, compartment_w=comp)
            m.wait_idle(30.0, ctx.cancel)
        with ctx.sim.access() as twin:
            after = self.base_in_c(twin, comp)
        return BaseReplacement(from_c=in_c(before), to_c=in_c(after), turn_deg=float(np.degrees(dyaw)), drive_m=along)

    def execute(self, motion, target_c=None, speed: float = INSERT_SPEED, compartment_w=None) -> PassageResult:
        """Plan, verify and start the passage to ``target_c`` (3,) [m] in C (default: the
        attach target); returns the plan, its verification and the trajectory."""
        from twin.errors import PlanningError

        target = np.asarray(self.passage.TARGET_SITE_C if target_c is None else target_c, float)
        with motion.exclusive(compartment_w) as checker:
            with motion.sim.access() as twin:
                self._check_scene(twin, compartment_w)
                q0 = twin.state().q_ref
            with self._lock:
                plan = self.planner.plan(target)
            if plan.collided or plan.policy_distance_m > 0.10:
                raise PlanningError(f"the policy did not reach the target: closest "
                                    f"{plan.policy_distance_m * 1000:.0f} mm{', collided' if plan.collided else ''}")
            path = plan.path.copy()
            path[0] = q0  # the same pose within HOME_TOL_RAD: start exactly where the arm is
            traj = self.trajectory.verify(path, checker, speed=speed)
        motion.execute(traj, q_start=q0)
        tcp_end = self.passage.PassageScene.nominal().tcp_c(traj.qs[-1:])[0]
        return PassageResult(
            policy=self.name, target_c=tuple(target.tolist()), planning_s=plan.planning_s,
            policy_distance_m=plan.policy_distance_m, passed_waypoint=plan.passed_waypoint,
            final_approach=plan.approach, duration_s=traj.duration_s,
            verification=PassageVerification(collision_free=True,  # verify raises on any point within the margin
                                             margin_m=traj.margin_m, min_clearance_m=traj.min_clearance_m,
                                             points=len(traj.qs), path_length_rad=traj.path_length_rad),
            planned_tcp_error_m=float(np.linalg.norm(tcp_end - target)),
            trajectory_q=traj.qs[:: max(1, len(traj.qs) // 50)].tolist() + [traj.qs[-1].tolist()])

    def __call__(self, ctx: PhaseContext) -> InsertResult:
        """INSERT with the dam held. The policy was trained with the base at
        ``BASE_POSE_C`` (the IRM's b_opt, where NAVIGATE puts it); if the base stands
        elsewhere (it drifts a few mm and up to ~1 deg while the arm moves), it is first
        re-placed there by verified twist moves (turn in place, then straight along the
        heading; by the perceived compartment pose), then the passage is planned, verified
        and run."""
        comp = ctx.result(Phase.PERCEIVE).compartment_w.array()
        with ctx.sim.access() as twin:
            if twin.dam_state() != "held":
                raise NotFoundError(f"INSERT needs the dam held by the gripper; it is {twin.dam_state()}")
            before = self.base_in_c(twin, comp)
        want = self.base_pose_c
        off = planar_error(before, want)
        replaced = None
        with ctx.watching_manway():  # the guard looks through the opening until the passage ends
            if off.translation_m > self.BASE_TOL_M / 2 or off.yaw_deg > self.BASE_TOL_DEG / 2:
                replaced = self._replace_base(ctx, comp, before, want)
            passage = self.execute(ctx.motion, compartment_w=comp)
            ctx.motion.wait_idle(passage.duration_s + 5.0, ctx.cancel)
        with ctx.sim.access() as twin:
            err_m, err_deg = twin.attach_error()
        return InsertResult(**dict(passage), base_before_c=in_c(before), replaced_base=replaced,
                            attach_error_m=err_m, attach_error_deg=err_deg)

