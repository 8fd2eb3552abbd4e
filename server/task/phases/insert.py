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
from manway.twin.errors import NotFoundError, PlanningError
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
# where the passage is refused from where the base stands (inside the envelope), the base poses
# INSERT may re-place it to: offsets (along [m], lateral [m], heading [deg]) from BASE_POSE_C in
# its own frame, all inside the envelope; the one whose attach pose's IK has the most clearance
# on the plant model is taken (clearest_base_c), and re-placed to within REPLACE_TOL
CANDIDATE_OFFSETS = tuple((a, b, y) for a in (-0.01, 0.0, 0.01) for b in (-0.01, 0.0, 0.01) for y in (-0.5, 0.0, 0.5))
REPLACE_TOL_M, REPLACE_TOL_DEG = 0.005, 0.4


def clearest_base_c(checker, compartment_w, target_c, base_pose_c=None, offsets=CANDIDATE_OFFSETS):
    """Among the base poses ``offsets`` from ``base_pose_c`` (default the policy's
    ``BASE_POSE_C``), the one whose attach pose at ``target_c`` (3,) [m] in C has the most
    clearance on ``checker``'s model (its plant model applied) at its IK: ``(base (x, y, yaw)
    in C, clearance [m])``; the clearance is -inf where no candidate has an IK solution. The
    checker's base pose is restored."""
    from manway.planning import passage as ps
    from manway.planning.ik_numeric import solve_ik_numeric
    from manway.twin.transforms import planar

    base0 = np.asarray(ps.BASE_POSE_C if base_pose_c is None else base_pose_c, float)
    world_c = planar(*np.asarray(compartment_w, float))
    saved_base = checker.data.qpos[checker.ids.base_qpos].copy()
    best, best_clear = base0, -np.inf
    try:
        for along, lateral, yaw_deg in offsets:
            b_c = planar_of(planar(*base0) @ planar(along, lateral, np.radians(yaw_deg)))
            scene = ps.PassageScene.at(world_c, tuple(b_c))
            checker.set_base_pose(*planar_of(world_c @ planar(*b_c)))
            target = scene.target_pose_arm(np.asarray(target_c, float))
            # both goal seeds, as planning.passage.goal_configuration tries them: GOAL_SEED_Q's
            # branch puts link 4 into the rim at a seat off its man-way's axis (two_42cm_thin's
            # cold one), where the wrist-flipped branch is clear
            for seed in np.vstack([ps.GOAL_SEED_Q, ps.GOAL_SEED_WRIST_FLIPPED_Q]):
                q = solve_ik_numeric(target, seed)
                if q is None:
                    continue
                clear = float(checker.min_clearance(q))
                if clear > best_clear:
                    best, best_clear = b_c, clear
    finally:
        checker.set_base_pose(*saved_base)
    return np.asarray(best, float), best_clear


