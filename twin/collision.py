"""Fast collision queries for the arm at given joint configurations (planners, training).

A :class:`CollisionChecker` owns a private copy of the twin's model, so queries never
touch the simulation. It answers with MuJoCo's own narrow phase on the same collision
geometry as the physics: the whole robot (base, arm, gripper, camera, and the held dam
when holding) against the compartment, the stand, the floor and the free dam, plus the
arm's self-collision. ``margin_m`` is the safety margin: a configuration is in collision
when any robot geom comes closer than it to the compartment, the stand or the free dam;
contacts with the floor and self-contacts count when geoms overlap.

The margin is set on the geoms *and* on every body (``body_margin``): MuJoCo's midphase
culls body pairs by their bounding volumes grown by the body margin, which the compiler
takes from the MJCF (0 here), so with the geom margins alone pairs between geoms that were
apart but within the margin went unreported (measured along the passage: 81 of 204
held-dam pairs within 15 mm of a compartment geom, 77 of them with the seat plate, 4 with
the rim). The seat plate is the face the dam is placed on (the attach pose leaves 5 mm
between them), so against it the held dam has its own margin ``seat_margin_m`` (default 0:
only overlap counts); every other robot geom keeps the full margin against it.

The query re-labels geoms at run time (``geom_contype``/``geom_conaffinity``: robot, environment,
dam, held dam). MuJoCo's broadphase filters body pairs by ``body_contype``/``body_conaffinity``,
the bitwise OR over each body's geoms, which the compiler computes once; MuJoCo 4 relies on them
(its documentation lists a run-time change of a geom's bits as unsafe unless the body's ORs
follow), so with stale ORs pairs the relabelled bits allow were never tested (on 4.2: the arm in
the wall, the floor or the stand, and the held dam in the rim, reported free). Every change of
the bits here ends with :meth:`_labels_changed`.

MuJoCo's box-box collider (4.2) misses some pairs that are apart but within the margin (edge
against edge: measured on the passage at a 15 mm margin, 14 of 236 box-box pairs inside the
margin went unreported, one 1.5 mm apart); overlaps it finds. So box-box pairs inside the margin
are measured with ``mj_geomDistance`` (GJK on the same boxes) after a bounding-sphere cull, in
the collision query, the contacts and the clearance alike.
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

    def __init__(self, model: mujoco.MjModel, margin_m: float = 0.01, seat_margin_m: float = 0.0):
        if not (np.isfinite(margin_m) and 0.0 <= margin_m <= 0.2):
            raise InvalidInputError(f"margin_m must be within [0, 0.2] m, got {margin_m}")
        if not (np.isfinite(seat_margin_m) and 0.0 <= seat_margin_m <= 0.2):
            raise InvalidInputError(f"seat_margin_m must be within [0, 0.2] m, got {seat_margin_m}")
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
        self._seat_geoms = np.array([g for g in ids.env_geoms if m.geom_bodyid[g] == ids.seat_body], int)
        self._seat_set = frozenset(int(g) for g in self._seat_geoms)
        adr = np.asarray(ids.arm_qpos)
        contiguous = np.array_equal(adr, np.arange(adr[0], adr[0] + len(adr)))
        self._arm = slice(int(adr[0]), int(adr[0]) + len(adr)) if contiguous else adr
        self._geom_body = np.asarray(m.geom_bodyid, dtype=np.intp)
        box = int(mujoco.mjtGeom.mjGEOM_BOX)
        side = [int(g) for g in [*ids.robot_geoms, self._held] if m.geom_type[g] == box]
        other = [int(g) for g in [*ids.env_geoms, *self._dam_geoms] if m.geom_type[g] == box]
        self._box_all = np.array([(a, b) for a in side for b in other], dtype=np.intp).reshape(-1, 2)
        self.seat_margin_m = float(seat_margin_m)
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
        self.model.geom_margin[self._seat_geoms] = max(self.margin_m, self.seat_margin_m)
        self.model.body_margin[:] = max(self.margin_m, self.seat_margin_m)  # the midphase's (module docstring)
        if hasattr(self, "_box_pairs"):
            self._labels_changed()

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
        self._labels_changed()

    def ignore_free_dam(self, ignore: bool) -> None:
        """Leave the free dam out of the query (the cups' final approach onto its face)."""
        if not self.holding:
            self.model.geom_contype[self._dam_geoms] = 0 if ignore else DAM_BIT
            self._labels_changed()

    def _labels_changed(self) -> None:
        """After the geoms' bits or margins changed: ``body_contype``/``body_conaffinity`` as the
        OR over each body's geoms (the broadphase's body filter), and the box-box pairs that the
        bits let collide, with their thresholds [m] (module docstring)."""
        m = self.model
        for geom_bits, body_bits in ((m.geom_contype, m.body_contype), (m.geom_conaffinity, m.body_conaffinity)):
            ors = np.zeros(m.nbody, dtype=body_bits.dtype)
            np.bitwise_or.at(ors, self._geom_body, geom_bits.astype(body_bits.dtype))
            body_bits[:] = ors
        a, b = self._box_all[:, 0], self._box_all[:, 1]
        ct, ca = m.geom_contype, m.geom_conaffinity
        live = ((ct[a] & ca[b]) | (ct[b] & ca[a])) != 0
        held_seat = (a == self._held) & np.isin(b, self._seat_geoms)
        thr = np.where(held_seat, self.seat_margin_m, m.geom_margin[a] + m.geom_margin[b])
        self._box_pairs = self._box_all[live]
        self._box_thr = thr[live]
        self._box_held_seat = held_seat[live]
        self._box_env = self._env_side[b[live]]
        self._box_reach = m.geom_rbound[a[live]] + m.geom_rbound[b[live]]

    def _box_within(self, thr: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Box-box pairs (k, 2) closer than ``thr`` (k,) [m] at the current kinematics, and their
        distances [m] (``mj_geomDistance``), after a bounding-sphere cull; ``mask`` selects pairs."""
        pairs, reach = self._box_pairs, self._box_reach
        if mask is not None:
            pairs, reach, thr = pairs[mask], reach[mask], thr[mask]
        if not len(pairs):
            return pairs, np.zeros(0)
        xp = self.data.geom_xpos
        gap = np.linalg.norm(xp[pairs[:, 0]] - xp[pairs[:, 1]], axis=1) - reach
        hits, dists = [], []
        for k in np.flatnonzero(gap < thr):
            a, b = int(pairs[k, 0]), int(pairs[k, 1])
            dist = mujoco.mj_geomDistance(self.model, self.data, a, b, float(thr[k]), None)
            if dist < thr[k]:
                hits.append(k)
                dists.append(dist)
        return pairs[hits], np.asarray(dists)

    def _box_collides(self) -> tuple[int, int, float] | None:
        """A box-box pair inside its margin that MuJoCo's collider may have left out."""
        live = self._box_thr > 0.0
        if not live.any():
            return None
        pairs, dists = self._box_within(self._box_thr, live)
        return (int(pairs[0, 0]), int(pairs[0, 1]), float(dists[0])) if len(pairs) else None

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
        return np.array([self.collides(qi) for qi in q], bool)

    def collides(self, q: np.ndarray) -> bool:
        """:meth:`in_collision` of one configuration ``q`` (6,) [rad] the caller has checked
        (finite, shape (6,)): the per-frame query of the policy's rollout and the planners'
        validity test, without the batch's checks. The kinematics stay in :attr:`data`."""
        m, d = self.model, self.data
        d.qpos[self._arm] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        if not self.holding:
            return d.ncon > 0 or self._box_collides() is not None
        return ((d.ncon > 0 and self._counted_contacts()) or self._held_touches_wrist() is not None
                or self._box_collides() is not None)

    def _counted_contacts(self) -> bool:
        """Whether the current contacts hold one that counts: all but the held dam's with
        the seat plate at ``seat_margin_m`` or farther (that pair has its own margin)."""
        d, h, seat = self.data, self._held, self._seat_geoms
        for k in range(d.ncon):
            g1, g2 = int(d.contact.geom1[k]), int(d.contact.geom2[k])
            if (g1 == h and g2 in seat) or (g2 == h and g1 in seat):
                if d.contact.dist[k] < self.seat_margin_m:
                    return True
                continue
            return True
        return False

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
        seen = {(a, b) for a, b, _ in out}
        live = self._box_thr > 0.0
        if live.any():
            pairs, dists = self._box_within(self._box_thr, live)
            for (a, b), dist in zip(pairs, dists, strict=True):
                names = (m.geom(int(a)).name, m.geom(int(b)).name)
                if names not in seen:
                    out.append((*names, float(dist)))
        if not self.holding:
            return out
        seat = set(self._seat_geoms.tolist())
        out = [c for c in out if not (c[0] == "held_dam" and m.geom(c[1]).id in seat and c[2] >= self.seat_margin_m)]
        hit = self._held_touches_wrist()
        if hit is not None:
            out.append((m.geom(hit[0]).name, "held_dam", hit[1]))
        return out

    def _is_held_seat(self, a: int, b: int) -> bool:
        return self.holding and ((a == self._held and b in self._seat_set) or (b == self._held and a in self._seat_set))

    def clearance(self, q, max_distance_m: float = 0.3, include_seat: bool = False) -> np.ndarray:
        """``(N,)`` smallest distance [m] from the robot (and held dam) to the environment,
        capped at ``max_distance_m``; negative when penetrating. Self-contacts ignored; the
        held dam's distance to the seat plate it is placed on counts only with
        ``include_seat`` (or where they overlap).

        MuJoCo's contacts at a margin of ``max_distance_m`` only name the pairs within reach:
        a collider's contact distance far inside a large margin is not the distance (a cup
        3 mm from the seat plate came out 61 mm deep), so each pair is measured by
        ``mj_geomDistance``."""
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
                best = max_distance_m
                n = d.ncon
                if n:  # the contacts name the candidate pairs; their distances are measured
                    g = d.contact.geom[:n]
                    g = g[self._env_side[g[:, 0]] | self._env_side[g[:, 1]]]
                    for a, b in {(int(x), int(y)) for x, y in g}:
                        dist = mujoco.mj_geomDistance(m, d, a, b, max_distance_m, None)
                        if dist < best and (include_seat or dist < 0 or not self._is_held_seat(a, b)):
                            best = dist
                mask = self._box_env & (include_seat | ~self._box_held_seat)
                if mask.any():  # box-box pairs closer than the best so far (module docstring)
                    _, dists = self._box_within(np.full(len(self._box_pairs), best), mask)
                    if dists.size:
                        best = min(best, float(dists.min()))
                out[i] = best
        finally:
            self.set_margin(saved)
        return out
