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

from manway.planning.ik import nearest_ik
from manway.planning.trajectory import VerifiedTrajectory, verify
from manway.twin import constants as c
from manway.twin.collision import CollisionChecker
from manway.twin.errors import InvalidInputError, PlanningError, VerificationError

PRE_GRASP_M = 0.12  # TCP above the grip face before and after the descent
TOUCH_M = 0.001  # TCP above the expected face at the end of the planned descent
GUARD_STEP_M = 0.001  # extra descent per step while no seal forms
GUARD_MAX_M = 0.006  # ... at most this far below the planned touch point
APPROACH_SPEED = 0.6  # fraction of the velocity limits
DESCENT_SPEED = 0.08

CARRY_BACK_M = 0.30  # the held dam is drawn back from the front wall before the swing home
LOOK_HEIGHT_M = 0.45  # TCP above the expected face when the camera locates the dam (>= 0.3 m range)
# The grip face on the testbed's stand, in C: the stand's top centre plus the dam's thickness
# (a site's job's stand: :func:`grip_face_c`).
GRIP_FACE_C = np.array([*c.STAND_CENTER_C, c.STAND_SIZE_M[2] + c.DAM_SIZE_M[2]])
MIN_FACE_POINTS = 300
FACE_BAND_M = 0.004  # the grip face's points: within this of its height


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


def _stand(stand) -> tuple[np.ndarray, float]:
    """``stand`` (``((x, y) in C [m], (length, width, height) [m])``, the job's stand:
    :func:`twin.assets_gen.job_stand_c`; None: the testbed's) as its centre (2,) and height."""
    if stand is None:
        return np.asarray(c.STAND_CENTER_C, float), float(c.STAND_SIZE_M[2])
    centre, size = stand
    centre = np.asarray(centre, float)
    if centre.shape != (2,) or len(size) != 3 or not np.all(np.isfinite(centre)) or not 0.0 < float(size[2]) <= 2.0:
        raise InvalidInputError(f"stand must be ((x, y) [m], (length, width, height) [m]) with a height in "
                                f"(0, 2] m, got {stand!r}")
    return centre, float(size[2])


def grip_face_c(stand=None) -> np.ndarray:
    """(3,) the dam's grip face centre in C [m] on ``stand`` (:func:`_stand`; None: the
    testbed's, :data:`GRIP_FACE_C`): its top centre plus the dam's thickness."""
    centre, h = _stand(stand)
    return np.array([*centre, h + c.DAM_SIZE_M[2]])


def nominal_face_w(t_world_c: np.ndarray, stand=None) -> np.ndarray:
    """Where the dam's grip face should be (4 x 4, world; z = face normal, x = long side)
    for the compartment at ``t_world_c``: centred on the job's stand ``stand`` (``((x, y)
    in C, size)``: :func:`twin.assets_gen.job_stand_c`; None: the testbed's)."""
    t = np.eye(4)
    t[:3, :3] = t_world_c[:3, :3]
    t[:3, 3] = t_world_c[:3, :3] @ grip_face_c(stand) + t_world_c[:3, 3]
    return t


def grip_tcp_pose_w(face_w: np.ndarray, height_m: float, flip: bool = False) -> np.ndarray:
    """World TCP pose (4 x 4) ``height_m`` above the grip face ``face_w`` (4 x 4), tool axis
    down, the tool x axis along the dam's long side (``flip``: turned 180 deg about it)."""
    r = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    if flip:
        r = r @ np.diag([-1.0, -1.0, 1.0])
    t = np.eye(4)
    t[:3, :3] = face_w[:3, :3] @ r
    t[:3, 3] = face_w[:3, :3] @ np.array([0, 0, height_m]) + face_w[:3, 3]
    return t