class Policy:
    """The trained passage policy (:class:`planning.ppo_planner.PolicyPlanner`): a joint
    path from home through the man-way to a target, by the policy alone where it reaches
    (else its verified fallbacks, :func:`planning.passage_motion.plan_passage_motion`;
    ``method_used`` says which), verified by :func:`planning.trajectory.verify` against
    the live scene, then executed.

    The passage is planned from where the base stands as localised
    (:mod:`server.task.localise`), not from where the policy was trained to stand
    (``planning.passage.BASE_POSE_C``): the goal-relative policy is given the target, its
    orientation and the opening in the robot's actual frame
    (:meth:`~planning.ppo_planner.PolicyPlanner.set_base`), and the path is verified with
    the base at that estimate. The policy's rollout, its fallbacks and the verification all
    run on the run's plant model (the man-way as PERCEIVE measured it, the uncertainty
    folded in: :meth:`~planning.ppo_planner.PolicyPlanner.set_plant`), never the design's
    opening where a plant model is applied. Measured (``manway bench insert``, and
    ``tests/planning/test_ppo_planner.py``): so planned, the policy alone ends within 3 mm /
    1 deg for base offsets up to 10 mm across, 30 mm along its heading and 0.5 deg, and
    within a few mm (the final approach then closes it on the IK) without a collision up to
    40 mm and 2 deg taken singly; the *envelope* INSERT plans for without moving the base is
    :data:`ENVELOPE_M` / :data:`ENVELOPE_DEG`. Beyond it the base is re-placed closed-loop
    (move, re-localise, at most :data:`REPLACE_TRIES` moves), and if it is still beyond,
    INSERT refuses in words before anything moves into the compartment. Where the passage is
    refused from where the base stands inside the envelope (the policy, its final approach
    and RRTConnect all failed on the plant model), the base is re-placed once, closed-loop
    within :data:`REPLACE_TOL_M` / ``_DEG``, to the base pose within reach whose attach pose
    has the most clearance (:func:`clearest_base_c`), and the passage planned again from
    where it then stands; refused in words after that, or at once where no such pose gives
    the attach pose the verification margin."""

    ENVELOPE_M, ENVELOPE_DEG = 0.030, 1.5
    REPLACE_TRIES = 3
    HOME_TOL_RAD = 0.01

    # the goal-relative policy settles on the target; INSERT lets it run to 3 mm / 1 deg and
    # takes its own frames where they end within PLAN_TOL (half the seating tolerance)
    STOP_M, STOP_DEG = 0.003, 1.0

    def __init__(self, names=("passage_dagger", "ppo_waypoint", "ppo_waypoint_paper"), site=None,
                 manway: str | None = None, policy_dir=None):
        """The committed policy (the first of ``names`` there is); with ``site`` (a
        :class:`twin.site.Site`) whose man-way ``manway`` (None: the file's job) has a policy
        trained for it in ``policy_dir`` (None: the prepared directory this process uses,
        :func:`manway.site_prepare.site_policy_dir`), that policy on its own geometry: its
        seat is the target, its base pose the one it stands at."""
        from manway.planning import passage, trajectory
        from manway.planning.ppo_planner import PolicyPlanner
        from manway.planning.train_policy import POLICY_DIR, load_policy, load_site_policy, site_policy_name

        self.geometry = None
        if site is not None:
            from manway.site_prepare import site_policy_dir

            pdir = site_policy_dir(site) if policy_dir is None else policy_dir
            mid = site.manway(manway).id
            if pdir is not None and (pdir / f"{site_policy_name(mid)}.json").is_file():
                policy, cfg, self.geometry = load_site_policy(site, mid, pdir)
                self.name = f"{site.name}/{site_policy_name(mid)}"
        if self.geometry is None:
            have = [n for n in names if (POLICY_DIR / f"{n}.pt").exists()]
            if not have:
                raise FileNotFoundError(f"none of {list(names)} in {POLICY_DIR.name}/ (manway train policy)")
            self.name = have[0]
            policy, cfg = load_policy(self.name)
        stop = dict(stop_radius_m=self.STOP_M, stop_angle_deg=self.STOP_DEG) if cfg.observation == "goal" else {}
        self.planner = PolicyPlanner(policy, cfg, geometry=self.geometry, **stop)
        self.passage, self.trajectory = passage, trajectory
        # where the policy was trained to stand, in C
        self.base_pose_c = np.array(passage.BASE_POSE_C if self.geometry is None else self.geometry.base_pose_c)
        self._lock = threading.Lock()
        self._manual_scratch: dict = {}  # counts the manual commands' localisations

    @property
    def target_site_c(self) -> np.ndarray:
        """The attach site the policy plans to (its geometry's seat), in C [m]."""
        return np.array(self.planner.geometry.target_site_c)

    def base_in_c(self, twin, compartment_w=None) -> np.ndarray:
        """The base pose (x, y, yaw) in C by the twin's truth, by ``compartment_w``
        (perceived, x, y, yaw in W) or the twin's compartment pose (for tests and records;
        planning uses the localised estimate)."""
        from manway.planning.irm import base_in_compartment

        if compartment_w is None:
            compartment_w = planar_of(twin.compartment_transform())
        return base_in_compartment(compartment_w, twin.base_pose())

    def offset(self, base_c: np.ndarray) -> tuple[float, float]:
        """The base's offset from the policy's pose: translation [m], heading [deg]."""
        d = planar_error(base_c, self.base_pose_c)
        return d.translation_m, d.yaw_deg

    def within_envelope(self, base_c: np.ndarray) -> bool:
        d, dyaw = self.offset(base_c)
        return d <= self.ENVELOPE_M and dyaw <= self.ENVELOPE_DEG

    def _refusal(self, base_c: np.ndarray, after: str = "") -> str:
        d, dyaw = self.offset(base_c)
        return (f"the base stands {d * 1000:.1f} mm / {dyaw:.2f} deg from the policy {self.name}'s pose "
                f"{np.round(self.base_pose_c, 3).tolist()} in C{after}; it plans the passage for offsets within "
                f"{self.ENVELOPE_M * 1000:.0f} mm / {self.ENVELOPE_DEG:.1f} deg (base at "
                f"{np.round(base_c, 4).tolist()} as localised)")

    def _check_scene(self, twin, base_c: np.ndarray) -> None:
        from manway.twin.errors import StateError

        if not self.within_envelope(base_c):
            raise StateError(self._refusal(base_c))
        q = twin.state().q_ref
        if np.max(np.abs(q - self.passage.HOME_Q)) > self.HOME_TOL_RAD:
            raise StateError("the policy starts from the home pose; move the arm home first")

    def _move_base(self, ctx: PhaseContext, comp, now: np.ndarray, want: np.ndarray) -> tuple[float, float]:
        """One verified move from ``now`` towards ``want`` (x, y, yaw in C, as localised):
        where the position is off across the heading, turn to face the gap (or back into
        it), drive it, turn to the wanted heading; else turn in place, then drive along the
        heading. A held twist v for T s covers v T. Returns (first turn [deg], drive [m])."""
        from manway.twin.transforms import wrap_angle

        m = ctx.motion

        def turn(dyaw: float) -> None:
            if abs(dyaw) > 1e-4:
                m.move_base(0.0, 0.2 * np.sign(dyaw), abs(dyaw) / 0.2, compartment_w=comp)
                m.wait_idle(30.0, ctx.cancel)

        def drive(dist: float) -> None:
            if abs(dist) > 5e-4:
                m.move_base(0.1 * np.sign(dist), 0.0, abs(dist) / 0.1, compartment_w=comp)
                m.wait_idle(30.0, ctx.cancel)

        gap = want[:2] - now[:2]
        heading = np.array([np.cos(now[2]), np.sin(now[2])])
        across = float(heading[0] * gap[1] - heading[1] * gap[0])
        if abs(across) > 0.002:
            face = float(np.arctan2(gap[1], gap[0]))
            dist = float(np.linalg.norm(gap))
            if abs(wrap_angle(face - now[2])) > np.pi / 2:  # back into it rather than turn round
                face, dist = float(wrap_angle(face + np.pi)), -dist
            first = float(wrap_angle(face - now[2]))
            turn(first)
            drive(dist)
            turn(float(wrap_angle(want[2] - face)))
            return float(np.degrees(first)), dist
        first = float(wrap_angle(want[2] - now[2]))
        turn(first)
        along = float(gap @ heading)
        drive(along)
        return float(np.degrees(first)), along

    def _replace_base(self, ctx: PhaseContext, comp, est, want=None) -> tuple[BaseReplacement, np.ndarray, object]:
        """Re-place the base onto the policy's pose (or ``want``, x, y, yaw in C, with the
        tighter :data:`REPLACE_TOL_M` / ``_DEG``) closed-loop: move, re-localise, again while
        beyond the envelope (or that tolerance; at most :data:`REPLACE_TRIES` moves).
        Returns the record, the last estimate in W and its model; StateError in words if
        still beyond."""
        from manway.server.task.localise import localise
        from manway.server.task.models import BaseMoveTry
        from manway.twin.errors import StateError

        first, tries, now = est, [], est
        goal = self.base_pose_c if want is None else np.asarray(want, float)

        def arrived(b: np.ndarray) -> bool:
            if want is None:
                return self.within_envelope(b) and self.offset(b)[0] <= self.ENVELOPE_M / 2
            d = planar_error(b, goal)
            return d.translation_m <= REPLACE_TOL_M and d.yaw_deg <= REPLACE_TOL_DEG

        for _ in range(self.REPLACE_TRIES):
            turn_deg, drive_m = self._move_base(ctx, comp, now.pose_c.array(), goal)
            pose_w, now = localise(ctx.sim, comp, ctx.scratch, ctx.cancel)
            tries.append(BaseMoveTry(turn_deg=turn_deg, drive_m=drive_m, after=now))
            if arrived(now.pose_c.array()):
                break
        if not self.within_envelope(now.pose_c.array()):
            raise StateError(self._refusal(now.pose_c.array(), f" after {len(tries)} re-placements"))
        if want is not None and not arrived(now.pose_c.array()):
            d = planar_error(now.pose_c.array(), goal)
            raise StateError(f"the base re-placed {len(tries)} times for a clearer passage stands "
                             f"{d.translation_m * 1000:.1f} mm / {d.yaw_deg:.2f} deg from the pose "
                             f"{np.round(goal, 4).tolist()} in C it was sent to (it must within "
                             f"{REPLACE_TOL_M * 1000:.0f} mm / {REPLACE_TOL_DEG:.1f} deg)")
        rec = BaseReplacement(from_c=first.pose_c, to_c=now.pose_c, turn_deg=tries[0].turn_deg,
                              drive_m=tries[0].drive_m, tries=tries)
        return rec, pose_w, now

    def _replace_for_clearance(self, ctx: PhaseContext, comp, est, target, why):
        """The passage was refused from where the base stands (``why``), inside the envelope:
        the base pose within reach (:data:`CANDIDATE_OFFSETS`) whose attach pose's IK has the
        most clearance on the plant model (:func:`clearest_base_c`), the base re-placed there
        closed-loop (:meth:`_replace_base`). Refused in words (PlanningError, nothing moved)
        where no candidate gives the attach pose the verification margin (no path ending
        there can verify) or the base already stands there."""
        with ctx.motion.exclusive(comp) as checker:
            want, clear = clearest_base_c(checker, comp, target, self.base_pose_c)
            margin = checker.margin_m
        if clear < margin:
            raise PlanningError(f"{why}; and from no base pose within reach (up to 14 mm / 0.5 deg from "
                                f"{np.round(self.base_pose_c, 3).tolist()} in C) does the attach pose's IK clear the "
                                f"plant model by the {margin * 1000:.0f} mm margin (best {clear * 1000:.1f} mm)")
        d = planar_error(est.pose_c.array(), want)
        if d.translation_m <= REPLACE_TOL_M and d.yaw_deg <= REPLACE_TOL_DEG:
            raise PlanningError(f"{why}; the base already stands at the clearest base pose within reach "
                                f"({np.round(want, 4).tolist()} in C, attach pose clearance {clear * 1000:.1f} mm)")
        return self._replace_base(ctx, comp, est, want=want)

    def _look(self, ctx: PhaseContext, comp) -> None:
        """Back the tool off :data:`LOOK_BACKOFF_M` along its axis and return home (verified
        joint moves), so that the man-way guard looks through the whole opening from beyond
        the D435i's 0.3 m minimum depth before the passage: at home the opening is 0.3 m
        away, and the learned passage enters it within about 1 s."""
        from manway.planning.ik_numeric import solve_ik_numeric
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

    def plan(self, motion, target_c=None, speed: float = INSERT_SPEED, compartment_w=None, base_w=None):
        """Plan and verify the passage to ``target_c`` (nothing moves) for the base at
        ``base_w`` (x, y, yaw in W as localised; None: localised now, as a manual command
        does): the VerifiedTrajectory and its description (:class:`PassageResult`). The
        planned TCP error is the end's on that same model (the base as localised, the
        compartment where it was perceived)."""
        from manway.planning.irm import base_in_compartment
        from manway.planning.passage_motion import PLAN_TOL_DEG, PLAN_TOL_M, plan_passage_motion
        from manway.server.task.localise import localise_now

        target = np.asarray(self.target_site_c if target_c is None else target_c, float)
        with motion.exclusive(compartment_w) as checker:
            with motion.sim.access() as twin:
                comp = planar_of(twin.compartment_transform()) if compartment_w is None else np.asarray(compartment_w)
                if base_w is None:
                    base_w, _ = localise_now(twin, comp, self._manual_scratch)
                base_c = base_in_compartment(comp, np.asarray(base_w, float))
                self._check_scene(twin, base_c)
                q0 = twin.state().q_ref
            checker.set_base_pose(*base_w)  # verified where the robot believes it stands
            with self._lock:  # q0: the same pose within HOME_TOL_RAD; start exactly where the arm is
                self.planner.set_base(base_c)
                self.planner.set_plant(checker.plant)  # the rollout on the model it is verified on
                try:
                    mo = plan_passage_motion(self.planner, checker, target, q_start=q0, speed=speed,
                                             accept_m=PLAN_TOL_M, accept_deg=PLAN_TOL_DEG,
                                             goal_seeds=np.stack([self.passage.GOAL_SEED_Q,
                                                                  self.passage.GOAL_SEED_WRIST_FLIPPED_Q]))
                    model = self.planner.scene
                except PlanningError as e:  # say what it was verified on: the man-way as measured
                    if checker.plant is None:
                        raise
                    raise PlanningError(f"{e}; verified on the plant model {checker.plant.id}: "
                                        f"{checker.plant.describe()}") from e
                finally:
                    self.planner.set_base(self.base_pose_c)
            traj, ro = mo.trajectory, mo.rollout
            plant_ref = {} if checker.plant is None else checker.plant.ref()  # the model it was verified on
        pts, rot = model.points_and_tool_c(traj.qs[-1:])
        from manway.planning.env import tool_angle_rad

        return traj, PassageResult(
            policy=self.name, target_c=tuple(target.tolist()), planning_s=mo.planning_s,
            policy_distance_m=float(ro.dists.min()), passed_waypoint=ro.passed, method_used=mo.method_used,
            fallback_tries=[FallbackTry(**t) for t in mo.tries if not t["ok"]],
            final_approach=mo.method_used == "final_approach", duration_s=traj.duration_s,
            verification=PassageVerification(collision_free=True,  # verify raises on any point within the margin
                                             margin_m=traj.margin_m, min_clearance_m=traj.min_clearance_m,
                                             points=len(traj.qs), path_length_rad=traj.path_length_rad,
                                             **plant_ref),
            planned_tcp_error_m=float(np.linalg.norm(pts[0, 2] - target)),
            planned_tcp_angle_deg=float(np.degrees(tool_angle_rad(rot, self.planner.core.target_rot_c)[0])),
            planned_base_c=in_c(base_c),
            trajectory_q=traj.qs[:: max(1, len(traj.qs) // 50)].tolist() + [traj.qs[-1].tolist()])

    def __call__(self, ctx: PhaseContext) -> InsertResult:
        """INSERT with the dam held: the base localised standing (it drifts a few mm and up
        to ~1 deg while the arm moves); beyond the policy's envelope, re-placed onto
        ``BASE_POSE_C`` closed-loop (verified twist moves, re-localised after each); then
        the passage planned and verified for the base where it stands, and run."""
        from manway.server.task.localise import localise
        from manway.server.task.phases.common import at_home

        comp = ctx.result(Phase.PERCEIVE).compartment_w.array()
        with ctx.sim.access() as twin:
            if twin.dam_state() != "held":
                raise NotFoundError(f"INSERT needs the dam held by the gripper; it is {twin.dam_state()}")
        prior = ctx.scratch.get("insert_plan")
        with ctx.watching_manway():  # the guard looks through the opening until the passage ends
            if prior is not None and not at_home(ctx):
                passage, replaced, resumed = self._resume(ctx, *prior)
                before, est = np.array(prior[2]), prior[3]
            else:
                pose_w, est = localise(ctx.sim, comp, ctx.scratch, ctx.cancel)  # just before the passage
                before = est.pose_c.array()
                replaced = None
                if not self.within_envelope(before):
                    replaced, pose_w, est = self._replace_base(ctx, comp, est)
                pick = ctx.results.get(Phase.PICK)  # the dam aimed as it is held, not the TCP
                target = self.seat_target(ctx, self.passage.grasp_target_c(
                    self.passage.NOMINAL_GRASP_M if pick is None else np.array(pick.grasp_offset_m, float),
                    self.geometry))
                try:
                    traj, passage = self.plan(ctx.motion, target, compartment_w=comp, base_w=pose_w)
                except PlanningError as first:  # refused from where it stands: a clearer base pose, once
                    moved, pose_w, est = self._replace_for_clearance(ctx, comp, est, target, first)
                    if replaced is not None:  # moved into the envelope first: one record of every move
                        moved = moved.model_copy(update={"from_c": replaced.from_c, "turn_deg": replaced.turn_deg,
                                                         "drive_m": replaced.drive_m,
                                                         "tries": replaced.tries + moved.tries})
                    replaced = moved
                    try:
                        traj, passage = self.plan(ctx.motion, target, compartment_w=comp, base_w=pose_w)
                    except PlanningError as again:
                        raise PlanningError(f"refused from where the base stood ({first}); and again after the "
                                            f"base was re-placed to {np.round(est.pose_c.array(), 4).tolist()} "
                                            f"in C for the clearest attach pose: {again}") from again
                ver = passage.verification
                ctx.hold("before INSERT", f"verified path: minimum clearance {ver.min_clearance_m * 1000:.0f} mm "
                                          f"(margin {ver.margin_m * 1000:.0f} mm), {traj.duration_s:.1f} s",
                         {"policy": self.name, "duration_s": traj.duration_s, "min_clearance_m": ver.min_clearance_m,
                          "margin_m": ver.margin_m, "points": ver.points, "trajectory_q": passage.trajectory_q})
                ctx.check_cancel()  # refused or stopped while on hold: nothing moved
                self._look(ctx, comp)  # the guard sees the whole opening before the arm enters it
                ctx.scratch["insert_plan"] = (traj, (passage, replaced), before.tolist(), est)
                ctx.motion.execute(traj, speed=INSERT_SPEED, label="passage")
                resumed = None
            ctx.motion.wait_idle(passage.duration_s + 5.0, ctx.cancel)
        with ctx.sim.access() as twin:
            err_m, err_deg = twin.attach_error()
        return InsertResult(**dict(passage), base_before_c=in_c(before), replaced_base=replaced, localised=est,
                            envelope_m=self.ENVELOPE_M, envelope_deg=self.ENVELOPE_DEG,
                            attach_error_m=err_m, attach_error_deg=err_deg, resumed=resumed)

    def seat_target(self, ctx: PhaseContext, target_c: np.ndarray) -> np.ndarray:
        """The attach target ``target_c`` (3,) [m] in C at the job's seat carried to the
        run's seat (:func:`~server.task.phases.common.run_seat`: after a hand-over, the next
        empty seat of the nozzle). The tool is held at the job seat's orientation
        (``planning.passage.TARGET_QUAT_C``) by the policy and its fallbacks alike, so a seat
        turned from it is refused in words; a target outside the policy's region (+-40 mm
        in the seat plane, 0-40 mm backed off, about the job's seat) is the fallbacks' (the
        final approach, RRTConnect onto its IK), said in the ``insert_target`` event."""
        from manway.server.task.phases.common import run_seat

        seat = run_seat(ctx)
        if seat.slot == 0:
            return target_c
        if seat.turn_deg() > 0.1:
            raise PlanningError(f"{seat.name} is turned {seat.turn_deg():.1f} deg from the job's seat; the passage "
                                "policy and its fallbacks hold the tool at the job seat's orientation only; nothing "
                                "moved")
        ps = self.passage
        out = seat.point(target_c)
        u, v, w = ps.region_axes() @ (out - ps.TARGET_SITE_C)
        inside = abs(u) <= ps.REGION_UV_M and abs(v) <= ps.REGION_UV_M and ps.REGION_W_M[0] <= w <= ps.REGION_W_M[1]
        why = ("inside the policy's region" if inside else
               f"outside the policy's region ({u * 1000:.0f} / {v * 1000:.0f} mm in the seat plane, {w * 1000:.0f} mm "
               f"backed off from the job seat's target; the region is +-{ps.REGION_UV_M * 1000:.0f} mm, "
               f"{ps.REGION_W_M[0] * 1000:.0f}-{ps.REGION_W_M[1] * 1000:.0f} mm): the fallback planner's")
        ctx.emit("insert_target", seat=seat.name, slot=seat.slot, target_c=[float(x) for x in out],
                 in_policy_region=bool(inside), reason=why)
        return out

    def _resume(self, ctx: PhaseContext, traj, planned, before, est):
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
