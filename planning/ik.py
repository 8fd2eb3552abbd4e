"""Closed-form inverse kinematics of the Doosan M1013, vectorised over many poses.

The M1013 (modified DH, ``twin.constants.DH_TABLE``) is a 6R arm with a shoulder offset
(d2 = 0.0345 m along the joint-2 axis), parallel joints 2 and 3, no elbow offset and a
spherical wrist (axes 4, 5, 6 meet in one point, the wrist centre; the flange lies
d6 = 0.121 m beyond it along the flange z axis). That geometry decouples position and
orientation:

1. wrist centre ``p_w = p_tcp - (d6 + tool) z_tcp`` (the TCP is ``TOOL_FROM_FLANGE``
   beyond the flange, 0.11 m along flange z);
2. joint 1 puts ``p_w`` in the arm plane, which sits d2 off the joint-1 axis: two roots
   (the *shoulder* branch: front / back);
3. joints 2 and 3 form a planar two-link arm (a2 = 0.620 m, d4 = 0.559 m): two roots
   (the *elbow* branch: sign of q3);
4. joints 4, 5, 6 are the ZYZ-like Euler angles of ``R_36 = R_03^T R_06``: two roots
   (the *wrist* branch: sign of q5).

That gives up to 8 geometric branches per pose. Each of joints 1, 2, 4, 5, 6 may also
turn by +-2 pi within its +-360 deg range, so one branch stands for up to 2^5 = 32 joint
vectors with the same geometry (joint 3, +-160 deg, has no such variant). ``solve_ik``
returns them all; ``ik_branches`` returns the 8 geometric branches only (what collision
checks need).

Every returned solution is verified by forward kinematics (position error <= ``tol_m``,
rotation error <= ``tol_rad``) and lies within the joint limits: a pose that cannot be
reached yields no solution, never an approximate one. Near singular poses (wrist centre on
the joint-1 axis, elbow straight, q5 = 0) two branches coincide; at q5 = 0 exactly, q4 is
set to 0 and q6 carries the wrist rotation.

Units: metres and radians. Poses are 4 x 4 homogeneous transforms of the TCP in the arm
base frame (where the DH chain starts), shape ``(4, 4)`` or ``(N, 4, 4)``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from manway.twin import constants as c
from manway.twin.errors import InvalidInputError, PlanningError
from manway.twin.kinematics import TOOL_FROM_FLANGE

D1 = float(c.DH_TABLE[0, 2])  # base to shoulder height [m]
D2 = float(c.DH_TABLE[1, 2])  # shoulder offset along the joint-2 axis [m]
A2 = float(c.DH_TABLE[2, 1])  # upper arm [m]
D4 = float(c.DH_TABLE[3, 2])  # forearm (elbow to wrist centre) [m]
D6 = float(c.DH_TABLE[5, 2])  # wrist centre to flange [m]
N_BRANCHES = 8
SHOULDER_BIT, ELBOW_BIT, WRIST_BIT = 1, 2, 4

_TWO_PI = 2.0 * np.pi
_LIMIT_EPS = 1e-9  # [rad] numerical slack at the joint limits


@dataclass(frozen=True)
class IKSolutions:
    """All IK solutions of a batch of poses, flattened.

    ``q`` (M, 6) [rad]; ``pose_index`` (M,) the index of the pose each solves;
    ``branch`` (M,) the geometric branch 0..7 (bit 0: shoulder back, bit 1: elbow with
    q3 < 0, bit 2: wrist with q5 < 0); solutions of one pose are contiguous.
    """

    q: np.ndarray
    pose_index: np.ndarray
    branch: np.ndarray
    n_poses: int

    def for_pose(self, i: int) -> np.ndarray:
        """``(K, 6)`` solutions of pose ``i`` (K = 0 when it is unreachable)."""
        return self.q[self.pose_index == i]

    def counts(self) -> np.ndarray:
        """``(N,)`` number of solutions per pose."""
        return np.bincount(self.pose_index, minlength=self.n_poses)

    def __len__(self) -> int:
        return len(self.q)


def _as_poses(target) -> np.ndarray:
    t = np.asarray(target, dtype=float)
    if t.shape == (4, 4):
        t = t[None]
    if t.ndim != 3 or t.shape[1:] != (4, 4):
        raise InvalidInputError(f"target must be a 4x4 pose or (N, 4, 4) poses, got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise InvalidInputError("target poses must be finite")
    r = t[:, :3, :3]
    ortho = np.abs(np.einsum("nji,njk->nik", r, r) - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero((ortho > 1e-6) | (np.linalg.det(r) < 0))
    if bad.size:
        raise InvalidInputError(f"target[{int(bad[0])}] rotation is not a proper rotation "
                                f"(R^T R - I up to {ortho[bad[0]]:.2e})")
    return t


def _check_limits(limits) -> np.ndarray:
    lim = np.asarray(limits, dtype=float)
    if lim.shape != (6, 2) or not np.all(lim[:, 0] < lim[:, 1]):
        raise InvalidInputError(f"limits must be (6, 2) [rad] with lower < upper, got {lim.shape}")
    return lim


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, _TWO_PI)


def _into_limits(q: np.ndarray, limits: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 2 pi variant of each angle nearest to 0 that lies within the limits, and a mask
    (over the last axis: all joints) of whether one exists."""
    lo, hi = limits[:, 0] - _LIMIT_EPS, limits[:, 1] + _LIMIT_EPS
    out = q.copy()
    ok = (q >= lo) & (q <= hi)
    for k in (-1.0, 1.0):
        alt = q + k * _TWO_PI
        use = ~ok & (alt >= lo) & (alt <= hi)
        out = np.where(use, alt, out)
        ok |= use
    return out, ok.all(axis=-1)


