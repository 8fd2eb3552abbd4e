"""INSERT: carry the dam through the man-way to the attach pose (the ``policy`` component).

The trained passage policy, its path verified by :func:`planning.trajectory.verify`
against the live scene, then executed; also behind ``POST /api/policy/execute``. The
operator's hold *before INSERT* comes after the verification, so the decision is made on
the verified path (its minimum clearance and duration). Resumed after a stop mid-passage,
the phase goes on along the rest of the same verified path from where the arm stands
(verified again); from the home pose it plans afresh.
"""

from __future__ import annotations

import threading

import numpy as np

from manway.server.task.context import PhaseContext
from manway.server.task.models import (
    BaseReplacement,
    FallbackTry,
    InsertResult,
    PassageResult,
    PassageVerification,
    Phase,
    in_c,
)
from manway.server.task.phases.common import component
from manway.twin.errors import NotFoundError
from manway.twin.transforms import planar_error, planar_of


def insert(ctx: PhaseContext) -> InsertResult:
    """Carry the dam through the man-way to the attach pose (the policy), verified."""
    return component(ctx, "policy")(ctx)


insert.holds_inside = ("before INSERT",)  # the machine does not hold before it: the phase does


# The policy's path is a chain of small steps whose direction changes from frame to frame;
# timed at half the velocity limits, those turns asked the wrist for more than its 50 N m and
# the arm fell 1 rad behind its reference (seen in a campaign). A quarter keeps it in hand.
INSERT_SPEED = 0.25
LOOK_BACKOFF_M = 0.25  # the look before the passage: the tool backed off along its axis [m] (Policy._look)


