"""The trained models and planners the task's phases use, found at start-up.

Each component is an adapter from a phase's context to one project module (perception,
planning); it holds no algorithm of its own. One that is not installed or not trained yet
is recorded with the reason, and its phase ends in FAULT saying so (never a canned
result). ``GET /api/components`` shows what is loaded.

- ``perception`` (PERCEIVE): move the arm to the ``perceive`` keyframe (verified), take one
  D435i frame, :func:`perception.estimator.estimate_compartment_pose` with the configured
  method. ``hybrid`` (default) and ``dope`` need the trained network
  (``perception/models/dope_compartment.pt``); ``icp`` is the paper's ICP-alone baseline.
- ``base_placement`` (PLAN_BASE): :func:`planning.irm.cached_search` for the attach target
  (fixed in C by the compartment's design), placed by the perceived pose (Eq. 11). The
  search is in C, so one result serves every run.
- ``navigation`` (NAVIGATE): :class:`planning.navigation.Navigator` drives the base to p*,
  stepping the twin itself through :meth:`server.sim.SimLoop.external`.
- ``policy`` (INSERT, and ``POST /api/policy/execute``): the trained passage policy, its
  path verified by :func:`planning.trajectory.verify` against the live scene, then executed.
- ``pick`` (PICK): :func:`planning.pick.plan_pick`, executed segment by segment, the
  vacuum on before the descent, the seal and the hold checked.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from server import table4
from server.task import PhaseContext
from twin.errors import InvalidInputError, NotFoundError, UnavailableError, VerificationError
from twin.transforms import wrap_angle

WHAT = {
    "perception": "perception model",
    "base_placement": "base placement (IRM)",
    "navigation": "navigation controller",
    "pick": "pick planner",
    "policy": "insertion policy",
}


class Components:
    """Name -> phase callable, plus the reason for every one that is missing."""

    def __init__(self) -> None:
        self.loaded: dict[str, Callable[[PhaseContext], dict]] = {}
        self.missing: dict[str, str] = {}
        self.notes: dict[str, str] = {}

    def get(self, name: str) -> Callable[[PhaseContext], dict]:
        if name in self.loaded:
            return self.loaded[name]
        raise UnavailableError(self.missing.get(name, f"{WHAT.get(name, name)} not available"))

    def status(self) -> dict:
        return {name: {"available": name in self.loaded, "reason": self.missing.get(name) or self.notes.get(name)}
                for name in WHAT}


def _yaw(rot: np.ndarray) -> float:
    return float(np.arctan2(rot[1, 0], rot[0, 0]))


class Perception:
    def __init__(self, method: str):
        from perception.estimator import estimate_compartment_pose
        from perception.fusion import fuse_depth

        self.method, self.estimate, self.fuse = method, estimate_compartment_pose, fuse_depth

    ATTEMPTS = 4  # single frames tried before fusing
    FUSED_ATTEMPTS, FUSE_FRAMES = 2, 8  # then fused sets of 8 frames (perception/fusion.py)
    STALE_S = 0.05  # a frame taken this long before it was asked for (simulated s) is refused
    AGREE_M, AGREE_DEG = 0.02, 1.0  # two estimates from two frames must agree this well

    def __call__(self, ctx: PhaseContext) -> dict:
        from server.phases import keyframe_q, move_and_wait

        ctx.motion.checker.assumed_compartment = None  # until this phase says otherwise
        move_and_wait(ctx, keyframe_q(ctx, "perceive"))
        ctx.check_cancel()
        with ctx.sim.access() as twin:
            truth = twin.compartment_transform()
            start = twin.base_pose()
        found, rejected = [], []
        est, attempt, fused = None, 0, 0
        for attempt in range(1, self.ATTEMPTS + 1):
            ctx.check_cancel()
            frame = self._fresh_frame(ctx, rejected, f"frame {attempt}")
            if frame is not None:
                est = self._consider(ctx, frame, found, rejected, f"frame {attempt}")
            if est is not None:
                break
        else:
            # every single frame failed: fuse frames from the still camera (the median cuts
            # the stereo noise), as often as FUSED_ATTEMPTS, before giving up
            for k in range(1, self.FUSED_ATTEMPTS + 1):
                ctx.check_cancel()
                frames = [f for f in (self._fresh_frame(ctx, rejected, f"fused {k}.{i}")
                                      for i in range(self.FUSE_FRAMES)) if f is not None]
                if len(frames) < self.FUSE_FRAMES // 2:
                    continue
                try:
                    frame = self.fuse(frames)
                except InvalidInputError as e:
                    rejected.append(f"fused {k}: {e}")
                    continue
                est = self._consider(ctx, frame, found, rejected, f"fused {k} ({len(frames)} frames)")
                fused = len(frames)
                if est is not None:
                    break
        if est is None:
            why = "; ".join(rejected) or "no two estimates agreed"
            raise NotFoundError(f"no confirmed compartment pose ({self.method}) after {self.ATTEMPTS} frames and "
                                f"{self.FUSED_ATTEMPTS} fused sets: {why}"
                                + (f"; {len(found)} unconfirmed estimate(s)" if found else ""))
        t = est.transform()
        out = est.to_dict()
        out["frames"], out["rejected"], out["fused_frames"] = attempt, rejected, fused
        if est.dope_candidate is not None:  # the network's pose before ICP, for the 3D view
            out["dope_pose_w"] = np.asarray(est.dope_candidate).tolist()
        out["compartment_w"] = [float(t[0, 3]), float(t[1, 3]), _yaw(t[:3, :3])]
        # from here on, motion is verified against the perceived compartment, not the twin's
        ctx.motion.checker.assumed_compartment = tuple(out["compartment_w"])
        # the twin's ground truth, for the operator only (the phases act on the estimate)
        out["error_vs_twin_m"] = float(np.linalg.norm(t[:3, 3] - truth[:3, 3]))
        out["yaw_error_vs_twin_deg"] = float(np.degrees(abs(wrap_angle(_yaw(t[:3, :3]) - _yaw(truth[:3, :3])))))
        truth_w = [truth[0, 3], truth[1, 3], _yaw(truth[:3, :3])]
        out["error_rate_pct"] = table4.rate_record(start, truth_w, out["compartment_w"])  # Table 4, from the base
        return out

    def _fresh_frame(self, ctx: PhaseContext, rejected: list[str], label: str):
        """A frame taken at or after the request, else None (the reason in ``rejected``)."""
        with ctx.sim.access() as twin:
            t_asked = twin.time
        frame = ctx.sim.render_rgbd()
        age = t_asked - frame.sim_time_s
        if age > self.STALE_S:
            rejected.append(f"{label}: stale ({age:.2f} s old)")
            return None
        return frame

    def _consider(self, ctx: PhaseContext, frame, found: list, rejected: list[str], label: str):
        """Estimate from ``frame``; the confirmed estimate once two agree, else None."""
        est = self.estimate(frame, method=self.method)
        if ctx.sim.estimate_filter is not None:
            est = ctx.sim.estimate_filter(est)
        if not est.found:
            rejected.append(f"{label}: {est.reason} (fitness {est.fitness:.3f}, rmse {est.rmse_m * 1000:.1f} mm)")
            return None
        agree = [e for e in found if self._agree(e, est)]
        found.append(est)
        if agree:  # two frames give the same pose: confirmed
            return agree[0] if agree[0].fitness >= est.fitness else est
        return None

    def _agree(self, a, b) -> bool:
        ta, tb = a.transform(), b.transform()
        d = float(np.linalg.norm(ta[:3, 3] - tb[:3, 3]))
        ang = float(np.degrees(abs(wrap_angle(_yaw(ta[:3, :3]) - _yaw(tb[:3, :3])))))
        return d <= self.AGREE_M and ang <= self.AGREE_DEG


class BasePlacement:
    def __init__(self):
        from planning import irm

        self.irm = irm
        self._lock = threading.Lock()

    def __call__(self, ctx: PhaseContext) -> dict:
        from twin.collision import CollisionChecker

        comp = ctx.require("PERCEIVE", "compartment_w")
        with ctx.sim.access() as twin:
            target_c = self.irm.target_in_compartment(twin)  # the design's attach pose in C
            checker = CollisionChecker(twin.model, ctx.motion.checker.margin_m)
            checker.sync(twin.model, twin.data)
        ctx.check_cancel()
        with self._lock:
            t0 = time.perf_counter()
            res = self.irm.cached_search(checker, target_c)  # in C: one search serves every run
            cached = time.perf_counter() - t0 < 0.05
        p_star = self.irm.world_base_pose(comp, res.b_opt)
        i = res.b_opt_index
        return {"b_opt_c": res.b_opt.tolist(), "p_star_w": p_star.tolist(),
                "feasibility": float(res.feasibility[i]), "robust_feasibility": float(res.robust[i]),
                "q_opt": res.q_opt[0].tolist() if len(res.q_opt) else None, "cached": cached,
                "stats": {k: v for k, v in res.stats.items() if isinstance(v, (int, float, str))}}


class Navigation:
    def __init__(self):
        from planning.navigation import Navigator

        self.navigator = Navigator

    def __call__(self, ctx: PhaseContext) -> dict:
        goal = ctx.require("PLAN_BASE", "p_star_w")
        comp = ctx.require("PERCEIVE", "compartment_w")
        with ctx.sim.access() as twin:
            start = twin.base_pose()
        with ctx.sim.external(ctx.cancel) as twin:
            res = self.navigator(twin).drive_to(goal, comp)
        if res.contacts:
            raise NotFoundError(f"navigation touched the environment {len(res.contacts)} times: {res.contacts[:3]}")
        return {"goal_w": res.goal.tolist(), "final_pose_w": res.final_pose.tolist(),
                "estimate_w": res.estimate.tolist(), "translation_error_m": res.translation_error_m,
                "yaw_error_deg": res.yaw_error_deg, "sim_seconds": res.sim_seconds,
                "corrections": res.corrections, "path_m": res.path.length_m, "contacts": len(res.contacts),
                "error_rate_pct": table4.rate_record(start, res.goal, res.final_pose)}  # Table 4


def run_verified(ctx: PhaseContext, traj) -> float:
    """Hand a verified trajectory to the twin and wait (cancellable) until it is done."""
    from planning.trajectory import execute

    ctx.check_cancel()
    with ctx.sim.access() as twin:
        ctx.motion._require_idle(twin)
        dur = execute(twin, traj)
    ctx.motion.wait_idle(dur + 5.0, ctx.cancel)
    return dur


class Pick:
    """PICK: :func:`planning.pick.plan_pick` (approach, descent onto the grip face, lift,
    carry to the policy's start pose, every segment verified), executed segment by segment
    with the vacuum switched on before the descent; the seal and the hold are checked."""

    def __init__(self):
        from planning import passage, pick

        self.pick, self.home = pick, passage.HOME_Q

    def __call__(self, ctx: PhaseContext) -> dict:
        from server.phases import move_and_wait
        from twin.transforms import planar

        comp = ctx.require("PERCEIVE", "compartment_w")
        expected = self.pick.nominal_face_w(planar(*comp))
        m = ctx.motion
        # look down at the stand from above, and locate the dam where it actually lies
        with ctx.sim.access() as twin:
            t_world_arm = twin.arm_base_transform()
            q_now = twin.state().q_ref
        move_and_wait(ctx, self.pick.look_configuration(t_world_arm, expected, q_now, flip=True))
        face = self.pick.locate_dam(ctx.sim.render_rgbd().point_cloud("world"), expected)
        offset = face[:3, 3] - expected[:3, 3]
        with m._lock:
            with ctx.sim.access() as twin:
                m._require_idle(twin)
                m.checker.sync(twin.model, twin.data)
                t_world_arm = twin.arm_base_transform()
                q0 = twin.state().q_ref
            plan = self.pick.plan_pick(m.checker, t_world_arm, face, q0, self.home, m.checker.margin_m,
                                       flips=(True, False))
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
        return {**plan.summary(), "seal_gap_m": gap, "seal_tilt_deg": tilt, "dam_state": state,
                "dam_located_offset_m": offset.round(4).tolist()}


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
        self._lock = threading.Lock()

    def base_in_c(self, twin, compartment_w=None) -> np.ndarray:
        """The base pose (x, y, yaw) in C, by ``compartment_w`` (perceived, x, y, yaw in W)
        or, for a manual command, the twin's compartment pose."""
        from planning.irm import base_in_compartment

        if compartment_w is None:
            t = twin.compartment_transform()
            compartment_w = [t[0, 3], t[1, 3], _yaw(t[:3, :3])]
        return base_in_compartment(compartment_w, twin.base_pose())

    def _check_scene(self, twin, compartment_w=None) -> None:
        from twin.errors import StateError

        want = np.array(self.passage.BASE_POSE_C)
        base = self.base_in_c(twin, compartment_w)
        d, dyaw = float(np.linalg.norm(base[:2] - want[:2])), float(np.degrees(abs(base[2] - want[2])))
        if d > self.BASE_TOL_M or dyaw > self.BASE_TOL_DEG:
            raise StateError(f"the policy {self.name} needs the base at {np.round(want, 3).tolist()} in C within "
                             f"{self.BASE_TOL_M * 100:.0f} cm / {self.BASE_TOL_DEG:.0f} deg; it is at "
                             f"{np.round(base, 3).tolist()} ({d * 100:.1f} cm, {dyaw:.1f} deg off)")
        q = twin.state().q_ref
        if np.max(np.abs(q - self.passage.HOME_Q)) > self.HOME_TOL_RAD:
            raise StateError("the policy starts from the home pose; move the arm home first")

    def _replace_base(self, ctx: PhaseContext, comp, before: np.ndarray, want: np.ndarray) -> dict:
        """Turn in place to the wanted yaw, then drive along the heading to the wanted
        position (both verified moves); a held twist v for T s covers v T."""
        from twin.transforms import wrap_angle

        m = ctx.motion
        dyaw = float(wrap_angle(want[2] - before[2]))
        if abs(dyaw) > 1e-3:
            w = 0.2 * np.sign(dyaw)
            m.move_base(0.0, w, abs(dyaw) / 0.2)
            m.wait_idle(30.0, ctx.cancel)
        with ctx.sim.access() as twin:
            now = self.base_in_c(twin, comp)
        d = want[:2] - now[:2]
        along = float(d @ np.array([np.cos(now[2]), np.sin(now[2])]))
        if abs(along) > 1e-3:
            v = 0.1 * np.sign(along)
            m.move_base(v, 0.0, abs(along) / 0.1)
            m.wait_idle(30.0, ctx.cancel)
        with ctx.sim.access() as twin:
            after = self.base_in_c(twin, comp)
        return {"from_c": before.tolist(), "to_c": after.tolist(), "turn_rad": dyaw, "drive_m": along}

    def execute(self, motion, target_c=None, speed: float = INSERT_SPEED, compartment_w=None) -> dict:
        """Plan, verify and start the passage to ``target_c`` (3,) [m] in C (default: the
        attach target); returns the plan, its verification and the trajectory."""
        from twin.errors import PlanningError, VerificationError

        target = np.asarray(self.passage.TARGET_SITE_C if target_c is None else target_c, float)
        sim = motion.sim
        with motion._lock:
            with sim.access() as twin:
                motion._require_idle(twin)
                self._check_scene(twin, compartment_w)
                motion.checker.sync(twin.model, twin.data)
                q0 = twin.state().q_ref
            with self._lock:
                plan = self.planner.plan(target)
            if plan.collided or plan.policy_distance_m > 0.10:
                raise PlanningError(f"the policy did not reach the target: closest "
                                    f"{plan.policy_distance_m * 1000:.0f} mm{', collided' if plan.collided else ''}")
            path = plan.path.copy()
            path[0] = q0  # the same pose within HOME_TOL_RAD: start exactly where the arm is
            traj = self.trajectory.verify(path, motion.checker, speed=speed)
        with sim.access() as twin:
            motion._require_idle(twin)
            if np.max(np.abs(twin.state().q_ref - q0)) > 0.01:
                raise VerificationError("the arm moved after verification; nothing moved, retry")
            self.trajectory.execute(twin, traj)
        tcp_end = self.passage.PassageScene.nominal().tcp_c(traj.qs[-1:])[0]
        return {"policy": self.name, "target_c": target.tolist(), "planning_s": plan.planning_s,
                "policy_distance_m": plan.policy_distance_m, "passed_waypoint": plan.passed_waypoint,
                "final_approach": plan.approach, "duration_s": traj.duration_s,
                "verification": {"collision_free": True,  # verify raises on any point within the margin
                                 "margin_m": traj.margin_m, "min_clearance_m": traj.min_clearance_m,
                                 "points": len(traj.qs), "path_length_rad": traj.path_length_rad},
                "planned_tcp_error_m": float(np.linalg.norm(tcp_end - target)),
                "trajectory_q": traj.qs[:: max(1, len(traj.qs) // 50)].tolist() + [traj.qs[-1].tolist()]}

    def __call__(self, ctx: PhaseContext) -> dict:
        """INSERT with the dam held. The policy was trained with the base at
        ``BASE_POSE_C`` (the IRM's b_opt, where NAVIGATE puts it); if the base stands
        elsewhere (it drifts a few mm and up to ~1 deg while the arm moves), it is first
        re-placed there by verified twist moves (turn in place, then straight along the
        heading; by the perceived compartment pose), then the passage is planned, verified
        and run."""
        comp = ctx.require("PERCEIVE", "compartment_w")
        with ctx.sim.access() as twin:
            if twin.dam_state() != "held":
                raise NotFoundError(f"INSERT needs the dam held by the gripper; it is {twin.dam_state()}")
            before = self.base_in_c(twin, comp)
        out: dict = {"base_before_c": before.tolist()}
        want = np.array(self.passage.BASE_POSE_C)
        if np.linalg.norm(before[:2] - want[:2]) > self.BASE_TOL_M / 2 or \
                np.degrees(abs(before[2] - want[2])) > self.BASE_TOL_DEG / 2:
            out["replaced_base"] = self._replace_base(ctx, comp, before, want)
        out.update(self.execute(ctx.motion, compartment_w=comp))
        ctx.motion.wait_idle(out["duration_s"] + 5.0, ctx.cancel)
        with ctx.sim.access() as twin:
            out["attach_error_m"], out["attach_error_deg"] = twin.attach_error()
        return out


def load_components(perception_method: str = "hybrid") -> Components:
    comp = Components()
    try:
        from perception.train import DEFAULT_CHECKPOINT

        if perception_method in ("hybrid", "dope") and not Path(DEFAULT_CHECKPOINT).exists():
            raise FileNotFoundError(f"{Path(DEFAULT_CHECKPOINT).name} has not been trained yet (manway train pose)")
        comp.loaded["perception"] = Perception(perception_method)
        comp.notes["perception"] = f"method {perception_method}"
    except Exception as e:  # noqa: BLE001 - any import or load failure means "not available"
        comp.missing["perception"] = f"perception model not available ({perception_method}): {e}"
    for name, cls in (("base_placement", BasePlacement), ("navigation", Navigation)):
        try:
            comp.loaded[name] = cls()
        except Exception as e:  # noqa: BLE001
            comp.missing[name] = f"{WHAT[name]} not available: {e}"
    try:
        comp.loaded["pick"] = Pick()
    except Exception as e:  # noqa: BLE001
        comp.missing["pick"] = f"pick planner not available: {e}"
    try:
        comp.loaded["policy"] = Policy()
        comp.notes["policy"] = f"policy {comp.loaded['policy'].name}"
    except Exception as e:  # noqa: BLE001
        comp.missing["policy"] = f"insertion policy not available: {e}"
    return comp