def _r03(q1: np.ndarray, q2: np.ndarray, q3: np.ndarray) -> np.ndarray:
    """Rotation of DH frame 3 in the arm base frame, ``(..., 3, 3)``."""
    # frame 3 = RotZ(q1) RotX(-pi/2) RotZ(q2 - pi/2) RotZ(q3 + pi/2) = RotZ(q1) RotX(-pi/2) RotZ(q2 + q3)
    c1, s1 = np.cos(q1), np.sin(q1)
    c23, s23 = np.cos(q2 + q3), np.sin(q2 + q3)
    r = np.empty(q1.shape + (3, 3))
    # RotX(-pi/2) RotZ(t) = [[c, -s, 0], [0, 0, 1], [-s, -c, 0]]
    r[..., 0, 0], r[..., 0, 1], r[..., 0, 2] = c1 * c23, -c1 * s23, -s1
    r[..., 1, 0], r[..., 1, 1], r[..., 1, 2] = s1 * c23, -s1 * s23, c1
    r[..., 2, 0], r[..., 2, 1], r[..., 2, 2] = -s23, -c23, 0.0
    return r


def ik_branches(target_tcp, tool: np.ndarray = TOOL_FROM_FLANGE,
                limits: np.ndarray = c.JOINT_LIMITS_RAD, tol_m: float = 1e-6,
                tol_rad: float = 1e-6, verify: bool = True,
                checked_input: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The 8 geometric IK branches of each pose.

    ``target_tcp``: (N, 4, 4) (or (4, 4)) TCP poses in the arm base frame [m];
    ``tool``: the TCP in the flange frame (4 x 4). Returns ``q`` (N, 8, 6) [rad], each
    joint the 2 pi variant nearest 0 within ``limits``, and ``valid`` (N, 8) bool: the
    branch exists, lies within the limits and reproduces the pose by forward kinematics
    within ``tol_m`` / ``tol_rad`` (``verify=False`` skips that forward-kinematics check,
    for callers that verify what they keep themselves). Branch index bits: ``SHOULDER_BIT`` (back),
    ``ELBOW_BIT`` (q3 < 0), ``WRIST_BIT`` (q5 < 0). ``checked_input=True``: ``target_tcp`` is
    an (N, 4, 4) float array of finite poses with proper rotations the caller built (the
    IRM's: a rotation about z times one checked target), so the per-pose rotation check (40 %
    of the IK's time on the IRM's 40,000 poses) is skipped; the answers are the same.
    """
    t = np.asarray(target_tcp, dtype=float) if checked_input else _as_poses(target_tcp)
    lim = _check_limits(limits)
    tool = np.asarray(tool, dtype=float)
    if tool.shape != (4, 4):
        raise InvalidInputError(f"tool must be a 4x4 transform, got {tool.shape}")
    n = len(t)
    flange = t @ np.linalg.inv(tool)
    r06 = flange[:, :3, :3]
    pw = flange[:, :3, 3] - D6 * r06[:, :, 2]
    px, py, pz = pw[:, 0], pw[:, 1], pw[:, 2] - D1

    q = np.zeros((n, N_BRANCHES, 6))
    valid = np.ones((n, N_BRANCHES), bool)
    # joint 1: r sin(phi - q1) = d2
    rxy = np.hypot(px, py)
    ok1 = rxy >= D2
    phi = np.arctan2(py, px)
    alpha = np.arcsin(np.clip(D2 / np.maximum(rxy, 1e-300), -1.0, 1.0))
    q1s = np.stack([phi - alpha, phi - np.pi + alpha], axis=1)  # (N, 2): front, back
    # joints 2, 3: w + i u = e^{i q2} (a2 + d4 e^{i q3})
    for sh in range(2):
        q1 = q1s[:, sh]
        u = np.cos(q1) * px + np.sin(q1) * py
        w = pz
        cos3 = (u * u + w * w - A2 * A2 - D4 * D4) / (2 * A2 * D4)
        ok3 = ok1 & (np.abs(cos3) <= 1.0 + 1e-12)
        q3a = np.arccos(np.clip(cos3, -1.0, 1.0))
        for el in range(2):
            q3 = q3a if el == 0 else -q3a
            q2 = np.arctan2(u, w) - np.arctan2(D4 * np.sin(q3), A2 + D4 * np.cos(q3))
            r36 = np.matmul(np.swapaxes(_r03(q1, q2, q3), -1, -2), r06)
            c5 = np.clip(-r36[:, 1, 2], -1.0, 1.0)
            s5 = np.sqrt(np.maximum(0.0, 1.0 - c5 * c5))
            for wr in range(2):
                s = s5 if wr == 0 else -s5
                q5 = np.arctan2(s, c5)
                sing = s5 < 1e-10
                q4 = np.where(sing, 0.0, np.arctan2(s * r36[:, 2, 2], s * r36[:, 0, 2]))
                q6 = np.arctan2(-s * r36[:, 1, 1], s * r36[:, 1, 0])
                # q5 = 0: R00 = cos(q4 + q6), R20 = sin(q4 + q6); q5 = pi: R00 = -cos(q6 - q4)
                q6_sing = np.where(c5 > 0, np.arctan2(r36[:, 2, 0], r36[:, 0, 0]),
                                   np.arctan2(r36[:, 2, 0], -r36[:, 0, 0]))
                q6 = np.where(sing, q6_sing, q6)
                b = sh * SHOULDER_BIT + el * ELBOW_BIT + wr * WRIST_BIT
                q[:, b] = np.stack([q1, q2, q3, q4, q5, q6], axis=1)
                valid[:, b] = ok3
    q = _wrap(q)
    q, in_lim = _into_limits(q, lim)
    valid &= in_lim
    if not verify:
        return q, valid
    # verify by forward kinematics: no approximate answers
    got_p, got_r = _fk_closed(q, tool)
    dp = np.linalg.norm(got_p - t[:, None, :3, 3], axis=-1)
    cos = ((got_r * t[:, None, :3, :3]).sum(axis=(-1, -2)) - 1.0) / 2.0
    dr = np.arccos(np.clip(cos, -1.0, 1.0))
    valid &= (dp <= tol_m) & (dr <= tol_rad)
    return q, valid


def _fk_closed(q: np.ndarray, tool: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TCP position (..., 3) and rotation (..., 3, 3) of ``q`` (..., 6) from the same
    decoupled geometry (elementwise; equal to ``twin.kinematics.tcp_pose``, which the tests
    check)."""
    q1, q2, q3, q4, q5, q6 = np.moveaxis(q, -1, 0)
    c4, s4, c5, s5, c6, s6 = np.cos(q4), np.sin(q4), np.cos(q5), np.sin(q5), np.cos(q6), np.sin(q6)
    r36 = np.empty(q.shape[:-1] + (3, 3))
    r36[..., 0, 0] = c4 * c5 * c6 - s4 * s6
    r36[..., 0, 1] = -c4 * c5 * s6 - s4 * c6
    r36[..., 0, 2] = c4 * s5
    r36[..., 1, 0] = s5 * c6
    r36[..., 1, 1] = -s5 * s6
    r36[..., 1, 2] = -c5
    r36[..., 2, 0] = s4 * c5 * c6 + c4 * s6
    r36[..., 2, 1] = -s4 * c5 * s6 + c4 * c6
    r36[..., 2, 2] = s4 * s5
    r06 = np.matmul(_r03(q1, q2, q3), r36)
    x1 = A2 * np.sin(q2) + D4 * np.sin(q2 + q3)
    z = D1 + A2 * np.cos(q2) + D4 * np.cos(q2 + q3)
    c1, s1 = np.cos(q1), np.sin(q1)
    pw = np.stack([c1 * x1 - s1 * D2, s1 * x1 + c1 * D2, z], axis=-1)
    flange_p = pw + D6 * r06[..., :, 2]
    p = flange_p + r06 @ tool[:3, 3]
    return p, r06 @ tool[:3, :3]


def joint_variants(q, limits: np.ndarray = c.JOINT_LIMITS_RAD) -> tuple[np.ndarray, np.ndarray]:
    """Every joint vector equal to a row of ``q`` (M, 6) modulo 2 pi per joint that lies
    within ``limits``. Returns ``(variants (K, 6), source_row (K,))``, rows grouped by
    source in order."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    lim = _check_limits(limits)
    lo, hi = lim[:, 0] - _LIMIT_EPS, lim[:, 1] + _LIMIT_EPS
    base = q - _TWO_PI * np.round(q / _TWO_PI)  # in [-pi, pi]
    opts = []
    for j in range(6):
        cand = base[:, j, None] + _TWO_PI * np.array([-1.0, 0.0, 1.0])
        opts.append((cand, (cand >= lo[j]) & (cand <= hi[j])))
    outs, srcs = [], []
    for ks in itertools.product(range(3), repeat=6):
        ok = np.ones(len(q), bool)
        for j, k in enumerate(ks):
            ok &= opts[j][1][:, k]
        if ok.any():
            rows = np.flatnonzero(ok)
            outs.append(np.stack([opts[j][0][rows, k] for j, k in enumerate(ks)], axis=1))
            srcs.append(rows)
    if not outs:
        return np.zeros((0, 6)), np.zeros(0, int)
    v, s = np.concatenate(outs), np.concatenate(srcs)
    order = np.argsort(s, kind="stable")
    return v[order], s[order]


def variant_count(q, limits: np.ndarray = c.JOINT_LIMITS_RAD) -> np.ndarray:
    """``(M,)`` how many 2 pi joint variants of each row of ``q`` (M, 6) lie in the limits."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    lim = _check_limits(limits)
    base = q - _TWO_PI * np.round(q / _TWO_PI)
    count = np.ones(len(q), int)
    for j in range(6):
        cand = base[:, j, None] + _TWO_PI * np.array([-1.0, 0.0, 1.0])
        count *= ((cand >= lim[j, 0] - _LIMIT_EPS) & (cand <= lim[j, 1] + _LIMIT_EPS)).sum(1)
    return count


def solve_ik(target_tcp, variants: bool = True, tool: np.ndarray = TOOL_FROM_FLANGE,
             limits: np.ndarray = c.JOINT_LIMITS_RAD) -> IKSolutions:
    """Every IK solution of each TCP pose ``target_tcp`` (N, 4, 4) (arm base frame, m).

    With ``variants`` (default) the +-2 pi variants of the joints are included (up to
    8 x 32 = 256 per pose with the M1013's +-360 deg joints); without, one joint vector per
    geometric branch. Poses out of reach give no rows. See :class:`IKSolutions`.
    """
    t = _as_poses(target_tcp)
    q, valid = ik_branches(t, tool, limits)
    pose, br = np.nonzero(valid)
    qs = q[pose, br]
    if variants and len(qs):
        qs, src = joint_variants(qs, limits)
        pose, br = pose[src], br[src]
    return IKSolutions(q=qs, pose_index=pose.astype(int), branch=br.astype(int), n_poses=len(t))


def solve_ik_pose(target_tcp, q_ref=None, variants: bool = True,
                  tool: np.ndarray = TOOL_FROM_FLANGE,
                  limits: np.ndarray = c.JOINT_LIMITS_RAD) -> np.ndarray:
    """``(K, 6)`` solutions [rad] of one TCP pose (4 x 4, arm base frame); sorted by
    distance (max-norm) to ``q_ref`` (6,) when given. K = 0 when it is out of reach."""
    t = np.asarray(target_tcp, dtype=float)
    if t.shape != (4, 4):
        raise InvalidInputError(f"target_tcp must be a 4x4 pose, got {t.shape}")
    sols = solve_ik(t, variants, tool, limits).q
    if q_ref is not None and len(sols):
        from manway.twin.errors import check_finite

        ref = check_finite("q_ref", q_ref, (6,))
        sols = sols[np.argsort(np.abs(sols - ref).max(axis=1), kind="stable")]
    return sols


def nearest_ik(target_tcp, q_ref, tool: np.ndarray = TOOL_FROM_FLANGE,
               limits: np.ndarray = c.JOINT_LIMITS_RAD) -> np.ndarray:
    """The solution (6,) [rad] of one pose nearest ``q_ref`` (max-norm over joints);
    raises PlanningError when the pose is out of reach."""
    sols = solve_ik_pose(target_tcp, q_ref, True, tool, limits)
    if not len(sols):
        p = np.asarray(target_tcp, float)[:3, 3]
        raise PlanningError(f"no IK solution: TCP pose at {np.round(p, 4).tolist()} m (arm base "
                            f"frame) is out of reach or outside the joint limits")
    return sols[0]