def locate_dam(points_w: np.ndarray, expected_face_w: np.ndarray, camera_w: np.ndarray | None = None,
               k=None) -> np.ndarray:
    """The dam's grip face (4 x 4, world) from depth points ``points_w`` (N, 3) [m] seen from
    above: the points 2-4.5 cm above the stand top within 20 cm of where the face should be,
    of those the top face's (within :data:`FACE_BAND_M` of their upper cluster: the dam's
    side faces, seen at a grazing angle from the wrist camera's 7 cm offset, drew the centroid
    ~0.4 mm their way); height from their mean (the median snapped to the depth's 1 mm
    quantum, 0.4 mm high), yaw from their principal axis (the long side, the one nearest the
    expected yaw), centre from their centroid, moved back by the half pixel in u and in v the
    face's outline loses unevenly beside its depth edges (:data:`twin.camera.EDGE_LOSS_PX`:
    two pixels on its left, one on its right, one above, none below) where the depth
    camera's pose ``camera_w`` (4 x 4, OpenCV convention) and intrinsics ``k`` are given.
    Raises NotFoundError when the face is not seen."""
    from manway.twin.camera import EDGE_LOSS_PX
    from manway.twin.errors import NotFoundError

    pts = np.asarray(points_w, float).reshape(-1, 3)
    exp = expected_face_w[:3, 3]
    top = exp[2] - c.DAM_SIZE_M[2]
    near = np.linalg.norm(pts[:, :2] - exp[:2], axis=1) < 0.20
    sel = pts[near & (pts[:, 2] > top + 0.02) & (pts[:, 2] < top + 0.045)]
    if len(sel) >= MIN_FACE_POINTS:
        z_face = float(np.percentile(sel[:, 2], 75))  # the top face holds most of them
        sel = sel[np.abs(sel[:, 2] - z_face) < FACE_BAND_M]
    if len(sel) < MIN_FACE_POINTS:
        raise NotFoundError(f"the dam's grip face is not seen on its stand ({len(sel)} depth points "
                            f"where at least {MIN_FACE_POINTS} are needed)")
    centre3 = sel.mean(axis=0)
    if camera_w is not None and k is not None:
        left, right, above, below = EDGE_LOSS_PX
        p_cam = np.linalg.inv(camera_w)[:3, :3] @ (centre3 - camera_w[:3, 3])
        shift_px = np.array([(left - right) / 2.0, (above - below) / 2.0])  # where the lost pixels move the centroid
        d_cam = np.array([shift_px[0] * p_cam[2] / k.fx, shift_px[1] * p_cam[2] / k.fy, 0.0])
        centre3 = centre3 + camera_w[:3, :3] @ d_cam
    centre = centre3[:2]
    cov = np.cov((sel[:, :2] - sel[:, :2].mean(axis=0)).T)
    axis = np.linalg.eigh(cov)[1][:, -1]
    yaw = np.arctan2(axis[1], axis[0])
    yaw_exp = np.arctan2(expected_face_w[1, 0], expected_face_w[0, 0])
    yaw = yaw_exp + ((yaw - yaw_exp + np.pi / 2) % np.pi - np.pi / 2)  # the long side, nearest
    t = np.eye(4)
    cy, sy = np.cos(yaw), np.sin(yaw)
    t[:3, :3] = [[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]]
    t[:3, 3] = [centre[0], centre[1], float(sel[:, 2].mean())]
    return t


def _chain(t_arm_w: np.ndarray, poses_w: list[np.ndarray], q0: np.ndarray) -> np.ndarray:
    """IK of a sequence of poses, each solution nearest the previous: (K, 6) [rad]."""
    qs, q = [], q0
    for pose in poses_w:
        q = nearest_ik(t_arm_w @ pose, q)
        qs.append(q)
    return np.array(qs)


def look_configuration(t_world_arm: np.ndarray, expected_face_w: np.ndarray, q_now: np.ndarray,
                       flip: bool = True) -> np.ndarray:
    """Joint angles [rad] that put the camera above the expected grip face, looking down,
    on the IK branch of the grasp below it (so the approach after looking is a short
    descent). Raises PlanningError when out of reach."""
    t_arm_w = np.linalg.inv(t_world_arm)
    q_pre = nearest_ik(t_arm_w @ grip_tcp_pose_w(expected_face_w, PRE_GRASP_M, flip), q_now)
    return nearest_ik(t_arm_w @ grip_tcp_pose_w(expected_face_w, LOOK_HEIGHT_M, flip), q_pre)


