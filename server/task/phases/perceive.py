"""PERCEIVE: the compartment's pose from the D435i (the ``perception`` component).

Move the arm to the ``perceive`` keyframe (verified), then run a perception session
(:func:`perception.active.perceive`): the camera check against the robot's own deck (the
arm to ``camera_check`` and back, verified), frames and fused frames with
:func:`perception.estimator.estimate_compartment_pose` and the configured method until two
agree, and, when the view is refused, verified moves to better views (closer, straighter,
around an occluder). A base move is checked twice: by the motion module's collision
checker against the compartment where the robot believes it is, and against what the last
depth frame shows standing on the floor. ``hybrid`` (default) and ``dope`` need the
trained network (``perception/models/dope_compartment.pt``); ``icp`` is the paper's
ICP-alone baseline.
"""

from __future__ import annotations

import threading

import numpy as np

from manway.server.task import table4
from manway.server.task.context import PhaseContext
from manway.server.task.models import (
    CameraCheck,
    Frame,
    PerceiveResult,
    PerceptionChecks,
    PerceptionEstimate,
    Pose,
    world,
)
from manway.server.task.phases.common import component, keyframe_q, move_and_wait
from manway.twin.errors import LimitError, NotFoundError, PlanningError, StateError, UnavailableError, VerificationError
from manway.twin.plant_model import PlantModel
from manway.twin.transforms import planar, planar_error, planar_of, wrap_angle


def perceive(ctx: PhaseContext) -> PerceiveResult:
    """Estimate the compartment pose from the D435i (pose and confidence)."""
    return component(ctx, "perception")(ctx)


def _finite(x: float) -> float | None:
    """A confidence figure to 6 digits (ICP's last digits vary from run to run), None if not finite."""
    return round(float(x), 6) if np.isfinite(x) else None


class Perception:
    def __init__(self, method: str):
        from manway.perception.estimator import estimate_compartment_pose
        from manway.perception.fusion import fuse_depth

        self.method, self.estimate, self.fuse = method, estimate_compartment_pose, fuse_depth
        self._lock = threading.Lock()  # one estimate at a time (the phase's and the service's)

    STALE_S = 0.05  # a frame taken this long before it was asked for (simulated s) is refused

    def __call__(self, ctx: PhaseContext) -> PerceiveResult:
        from manway.perception import active
        from manway.perception.wallfit import WallLayout

        move_and_wait(ctx, keyframe_q(ctx, "perceive"))
        ctx.check_cancel()
        with ctx.sim.access() as twin:
            truth = twin.compartment_transform()
            start = twin.base_pose()
            model = twin.model
        obs = PhaseObserver(ctx, self)
        # on a site of several man-ways the as-built fit models the site's wall about the
        # job's (its ends, the other openings: issue #25); else the testbed's
        site = ctx.sim.twin.site
        wall = WallLayout.of_site(site) if site is not None and len(site.manways) > 1 else None

        def estimate(frame, calibration=None):
            ctx.check_cancel()
            with self._lock:
                est = self.estimate(frame, method=self.method, calibration=calibration, wall=wall)
            return est if ctx.sim.estimate_filter is None else ctx.sim.estimate_filter(est)

        sess = active.perceive(obs, estimate, model)
        rejected = obs.rejected + [line for line in sess.log if "refused" in line or "failed" in line]
        if sess.estimate is None:
            raise NotFoundError(f"no confirmed compartment pose ({self.method}): {sess.reason}")
        est = sess.estimate
        t = est.transform()
        comp_w = planar_of(t)  # from here on, the run's motion is verified against this pose
        truth_w = planar_of(truth)  # the twin's truth, for the operator only (the phases act on the estimate)
        err = planar_error(comp_w, truth_w)
        # the compartment as this run now knows it: the perceived pose and the wall the fit
        # took (the design's where the method fits none); never the twin's truth
        plant = PlantModel.from_perception(comp_w, est.checks.get("as_built"), ctx.run_id,
                                           site=ctx.sim.twin.site)
        return PerceiveResult(
            plant_model=plant,
            method=self.method, compartment_w=world(comp_w), pose_w=Pose.of(Frame.WORLD, t),
            network_pose_w=None if est.dope_candidate is None else Pose.of(Frame.WORLD, est.dope_candidate),
            fitness=_finite(est.fitness), rmse_m=_finite(est.rmse_m),
            timing_ms={k: round(float(v), 2) for k, v in est.timing_ms.items()},
            frames=sess.frames, fused_frames=sess.fused, rejected=rejected,
            camera_check=CameraCheck.model_validate(sess.camera) if sess.camera else None,
            views=sess.views, log=sess.log,
            checks=_checks(est.checks),
            error_vs_twin_m=err.translation_m, yaw_error_vs_twin_deg=err.yaw_deg,
            error_rate_pct=table4.rate_record(start, truth_w, comp_w))  # Table 4, from the base

    def estimate_now(self, sim, method: str | None = None, frames: int = 1) -> PerceptionEstimate:
        """``POST /api/perception/estimate``: one estimate with ``method`` (default: the
        configured one) from ``frames`` frames of the camera as it looks now (a burst of one
        instant; more than one are fused by the per-pixel median depth); nothing moves,
        nothing is remembered."""
        from manway.perception.train import DEFAULT_CHECKPOINT

        method = method or self.method
        if method in ("hybrid", "dope") and not DEFAULT_CHECKPOINT.exists():
            raise UnavailableError(f"{DEFAULT_CHECKPOINT.name} has not been trained yet (manway train pose); "
                                   "method icp needs no network")
        shots = sim.render_burst(frames)
        frame = shots[0] if frames == 1 else self.fuse(shots)
        with sim.access() as twin:
            truth = planar_of(twin.compartment_transform())
        with self._lock:
            est = self.estimate(frame, method=method)
        pose = comp = err = None
        if est.found:
            t = est.transform()
            pose, comp = Pose.of(Frame.WORLD, t), planar_of(t)
            err = planar_error(comp, truth)
        return PerceptionEstimate(
            found=est.found, reason=est.reason, method=method, pose_w=pose,
            compartment_w=None if comp is None else world(comp), fitness=_finite(est.fitness),
            rmse_m=_finite(est.rmse_m), timing_ms={k: round(float(v), 2) for k, v in est.timing_ms.items()},
            frames=frames, sim_time_s=frame.sim_time_s, error_vs_twin_m=None if err is None else err.translation_m,
            yaw_error_vs_twin_deg=None if err is None else err.yaw_deg)



