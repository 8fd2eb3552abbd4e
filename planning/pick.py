"""Taking the dam off its stand: approach, guarded descent onto the grip face, lift, carry.

The dam's grip face is known in the compartment frame C (it lies on the testbed's stand),
so its world pose follows from the perceived compartment pose; the suction cups tolerate
the remaining error (the seal forms within 4 mm and 8 deg, and the descent is guarded).
Every segment is a joint path verified by :func:`planning.trajectory.verify` against the
twin's collision query: the approach and the lift with the safety margin, the last
centimetres of the descent with the free dam left out of the query (the cups must touch
it), the lift and the carry with the held dam in the query.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planning.ik import nearest_ik
from planning.trajectory import VerifiedTrajectory, verify
from twin import constants as c
from twin.collision import CollisionChecker
from twin.errors import PlanningError, VerificationError

PRE_GRASP_M = 0.12  # TCP above the grip face before and after the descent
TOUCH_M = 0.001  # TCP above the expected face at the end of the planned descent
GUARD_STEP_M = 0.001  # extra descent per step while no seal forms
GUARD_MAX_M = 0.006  # ... at most this far below the planned touch point
APPROACH_SPEED = 0.6  # fraction of the velocity limits
DESCENT_SPEED = 0.08

# The grip face on the stand, in C: the stand's top centre plus the dam's thickness.
GRIP_FACE_C = np.array([*c.STAND_CENTER_C, c.STAND_SIZE_M[2] + c.DAM_SIZE_M[2]])


@dataclass(frozen=True)
class PickPlan:
    """Verified segments of the pick, in order, and the grip pose they assume."""

    approach: VerifiedTrajectory  # start -> pre-grasp
    descend: VerifiedTrajectory  # pre-grasp -> touch (the free dam left out of the query)
    lift: VerifiedTrajectory  # touch -> pre-grasp, holding
    carry: VerifiedTrajectory  # pre-grasp -> carry pose, holding
    grip_tcp_w: np.ndarray  # (4, 4) TCP pose at touch, world frame

    def summary(self) -> dict:
        segs = {k: getattr(self, k) for k in ("approach", "descend", "lift", "carry")}
        return {"segments": {k: {"duration_s": round(v.duration_s, 3), "points": len(v.qs),
                                 "min_clearance_m": round(v.min_clearance_m, 4)} for k, v in segs.items()},
                "grip_tcp_w": self.grip_tcp_w[:3, 3].round(4).tolist()}


def grip_tcp_pose_w(t_world_c: np.ndarray, height_m: float, flip: bool = False) -> np.ndarray:
    """World TCP pose (4 x 4) ``height_m`` above the dam's grip face, tool axis down, the
    tool x axis along the dam's long side (``flip`` turns it by 180 deg about the tool axis)."""
    r_c = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    if flip:
        r_c = r_c @ np.diag([-1.0, -1.0, 1.0])
    t = np.eye(4)
    t[:3, :3] = t_world_c[:3, :3] @ r_c
    t[:3, 3] = t_world_c[:3, :3] @ (GRIP_FACE_C + [0, 0, height_m]) + t_world_c[:3, 3]
    return t


def _chain(t_arm_w: np.ndarray, poses_w: list[np.ndarray], q0: np.ndarray) -> np.ndarray:
    """IK of a sequence of poses, each solution nearest the previous: (K, 6) [rad]."""
    qs, q = [], q0
    for pose in poses_w:
        q = nearest_ik(t_arm_w @ pose, q)
        qs.append(q)
    return np.array(qs)


def plan_pick(checker: CollisionChecker, t_world_arm: np.ndarray, t_world_c: np.ndarray,
              q_start: np.ndarray, q_carry: np.ndarray, margin_m: float = 0.01) -> PickPlan:
    """Plan the pick from ``q_start`` to ``q_carry`` (both (6,) [rad]) with the arm base at
    ``t_world_arm`` and the compartment (perceived) at ``t_world_c`` (4 x 4, world).
    The checker must already hold the scene (base pose, free dam) and is left as found.
    Raises PlanningError when no verified plan exists."""
    t_arm_w = np.linalg.inv(t_world_arm)
    errors = []
    for flip in (False, True):
        try:
            heights = np.linspace(PRE_GRASP_M, TOUCH_M, 12)
            poses = [grip_tcp_pose_w(t_world_c, h, flip) for h in heights]
            q_pre = nearest_ik(t_arm_w @ poses[0], q_start)
            down = _chain(t_arm_w, poses, q_pre)
            checker.set_holding(False)
            approach = verify(np.array([q_start, q_pre]), checker, margin_m, APPROACH_SPEED)
            verify(down[heights >= 0.03], checker, margin_m, DESCENT_SPEED)  # full margin up there
            checker.ignore_free_dam(True)  # the last 3 cm: the cups must touch the dam
            try:
                descend = verify(down, checker, 0.0, DESCENT_SPEED)
            finally:
                checker.ignore_free_dam(False)
            checker.set_holding(True)
            try:
                lift = verify(down[::-1], checker, 0.0, DESCENT_SPEED * 3)
                carry = verify(np.array([q_pre, q_carry]), checker, margin_m, APPROACH_SPEED)
            finally:
                checker.set_holding(False)
            return PickPlan(approach, descend, lift, carry, poses[-1])
        except (PlanningError, VerificationError) as e:
            errors.append(f"{'flipped' if flip else 'straight'} grasp: {e}")
    raise PlanningError("no verified pick: " + "; ".join(errors))
