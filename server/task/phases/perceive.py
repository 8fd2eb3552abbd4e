"""PERCEIVE: the compartment's pose from the D435i (the ``perception`` component).

Move the arm to the ``perceive`` keyframe (verified), take D435i frames and run
:func:`perception.estimator.estimate_compartment_pose` with the configured method until two
frames agree; when every single frame fails, fuse still frames (:mod:`perception.fusion`).
``hybrid`` (default) and ``dope`` need the trained network
(``perception/models/dope_compartment.pt``); ``icp`` is the paper's ICP-alone baseline.
"""

from __future__ import annotations

import numpy as np

from server.task import table4
from server.task.context import PhaseContext
from server.task.phases.common import component, keyframe_q, move_and_wait, yaw_of
from twin.errors import InvalidInputError, NotFoundError
from twin.transforms import wrap_angle


def perceive(ctx: PhaseContext) -> dict:
    """Estimate the compartment pose from the D435i (pose and confidence)."""
    return component(ctx, "perception")(ctx)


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
        out["compartment_w"] = [float(t[0, 3]), float(t[1, 3]), yaw_of(t[:3, :3])]
        # from here on, motion is verified against the perceived compartment, not the twin's
        ctx.motion.checker.assumed_compartment = tuple(out["compartment_w"])
        # the twin's ground truth, for the operator only (the phases act on the estimate)
        out["error_vs_twin_m"] = float(np.linalg.norm(t[:3, 3] - truth[:3, 3]))
        out["yaw_error_vs_twin_deg"] = float(np.degrees(abs(wrap_angle(yaw_of(t[:3, :3]) - yaw_of(truth[:3, :3])))))
        truth_w = [truth[0, 3], truth[1, 3], yaw_of(truth[:3, :3])]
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
        ang = float(np.degrees(abs(wrap_angle(yaw_of(ta[:3, :3]) - yaw_of(tb[:3, :3])))))
        return d <= self.AGREE_M and ang <= self.AGREE_DEG

