"""PERCEIVE: the compartment's pose from the D435i (the ``perception`` component).

Move the arm to the ``perceive`` keyframe (verified), take D435i frames and run
:func:`perception.estimator.estimate_compartment_pose` with the configured method until two
frames agree; when every single frame fails, fuse still frames (:mod:`perception.fusion`).
``hybrid`` (default) and ``dope`` need the trained network
(``perception/models/dope_compartment.pt``); ``icp`` is the paper's ICP-alone baseline.
"""

from __future__ import annotations

import threading

import numpy as np

from server.task import table4
from server.task.context import PhaseContext
from server.task.models import Frame, PerceiveResult, PerceptionEstimate, Pose, world
from server.task.phases.common import component, keyframe_q, move_and_wait
from twin.errors import InvalidInputError, NotFoundError, UnavailableError
from twin.transforms import planar_error, planar_of


def perceive(ctx: PhaseContext) -> PerceiveResult:
    """Estimate the compartment pose from the D435i (pose and confidence)."""
    return component(ctx, "perception")(ctx)


def _finite(x: float) -> float | None:
    """A confidence figure to 6 digits (ICP's last digits vary from run to run), None if not finite."""
    return round(float(x), 6) if np.isfinite(x) else None


class Perception:
    def __init__(self, method: str):
        from perception.estimator import estimate_compartment_pose
        from perception.fusion import fuse_depth

        self.method, self.estimate, self.fuse = method, estimate_compartment_pose, fuse_depth
        self._lock = threading.Lock()  # one estimate at a time (the phase's and the service's)

    ATTEMPTS = 4  # single frames tried before fusing
    FUSED_ATTEMPTS, FUSE_FRAMES = 2, 8  # then fused sets of 8 frames (perception/fusion.py)
    STALE_S = 0.05  # a frame taken this long before it was asked for (simulated s) is refused
    AGREE_M, AGREE_DEG = 0.02, 1.0  # two estimates from two frames must agree this well

    def __call__(self, ctx: PhaseContext) -> PerceiveResult:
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
        comp_w = planar_of(t)  # from here on, the run's motion is verified against this pose
        truth_w = planar_of(truth)  # the twin's truth, for the operator only (the phases act on the estimate)
        err = planar_error(comp_w, truth_w)
        return PerceiveResult(
            method=self.method, compartment_w=world(comp_w), pose_w=Pose.of(Frame.WORLD, t),
            network_pose_w=None if est.dope_candidate is None else Pose.of(Frame.WORLD, est.dope_candidate),
            fitness=_finite(est.fitness), rmse_m=_finite(est.rmse_m),
            timing_ms={k: round(float(v), 2) for k, v in est.timing_ms.items()},
            frames=attempt, fused_frames=fused, rejected=rejected,
            error_vs_twin_m=err.translation_m, yaw_error_vs_twin_deg=err.yaw_deg,
            error_rate_pct=table4.rate_record(start, truth_w, comp_w))  # Table 4, from the base

    def estimate_now(self, sim, method: str | None = None, frames: int = 1) -> PerceptionEstimate:
        """``POST /api/perception/estimate``: one estimate with ``method`` (default: the
        configured one) from ``frames`` frames of the camera as it looks now (a burst of one
        instant; more than one are fused by the per-pixel median depth); nothing moves,
        nothing is remembered."""
        from perception.train import DEFAULT_CHECKPOINT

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
        with self._lock:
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
        d, ang = planar_error(planar_of(a.transform()), planar_of(b.transform()))
        return d <= self.AGREE_M and ang <= self.AGREE_DEG