class PhaseObserver:
    """The robot as a perception session sees it in PERCEIVE (:class:`perception.active.Observer`):
    fresh frames (a stale one is refused), the camera check pose (verified there and back),
    and verified moves to a view."""

    TURN_RATE, SPEED = 0.5, 0.25  # rad/s and m/s of a view move
    MARGIN_M = 0.15  # sensed obstacles must stay this far from the footprint

    def __init__(self, ctx: PhaseContext, owner: Perception):
        self.ctx, self.owner = ctx, owner
        self.rejected: list[str] = []
        self.last = None
        self.n = 0

    def frame(self):
        ctx = self.ctx
        with ctx.sim.access() as twin:
            t_asked = twin.time
        frame = ctx.sim.render_rgbd()
        self.n += 1
        age = t_asked - frame.sim_time_s
        if age > self.owner.STALE_S:
            self.rejected.append(f"frame {self.n}: stale ({age:.2f} s old)")
            return None
        self.last = frame
        return frame

    def check_frame(self):
        ctx = self.ctx
        frame = None
        try:
            move_and_wait(ctx, keyframe_q(ctx, "camera_check"))
            for _ in range(3):  # a stale frame is refused: take another
                frame = self.frame()
                if frame is not None:
                    break
            with ctx.sim.access() as twin:
                base = planar(*twin.base_pose())
        finally:
            move_and_wait(ctx, keyframe_q(ctx, "perceive"))
        return None if frame is None else (frame, base)

    def move_to(self, view):
        """Turn towards the view, drive straight to it, turn to its heading, then tilt the arm;
        each base move checked against the sensed obstacles, then by the motion module."""
        from manway.perception.active import obstacle_points, path_clear
        from manway.perception.dataset import base_pose_for_camera, view_arm_q
        from manway.planning.navigation import Footprint
        from manway.server.task.motion import MIN_BASE_DURATION_S, predict_base_path

        ctx = self.ctx
        with ctx.sim.access() as twin:
            q_view = view_arm_q(twin, 0.0, view.tilt_rad)
            goal = base_pose_for_camera(twin.model, q_view, view.cam_xy, view.heading_rad)
            pose = twin.base_pose()
            q_now = twin.state().q
        with ctx.motion.exclusive() as checker:
            fp = Footprint.with_arm(checker, q_now)
        rough = None if view.around_w is None else planar(*view.around_w)
        from manway.twin.assets_gen import job_stands_c

        pts = obstacle_points(self.last, rough, stands=job_stands_c(ctx.sim.twin.site)) if self.last is not None \
            else np.zeros((0, 2))
        d = goal[:2] - pose[:2]
        dist = float(np.linalg.norm(d))
        moves = []
        if dist > 0.05:
            head = float(np.arctan2(d[1], d[0]))
            moves += [(0.0, float(wrap_angle(head - pose[2]))), (dist, 0.0)]
            pose_mid = head
        else:
            pose_mid = float(pose[2])
        moves.append((0.0, float(wrap_angle(goal[2] - pose_mid))))
        try:
            for lin, ang in moves:
                if abs(lin) < 1e-3 and abs(ang) < 1e-3:
                    continue
                with ctx.sim.access() as twin:
                    p0 = twin.base_pose()
                v, w = (self.SPEED, 0.0) if lin else (0.0, self.TURN_RATE * np.sign(ang))
                dur = lin / self.SPEED if lin else abs(ang) / self.TURN_RATE
                if dur < MIN_BASE_DURATION_S:
                    continue  # shorter than the base can be commanded (a closer look's residual turn on seed
                    # 74101 was 3.5 ms and failed PERCEIVE on the motion module's check)
                ok, gap = path_clear(predict_base_path(p0, v, w, dur), pts, fp.front, fp.back, fp.half_width,
                                     self.MARGIN_M)
                if not ok:
                    return f"something stands in the way ({gap * 100:.0f} cm from the footprint)"
                ctx.check_cancel()
                ctx.motion.move_base(v, w, dur, compartment_w=view.around_w)
                ctx.motion.wait_idle(dur + 5.0, ctx.cancel)
            move_and_wait(ctx, q_view)
        except (VerificationError, LimitError, StateError, PlanningError) as e:
            return str(e)
        return None


def _checks(checks: dict) -> PerceptionChecks | None:
    """The accepted estimate's checks, typed (None for a method without the gate: dope, icp)."""
    keys = ("source", "gate", "as_built", "floor")
    if not all(k in checks for k in keys):
        return None
    return PerceptionChecks.model_validate({k: checks[k] for k in keys})