class Policy:
    """The trained passage policy (:class:`planning.ppo_planner.PolicyPlanner`): a joint
    path from home through the man-way to a target, by the policy alone where it reaches
    (else its verified fallbacks, :func:`planning.passage_motion.plan_passage_motion`;
    ``method_used`` says which), verified by
    :func:`planning.trajectory.verify` against the live scene, then executed. The policy
    was trained for one scene (the nominal compartment, the base at
    ``planning.passage.BASE_POSE_C``), so it runs only there."""

    BASE_TOL_M, BASE_TOL_DEG, HOME_TOL_RAD = 0.02, 1.0, 0.01

    # the goal-relative policy settles on the target; INSERT lets it run to 3 mm / 1 deg (its
    # best frame within the task's 10 mm / 3 deg otherwise), as the seat lock has 10 mm / 3 deg
    STOP_M, STOP_DEG = 0.003, 1.0

    def __init__(self, names=("passage_dagger", "ppo_waypoint", "ppo_waypoint_paper")):
        from manway.planning import passage, trajectory
        from manway.planning.ppo_planner import PolicyPlanner
        from manway.planning.train_policy import POLICY_DIR, load_policy

        have = [n for n in names if (POLICY_DIR / f"{n}.pt").exists()]
        if not have:
            raise FileNotFoundError(f"none of {list(names)} in {POLICY_DIR.name}/ (manway train policy)")
        self.name = have[0]
        policy, cfg = load_policy(self.name)
        stop = dict(stop_radius_m=self.STOP_M, stop_angle_deg=self.STOP_DEG) if cfg.observation == "goal" else {}
        self.planner = PolicyPlanner(policy, cfg, **stop)
        self.passage, self.trajectory = passage, trajectory
        self.base_pose_c = np.array(passage.BASE_POSE_C)  # where the policy was trained to stand, in C
        self._lock = threading.Lock()

    def base_in_c(self, twin, compartment_w=None) -> np.ndarray:
        """The base pose (x, y, yaw) in C, by ``compartment_w`` (perceived, x, y, yaw in W)
        or, for a manual command, the twin's compartment pose."""
        from manway.planning.irm import base_in_compartment

        if compartment_w is None:
            compartment_w = planar_of(twin.compartment_transform())
        return base_in_compartment(compartment_w, twin.base_pose())

    def _check_scene(self, twin, compartment_w=None) -> None:
        from manway.twin.errors import StateError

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
        from manway.twin.transforms import wrap_angle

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

    def _look(self, ctx: PhaseContext, comp) -> None:
        """Back the tool off :data:`LOOK_BACKOFF_M` along its axis and return home (verified
        joint moves), so that the man-way guard looks through the whole opening from beyond
        the D435i's 0.3 m minimum depth before the passage: at home the opening is 0.3 m
        away, and the learned passage enters it within about 1 s."""
        from manway.planning.ik_numeric import solve_ik_numeric
        from manway.twin.errors import PlanningError
        from manway.twin.kinematics import tcp_pose

        with ctx.sim.access() as twin:
            q_home = twin.state().q_ref
        pose = tcp_pose(q_home)[0]
        pose[:3, 3] -= pose[:3, 2] * LOOK_BACKOFF_M
        q_look = solve_ik_numeric(pose, q_home)
        if q_look is None:
            raise PlanningError(f"no IK for the look pose {LOOK_BACKOFF_M} m behind the home pose")
        for q in (q_look, q_home):
            ctx.motion.move_joints(q, INSERT_SPEED, compartment_w=comp)
            ctx.motion.wait_idle(30.0, ctx.cancel)

    def execute(self, motion, target_c=None, speed: float = INSERT_SPEED, compartment_w=None) -> PassageResult:
        """Plan, verify and start the passage to ``target_c`` (3,) [m] in C (default: the
        attach target); returns the plan, its verification and the trajectory."""
        traj, out = self.plan(motion, target_c, speed, compartment_w)
        motion.execute(traj, speed=speed, label="passage")
        return out

    def plan(self, motion, target_c=None, speed: float = INSERT_SPEED, compartment_w=None):
        """Plan and verify the passage to ``target_c`` (nothing moves): the
        VerifiedTrajectory and its description (:class:`PassageResult`)."""
        from manway.planning.passage_motion import plan_passage_motion
        from manway.twin.errors import PlanningError

        target = np.asarray(self.passage.TARGET_SITE_C if target_c is None else target_c, float)
        with motion.exclusive(compartment_w) as checker:
            with motion.sim.access() as twin:
                self._check_scene(twin, compartment_w)
                q0 = twin.state().q_ref
            with self._lock:  # q0: the same pose within HOME_TOL_RAD; start exactly where the arm is
                try:
                    mo = plan_passage_motion(self.planner, checker, target, q_start=q0, speed=speed)
                except PlanningError as e:  # say what it was verified on: the man-way as measured
                    raise PlanningError(f"{e}; verified on the plant model {checker.plant.id}: "
                                        f"{checker.plant.describe()}") from e
            traj, ro = mo.trajectory, mo.rollout
            plant_ref = {} if checker.plant is None else checker.plant.ref()  # the model it was verified on
        tcp_end = self.passage.PassageScene.nominal().tcp_c(traj.qs[-1:])[0]
        return traj, PassageResult(
            policy=self.name, target_c=tuple(target.tolist()), planning_s=mo.planning_s,
            policy_distance_m=float(ro.dists.min()), passed_waypoint=ro.passed, method_used=mo.method_used,
            fallback_tries=[FallbackTry(**t) for t in mo.tries if not t["ok"]],
            final_approach=mo.method_used == "final_approach", duration_s=traj.duration_s,
            verification=PassageVerification(collision_free=True,  # verify raises on any point within the margin
                                             margin_m=traj.margin_m, min_clearance_m=traj.min_clearance_m,
                                             points=len(traj.qs), path_length_rad=traj.path_length_rad,
                                             **plant_ref),
            planned_tcp_error_m=float(np.linalg.norm(tcp_end - target)),
            trajectory_q=traj.qs[:: max(1, len(traj.qs) // 50)].tolist() + [traj.qs[-1].tolist()])

    def __call__(self, ctx: PhaseContext) -> InsertResult:
        """INSERT with the dam held. The policy was trained with the base at
        ``BASE_POSE_C`` (the IRM's b_opt, where NAVIGATE puts it); if the base stands
        elsewhere (it drifts a few mm and up to ~1 deg while the arm moves), it is first
        re-placed there by verified twist moves (turn in place, then straight along the
        heading; by the perceived compartment pose), then the passage is planned, verified
        and run."""
        from manway.server.task.phases.common import at_home

        comp = ctx.result(Phase.PERCEIVE).compartment_w.array()
        with ctx.sim.access() as twin:
            if twin.dam_state() != "held":
                raise NotFoundError(f"INSERT needs the dam held by the gripper; it is {twin.dam_state()}")
            before = self.base_in_c(twin, comp)
        prior = ctx.scratch.get("insert_plan")
        with ctx.watching_manway():  # the guard looks through the opening until the passage ends
            if prior is not None and not at_home(ctx):
                passage, replaced, resumed = self._resume(ctx, *prior)
                before = np.array(prior[2])
            else:
                want = self.base_pose_c
                off = planar_error(before, want)
                replaced = None
                if off.translation_m > self.BASE_TOL_M / 2 or off.yaw_deg > self.BASE_TOL_DEG / 2:
                    replaced = self._replace_base(ctx, comp, before, want)
                traj, passage = self.plan(ctx.motion, compartment_w=comp)
                ver = passage.verification
                ctx.hold("before INSERT", f"verified path: minimum clearance {ver.min_clearance_m * 1000:.0f} mm "
                                          f"(margin {ver.margin_m * 1000:.0f} mm), {traj.duration_s:.1f} s",
                         {"policy": self.name, "duration_s": traj.duration_s, "min_clearance_m": ver.min_clearance_m,
                          "margin_m": ver.margin_m, "points": ver.points, "trajectory_q": passage.trajectory_q})
                ctx.check_cancel()  # refused or stopped while on hold: nothing moved
                self._look(ctx, comp)  # the guard sees the whole opening before the arm enters it
                ctx.scratch["insert_plan"] = (traj, (passage, replaced), before.tolist())
                ctx.motion.execute(traj, speed=INSERT_SPEED, label="passage")
                resumed = None
            ctx.motion.wait_idle(passage.duration_s + 5.0, ctx.cancel)
        with ctx.sim.access() as twin:
            err_m, err_deg = twin.attach_error()
        return InsertResult(**dict(passage), base_before_c=in_c(before), replaced_base=replaced,
                            attach_error_m=err_m, attach_error_deg=err_deg, resumed=resumed)

    def _resume(self, ctx: PhaseContext, traj, planned, before):
        """The rest of the interrupted passage from where the arm stands, verified again
        (the same margin and speed): the first attempt's description, and what ran now."""
        from manway.server.task.models import Resumed
        from manway.server.task.paths import Leg, remaining

        passage, replaced = planned
        with ctx.sim.access() as twin:
            q = twin.state().q
        legs = remaining([Leg(traj.qs, traj.margin_m, INSERT_SPEED, label="passage")], q)
        if not legs:
            return passage, replaced, Resumed(legs=0)
        (rest,) = ctx.motion.verify_legs(legs, ctx.compartment_w)
        ctx.check_cancel()
        ctx.motion.execute(rest, speed=INSERT_SPEED, label="passage, resumed")
        return (passage.model_copy(update={"duration_s": rest.duration_s}), replaced,
                Resumed(legs=1, points=len(rest.qs), duration_s=rest.duration_s, min_clearance_m=rest.min_clearance_m))