def plan_pick(checker: CollisionChecker, t_world_arm: np.ndarray, face_w: np.ndarray,
              q_start: np.ndarray, q_carry: np.ndarray, margin_m: float = 0.01,
              flips: tuple[bool, ...] = (False, True)) -> PickPlan:
    """Plan the pick from ``q_start`` to ``q_carry`` (both (6,) [rad]) with the arm base at
    ``t_world_arm`` and the dam's grip face at ``face_w`` (4 x 4, world: located by
    :func:`locate_dam`, or :func:`nominal_face_w` of the perceived compartment).
    The checker must already hold the scene (base pose, free dam) and is left as found.
    Raises PlanningError when no verified plan exists."""
    t_arm_w = np.linalg.inv(t_world_arm)
    errors = []
    for flip in flips:
        try:
            heights = np.linspace(PRE_GRASP_M, TOUCH_M, 12)
            poses = [grip_tcp_pose_w(face_w, h, flip) for h in heights]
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
                # up to the look height, back from the wall, then across to the carry pose
                high = grip_tcp_pose_w(face_w, LOOK_HEIGHT_M, flip)
                q_high = nearest_ik(t_arm_w @ high, q_pre)
                back = high.copy()
                back[:3, 3] -= CARRY_BACK_M * face_w[:3, 0]  # the face's x: C's x, away from the wall
                q_back = nearest_ik(t_arm_w @ back, q_high)
                carry = verify(np.array([q_pre, q_high, q_back, q_carry]), checker, margin_m, APPROACH_SPEED)
            finally:
                checker.set_holding(False)
            return PickPlan(approach, descend, lift, carry, poses[-1])
        except (PlanningError, VerificationError) as e:
            errors.append(f"{'flipped' if flip else 'straight'} grasp: {e}")
    raise PlanningError("no verified pick: " + "; ".join(errors))


PLACE_GAP_M = 0.002  # the held dam's underside above the stand top when the vacuum is released
RESTING_M = 0.004  # a held dam this close above its place rests there: released where it is


@dataclass(frozen=True)
class PlacePlan:
    """Verified segments that put a held dam back on its stand: ``carry`` from where the
    arm stands to above the stand (drawn back from the wall, as the pick's carry came;
    None when the dam is above its place already), ``lower`` onto it (None when it rests
    there already); ``up`` (K, 6) [rad] is the way straight up off the released dam to the
    pre-grasp height, at ``up_heights_m``; ``high`` and ``back`` the via points from there
    home (the carry's)."""

    carry: VerifiedTrajectory | None
    lower: VerifiedTrajectory | None
    up: np.ndarray
    up_heights_m: np.ndarray
    high: np.ndarray
    back: np.ndarray

    @property
    def duration_s(self) -> float:
        return sum(t.duration_s for t in (self.carry, self.lower) if t is not None)


def place_dam_pose_w(t_world_c: np.ndarray, flip: bool, gap_m: float = PLACE_GAP_M, stand=None) -> np.ndarray:
    """The dam's pose (4 x 4, world) centred on its stand (``stand``: :func:`nominal_face_w`)
    of the compartment at ``t_world_c``, ``gap_m`` [m] above the stand top, long side along
    C's x (``flip``: turned 180 deg about the vertical, the same footprint)."""
    t = np.eye(4)
    r = np.diag([-1.0, -1.0, 1.0]) if flip else np.eye(3)
    t[:3, :3] = t_world_c[:3, :3] @ r
    centre_c = grip_face_c(stand) + [0.0, 0.0, gap_m - c.DAM_SIZE_M[2] / 2]
    t[:3, 3] = t_world_c[:3, :3] @ centre_c + t_world_c[:3, 3]
    return t


