"""Forward kinematics of the arm for a whole path at once, in numpy (MuJoCo's ``mj_kinematics``
body by body, vectorised over the path's points).

Bodies the arm's joints do not move keep the frames of ``data`` (computed once); every body
below an arm joint is composed from its parent as ``mj_kinematics`` does: the body's offset,
then each hinge (rotation about its axis through its anchor by ``qpos - qpos0``) or slide.
Agrees with ``mj_kinematics`` to rounding (~1e-15 m; tests/twin/test_path_collision.py).
"""

from __future__ import annotations

import mujoco
import numpy as np


def _quat_mat(quat: np.ndarray) -> np.ndarray:
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, float))
    return out.reshape(3, 3)


def _skew(axis: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])


def _times(r: np.ndarray, const: np.ndarray) -> np.ndarray:
    """``r @ const`` for a stack ``r`` (N, 3, 3) and one matrix (3, k), as one matrix product."""
    return (r.reshape(-1, 3) @ const).reshape(len(r), 3, -1)


class PathKinematics:
    """Geom frames along paths of arm configurations, for one model."""

    def __init__(self, model: mujoco.MjModel, arm_qpos: np.ndarray):
        m = model
        arm = {int(a): i for i, a in enumerate(np.asarray(arm_qpos).tolist())}
        self.model = m
        moved = np.zeros(m.nbody, bool)
        self.bodies: list[tuple[int, list[tuple[int, int | None, int]]]] = []  # (body, [(type, arm index, joint)])
        self.supported = True
        for b in range(1, m.nbody):
            joints = [j for j in range(m.njnt) if m.jnt_bodyid[j] == b]
            arm_joint = any(int(m.jnt_qposadr[j]) in arm for j in joints)
            moved[b] = arm_joint or moved[m.body_parentid[b]]
            if not moved[b]:
                continue
            if m.body_mocapid[b] >= 0:
                self.supported = False
            spec = []
            for j in joints:
                t = int(m.jnt_type[j])
                if t not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
                    self.supported = False
                spec.append((t, arm.get(int(m.jnt_qposadr[j])), j))
            self.bodies.append((b, spec))
        self.moved = moved

    def geom_frames(self, data: mujoco.MjData, q: np.ndarray, geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(N, G, 3)`` positions [m] and ``(N, G, 3, 3)`` rotations of ``geoms`` at the
        configurations ``q`` (N, 6) [rad], the rest of the state from ``data`` (whose frames
        must be current, e.g. after ``mj_kinematics``)."""
        m, n = self.model, len(q)
        pos: dict[int, np.ndarray] = {}
        rot: dict[int, np.ndarray] = {}

        def frame(b):
            if b in pos:
                return pos[b], rot[b]
            return np.tile(data.xpos[b], (n, 1)), np.tile(data.xmat[b].reshape(3, 3), (n, 1, 1))

        for b, spec in self.bodies:
            pp, pr = frame(int(m.body_parentid[b]))
            p = pp + _times(pr, m.body_pos[b][:, None])[:, :, 0]
            r = _times(pr, _quat_mat(m.body_quat[b]))
            for t, ai, j in spec:
                value = (q[:, ai] if ai is not None else np.full(n, data.qpos[m.jnt_qposadr[j]]))
                value = value - m.qpos0[m.jnt_qposadr[j]]
                if t == mujoco.mjtJoint.mjJNT_SLIDE:
                    p = p + _times(r, m.jnt_axis[j][:, None])[:, :, 0] * value[:, None]
                    continue
                anchor = p + _times(r, m.jnt_pos[j][:, None])[:, :, 0]
                k = _skew(m.jnt_axis[j] / np.linalg.norm(m.jnt_axis[j]))  # Rodrigues: I + sin K + (1 - cos) K^2
                rk = _times(r, np.concatenate([k, k @ k], axis=1))
                r = (r + np.sin(value)[:, None, None] * rk[:, :, :3]
                     + (1.0 - np.cos(value))[:, None, None] * rk[:, :, 3:])
                p = anchor - _times(r, m.jnt_pos[j][:, None])[:, :, 0]
            pos[b], rot[b] = p, r
        gp = np.empty((n, len(geoms), 3))
        gr = np.empty((n, len(geoms), 3, 3))
        geoms = np.asarray(geoms)
        bodies = m.geom_bodyid[geoms]
        for b in np.unique(bodies):  # the geoms of one body in one product each
            k = np.flatnonzero(bodies == b)
            if b not in pos:  # not moved by the arm: as the data has it
                gp[:, k] = data.geom_xpos[geoms[k]]
                gr[:, k] = data.geom_xmat[geoms[k]].reshape(-1, 3, 3)
                continue
            p, r = pos[int(b)], rot[int(b)]
            offsets = m.geom_pos[geoms[k]].T  # (3, G)
            mats = np.concatenate([_quat_mat(m.geom_quat[g]) for g in geoms[k]], axis=1)  # (3, 3G)
            gp[:, k] = p[:, None, :] + _times(r, offsets).transpose(0, 2, 1)
            gr[:, k] = _times(r, mats).reshape(n, 3, len(k), 3).transpose(0, 2, 1, 3)
        return gp, gr
