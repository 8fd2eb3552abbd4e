"""Fast collision queries for the arm at given joint configurations (planners, training).

A :class:`CollisionChecker` owns a private copy of the twin's model, so queries never
touch the simulation. It answers with MuJoCo's own narrow phase on the same collision
geometry as the physics: the whole robot (base, arm, gripper, camera, and the held dam
when holding) against the compartment, the stand, the floor and the free dam, plus the
arm's self-collision. ``margin_m`` is the safety margin: a configuration is in collision
when any robot geom comes closer than it to the compartment, the stand or the free dam;
contacts with the floor and self-contacts count when geoms overlap.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from twin.errors import InvalidInputError, check_finite
from twin.model import Ids, lookup

ROBOT_BIT, ENV_BIT, DAM_BIT = 1, 2, 4


class CollisionChecker:
    """Batched collision and clearance queries at arm configurations ``q`` [rad]."""

    def __init__(self, model: mujoco.MjModel, margin_m: float = 0.01):
        if not (np.isfinite(margin_m) and 0.0 <= margin_m <= 0.2):
            raise InvalidInputError(f"margin_m must be within [0, 0.2] m, got {margin_m}")
        self.model = copy.copy(model)
        self.ids = Ids.of(self.model)
        self.data = mujoco.MjData(self.model)
        m, ids = self.model, self.ids
        self._held = lookup(m, mujoco.mjtObj.mjOBJ_GEOM, "held_dam")
        self._held_nominal = (m.geom_pos[self._held].copy(), m.geom_quat[self._held].copy())  # the MJCF grasp
        self._dam_geoms = np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] == ids.dam_body])
        floor = lookup(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        self._robot = np.zeros(m.ngeom, bool)
        self._robot[ids.robot_geoms] = True
        self._robot[self._held] = True  # the held dam is on the robot's side
        for g in ids.robot_geoms:  # robots collide with the environment, the dam and themselves
            m.geom_contype[g], m.geom_conaffinity[g] = ROBOT_BIT, ROBOT_BIT | ENV_BIT | DAM_BIT
            m.geom_margin[g] = 0.0
        for g in [*ids.env_geoms, floor]:
            m.geom_contype[g], m.geom_conaffinity[g] = ENV_BIT, 0
        m.geom_contype[self._dam_geoms], m.geom_conaffinity[self._dam_geoms] = DAM_BIT, 0
        # The wrist's structural exclusions (link_4/link_5 with the gripper) would hide the
        # held dam from the forearm, which the physics does not: those pairs are measured
        # one by one while holding.
        wrist = {m.body("link_4").id, m.body("link_5").id}
        self._held_pairs = [int(g) for g in ids.robot_geoms if m.geom_bodyid[g] in wrist]
        self._env_like = np.array([*ids.env_geoms, *self._dam_geoms, self._held])  # get the margin
        self._env_side = np.zeros(m.ngeom, bool)  # what clearance is measured to
        self._env_side[[*ids.env_geoms, *self._dam_geoms]] = True  # the floor is not an obstacle here
        self.margin_m = margin_m
        self.set_margin(margin_m)
        self.set_holding(False)
        self._qpos0 = self.data.qpos.copy()

    # --- scene state ----------------------------------------------------------------
    def set_margin(self, margin_m: float) -> None:
        """Safety margin [m] between the robot and its surroundings."""
        if not (np.isfinite(margin_m) and 0.0 <= margin_m <= 0.5):
            raise InvalidInputError(f"margin_m must be within [0, 0.5] m, got {margin_m}")
        self.margin_m = float(margin_m)
        self.model.geom_margin[self._env_like] = self.margin_m
        self.model.geom_margin[self._held] = 0.0  # the held dam takes the robot's side

    def set_holding(self, holding: bool, rel_pos=None, rel_quat=None) -> None:
        """Whether the dam is held; its pose in the gripper frame (m, wxyz) if known, else
        the nominal grasp of the MJCF (never the pose of an earlier grasp)."""
        m = self.model
        self.holding = bool(holding)
        if holding:
            m.geom_contype[self._held], m.geom_conaffinity[self._held] = ROBOT_BIT, ENV_BIT
            m.geom_contype[self._dam_geoms] = 0
            if rel_pos is None:
                m.geom_pos[self._held], m.geom_quat[self._held] = self._held_nominal
            else:
                m.geom_pos[self._held] = check_finite("rel_pos", rel_pos, (3,))
                m.geom_quat[self._held] = check_finite("rel_quat", rel_quat, (4,))
        else:
            m.geom_contype[self._held], m.geom_conaffinity[self._held] = 0, 0
            m.geom_contype[self._dam_geoms] = DAM_BIT

    def ignore_free_dam(self, ignore: bool) -> None:
        """Leave the free dam out of the query (the cups' final approach onto its face)."""
        if not self.holding:
            self.model.geom_contype[self._dam_geoms] = 0 if ignore else DAM_BIT

    def sync(self, model: mujoco.MjModel, data: mujoco.MjData, compartment_w=None) -> None:
        """Copy the base pose, the dam pose and the compartment pose from a live twin. With
        ``compartment_w`` (x [m], y [m], yaw [rad] in the world: where the robot believes
        the compartment is, e.g. perceived) the compartment stands there instead of where
        the twin has it, so that plans are verified against what the robot knows and the
        physics alone shows the truth."""
        ids = self.ids
        self.data.qpos[:] = data.qpos
        b = ids.compartment_body
        if compartment_w is None:
            self.model.body_pos[b] = model.body_pos[b]
            self.model.body_quat[b] = model.body_quat[b]
        else:
            x, y, yaw = check_finite("compartment_w", compartment_w, (3,))
            self.model.body_pos[b] = [x, y, 0.0]
            self.model.body_quat[b] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        holding = bool(data.eq_active[ids.eq_suction])
        if holding:
            g, dm = data.xpos[ids.gripper_body], data.xpos[ids.dam_body]
            rg = data.xmat[ids.gripper_body].reshape(3, 3)
            rd = data.xmat[ids.dam_body].reshape(3, 3)
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, (rg.T @ rd).reshape(9))
            self.set_holding(True, rg.T @ (dm - g), quat)
        else:
            self.set_holding(False)

    def set_base_pose(self, x: float, y: float, yaw: float) -> None:
        """Planar base pose (x [m], y [m], yaw [rad]) in the world frame."""
        self.data.qpos[self.ids.base_qpos] = check_finite("base pose", [x, y, yaw], (3,))

    # --- queries ----------------------------------------------------------------------
    def _prepare(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.ndim == 1:
            q = q[None]
        if q.ndim != 2 or q.shape[1] != 6:
            raise InvalidInputError(f"q must have shape (6,) or (N, 6), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise InvalidInputError("q must be finite")
        return q

    def in_collision(self, q) -> np.ndarray:
        """``(N,)`` bool: True where configuration ``q`` (N, 6) [rad] collides."""
        q = self._prepare(q)
        m, d, adr = self.model, self.data, self.ids.arm_qpos
        out = np.empty(len(q), bool)
        for i, qi in enumerate(q):
            d.qpos[adr] = qi
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            out[i] = d.ncon > 0 or (self.holding and self._held_touches_wrist() is not None)
        return out

    def _held_touches_wrist(self) -> tuple[int, float] | None:
        """The wrist geom that the held dam overlaps (after kinematics), and the distance."""
        for g in self._held_pairs:
            dist = mujoco.mj_geomDistance(self.model, self.data, self._held, g, 0.01, None)
            if dist < 0:
                return g, float(dist)
        return None

    def contacts(self, q) -> list[tuple[str, str, float]]:
        """Colliding geom pairs at one configuration: (robot geom, other geom, distance [m])."""
        q = self._prepare(q)[0]
        m, d = self.model, self.data
        d.qpos[self.ids.arm_qpos] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        out = []
        for k in range(d.ncon):
            g1, g2 = int(d.contact.geom1[k]), int(d.contact.geom2[k])
            if not self._robot[g1]:
                g1, g2 = g2, g1
            out.append((m.geom(g1).name, m.geom(g2).name, float(d.contact.dist[k])))
        hit = self._held_touches_wrist() if self.holding else None
        if hit is not None:
            out.append((m.geom(hit[0]).name, "held_dam", hit[1]))
        return out

    def clearance(self, q, max_distance_m: float = 0.3) -> np.ndarray:
        """``(N,)`` smallest distance [m] from the robot (and held dam) to the environment,
        capped at ``max_distance_m``; negative when penetrating. Self-contacts ignored."""
        q = self._prepare(q)
        saved = self.margin_m
        self.set_margin(max_distance_m)
        m, d, adr = self.model, self.data, self.ids.arm_qpos
        out = np.full(len(q), max_distance_m)
        try:
            for i, qi in enumerate(q):
                d.qpos[adr] = qi
                mujoco.mj_kinematics(m, d)
                mujoco.mj_collision(m, d)
                n = d.ncon
                if n:
                    g = d.contact.geom[:n]
                    dist = d.contact.dist[:n][self._env_side[g[:, 0]] | self._env_side[g[:, 1]]]
                    if dist.size:
                        out[i] = min(max_distance_m, float(dist.min()))
        finally:
            self.set_margin(saved)
        return out