def _lifted(t: np.ndarray, h: float) -> np.ndarray:
    out = t.copy()
    out[2, 3] += h
    return out


def plan_place(checker: CollisionChecker, t_world_arm: np.ndarray, t_world_c: np.ndarray,
               t_tcp_dam: np.ndarray, q_start: np.ndarray, margin_m: float = 0.01,
               flips: tuple[bool, ...] = (False, True), stand=None) -> PlacePlan:
    """Plan putting the held dam back on its stand from ``q_start`` (6,) [rad], the arm base
    at ``t_world_arm``, the compartment at ``t_world_c`` (both 4 x 4, world), the dam held at
    ``t_tcp_dam`` (4 x 4, its pose in the TCP frame), onto the job's stand ``stand``
    (:func:`nominal_face_w`; None: the testbed's). The checker must hold the scene with
    the dam held (synced). The carry is verified with the margin, the lowering without it
    (the dam meets the stand), both with the held dam in the query; a dam already above its
    place (stopped in the pick's lift) is lowered straight down. Raises PlanningError when
    no verified plan exists."""
    from manway.twin.kinematics import tcp_pose

    t_arm_w = np.linalg.inv(t_world_arm)
    tcp_now = t_world_arm @ tcp_pose(np.asarray(q_start, float)[None])[0]
    errors, tried = [], []
    for flip in flips:
        tcp_w = place_dam_pose_w(t_world_c, flip, stand=stand) @ np.linalg.inv(t_tcp_dam)
        off = tcp_now[:3, 3] - tcp_w[:3, 3]
        turn = np.degrees(np.arccos(np.clip((np.trace(tcp_w[:3, :3].T @ tcp_now[:3, :3]) - 1) / 2, -1, 1)))
        above = np.hypot(*off[:2]) < 0.02 and -0.005 < off[2] < PRE_GRASP_M + 0.02 and turn < 5.0
        heights = np.linspace(max(off[2], 0.0), 0.0, max(2, int(np.ceil(off[2] / 0.01)) + 1)) if above \
            else np.linspace(PRE_GRASP_M, 0.0, 12)
        poses = [_lifted(tcp_w, h) for h in heights]
        try:
            q_top = q_start if above else nearest_ik(t_arm_w @ poses[0], q_start)
            tried.append((not above, float(np.max(np.abs(q_top - q_start))), flip, above, q_top, poses, heights))
        except PlanningError as e:
            errors.append(f"{'flipped' if flip else 'straight'}: {e}")
    for *_, flip, above, q_top, poses, heights in sorted(tried, key=lambda x: x[:2]):
        try:
            down = _chain(t_arm_w, poses, q_top)
            if above:
                down[0] = q_start
            up_h = np.linspace(0.0, PRE_GRASP_M, 12)
            up = _chain(t_arm_w, [_lifted(poses[-1], h) for h in up_h], down[-1])
            high = _lifted(poses[-1], LOOK_HEIGHT_M)
            back = high.copy()
            back[:3, 3] = high[:3, 3] - CARRY_BACK_M * t_world_c[:3, 0]
            q_high = nearest_ik(t_arm_w @ high, up[-1])
            q_back = nearest_ik(t_arm_w @ back, q_high)
            carry = None if above else verify(np.array([q_start, q_back, q_high, q_top]), checker, margin_m,
                                              APPROACH_SPEED)
            if not above:
                verify(down[heights >= 0.03], checker, margin_m, DESCENT_SPEED * 3)  # full margin up there
            resting = above and heights[0] <= RESTING_M  # stopped just after the seal: it sits there
            lower = None if resting else verify(down, checker, 0.0, DESCENT_SPEED * 3)
            return PlacePlan(carry, lower, up, up_h, q_high, q_back)
        except (PlanningError, VerificationError) as e:
            errors.append(f"{'flipped' if flip else 'straight'}: {e}")
    raise PlanningError("no verified way to put the dam back on its stand: " + "; ".join(errors))
