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
are measured with ``mj_geomDistance`` (GJK on the same boxes) after a cull by a lower bound, in
the collision query, the contacts and the clearance alike.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from manway.twin import constants as c
from manway.twin.assets_gen import SEGMENT_SLOT_PARK_C, SEGMENT_SLOT_PREFIX
from manway.twin.errors import InvalidInputError, check_finite
from manway.twin.model import Ids, lookup

ROBOT_BIT, ENV_BIT, DAM_BIT = 1, 2, 4


def _outside_boxes(points: np.ndarray, pos: np.ndarray, rot: np.ndarray, half: np.ndarray) -> np.ndarray:
    """``(E, P)`` distances [m] from ``points`` (P, 3) to the oriented boxes centred at ``pos``
    (E, 1, 3) with rotations ``rot`` (E, 3, 3) and half-sizes ``half`` (E, 1, 3), 0 inside;
    half-sizes of 0 give the distance to the centre."""
    out = np.abs(np.matmul(points - pos, rot))  # (E, P, 3) in the boxes' frames
    out -= half
    np.maximum(out, 0.0, out=out)
    return np.sqrt((out * out).sum(axis=2))


def refit_body_bvh(m: mujoco.MjModel, b: int) -> None:
    """Body ``b``'s bounding volume hierarchy in ``m`` refitted to its geoms, after their
    pose or size changed (the tree kept): a leaf's box is its geom's local box in the body's
    inertial frame, a node's the union of its children's, deepest first."""
    start, n = int(m.body_bvhadr[b]), int(m.body_bvhnum[b])
    if start < 0 or n == 0:
        return
    ri = np.zeros(9)
    mujoco.mju_quat2Mat(ri, m.body_iquat[b])
    ri, ipos = ri.reshape(3, 3), m.body_ipos[b]
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    lo, hi = np.zeros((n, 3)), np.zeros((n, 3))
    for i in sorted(range(n), key=lambda i: -int(m.bvh_depth[start + i])):
        node = start + i
        g = int(m.bvh_nodeid[node])
        if g >= 0:
            rg = np.zeros(9)
            mujoco.mju_quat2Mat(rg, m.geom_quat[g])
            corners = m.geom_aabb[g, :3] + signs * m.geom_aabb[g, 3:]
            pts = (m.geom_pos[g] + corners @ rg.reshape(3, 3).T - ipos) @ ri
            lo[i], hi[i] = pts.min(axis=0), pts.max(axis=0)
        else:
            kids = [int(k) for k in m.bvh_child[node] if k >= 0]  # relative to the body's first node
            lo[i] = np.min([lo[k] for k in kids], axis=0)
            hi[i] = np.max([hi[k] for k in kids], axis=0)
    m.bvh_aabb[start:start + n] = np.hstack([(lo + hi) / 2, (hi - lo) / 2])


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
        # the seats' plates (every nozzle_seat* body: a segment goes on each) take the held dam
        # at seat_margin_m, the margin of the attach pose; a seated segment's slot has the full margin
        seats = {b for b in range(m.nbody) if b == ids.seat_body
                 or (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "").startswith(c.BODY_SEAT + "_")}
        self._seat_geoms = np.array([g for g in ids.env_geoms if m.geom_bodyid[g] in seats], int)
        adr = np.asarray(ids.arm_qpos)
        contiguous = np.array_equal(adr, np.arange(adr[0], adr[0] + len(adr)))
        self._arm = slice(int(adr[0]), int(adr[0]) + len(adr)) if contiguous else adr
        self._geom_body = np.asarray(m.geom_bodyid, dtype=np.intp)
        self._side = np.array([*ids.robot_geoms, self._held], dtype=np.intp)  # what clearance is measured from
        self._obst = np.array([*ids.env_geoms, *self._dam_geoms], dtype=np.intp)  # and to (not the floor)
        self._obst_box = np.asarray(m.geom_type[self._obst] == mujoco.mjtGeom.mjGEOM_BOX)
        self._side_box = np.flatnonzero(m.geom_type[self._side] == mujoco.mjtGeom.mjGEOM_BOX)
        self.seat_margin_m = float(seat_margin_m)
        self.margin_m = margin_m
        self.set_margin(margin_m)
        self.set_holding(False)
        self._qpos0 = self.data.qpos.copy()
        self.plant = None  # the plant model applied (apply_plant); None: the model's own geometry
        # where the MJCF parks each slot (its constant, not the model's pose now: a checker made
        # from a twin whose slots hold segments would take them for parked, in every plant)
        self._slot_park = {m.geom(g).name: (np.array(SEGMENT_SLOT_PARK_C, float), m.geom_size[g].copy(),
                                            np.array([1.0, 0.0, 0.0, 0.0]))
                           for g in ids.env_geoms if m.geom(g).name.startswith(SEGMENT_SLOT_PREFIX)}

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
        if hasattr(self, "_box_check"):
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
        OR over each body's geoms (the broadphase's body filter), the box-box pairs inside a
        margin that the bits let collide, and the pairs that :meth:`clearance` measures
        (module docstring)."""
        m = self.model
        for geom_bits, body_bits in ((m.geom_contype, m.body_contype), (m.geom_conaffinity, m.body_conaffinity)):
            ors = np.zeros(m.nbody, dtype=body_bits.dtype)
            np.bitwise_or.at(ors, self._geom_body, geom_bits.astype(body_bits.dtype))
            body_bits[:] = ors
        ct, ca = m.geom_contype, m.geom_conaffinity
        side, obst = self._side[:, None], self._obst[None, :]
        live = ((ct[side] & ca[obst]) | (ct[obst] & ca[side])) != 0  # (R, E)
        held_seat = (side == self._held) & np.isin(obst, self._seat_geoms)
        thr = np.where(held_seat, self.seat_margin_m, m.geom_margin[side] + m.geom_margin[obst])
        rows = self._side_box
        box_live = live[rows] & self._obst_box[None, :] & (thr[rows] > 0.0)
        cols = np.flatnonzero(box_live.any(axis=0))  # obstacle boxes some robot box may miss
        lim = np.where(box_live[:, cols], thr[rows][:, cols] + m.geom_rbound[self._side[rows]][:, None], -np.inf)
        self._box_check = (rows, cols, thr[rows][:, cols].T, lim.T) if cols.size else None
        self._box_frames = None  # the obstacles' frames, read again at the next query
        self._clear_live, self._clear_held_seat = live, held_seat

    def _lower_bounds(self) -> np.ndarray:
        """``(R, E)`` lower bounds [m] of the distances from the robot-side geoms to the
        obstacles at the current kinematics: each robot geom's bounding sphere against the
        obstacle's oriented box where it is one, else against its bounding sphere."""
        m, d = self.model, self.data
        obst = self._obst
        half = np.where(self._obst_box[:, None], m.geom_size[obst], 0.0)[:, None, :]
        out = _outside_boxes(d.geom_xpos[self._side], d.geom_xpos[obst][:, None, :],
                             d.geom_xmat[obst].reshape(-1, 3, 3), half)
        out -= np.where(self._obst_box, 0.0, m.geom_rbound[obst])[:, None]
        return out.T - m.geom_rbound[self._side][:, None]

    def _box_collides(self) -> tuple[int, int, float] | None:
        """A box-box pair inside its margin at the current kinematics (the collider may leave it
        out): (geom, geom, distance [m]) by ``mj_geomDistance``, for the pairs whose robot box's
        bounding sphere comes within the margin of the obstacle's oriented box.

        The rollout's per-frame check, so it keeps what it learnt: after a full check each robot
        box's slack (how much nearer its sphere may come before any pair needs measuring); while
        the obstacles stand still and no box centre has moved by its slack, nothing can be
        inside a margin (the bound is 1-Lipschitz in the centre). A change of labels, margins
        or the held dam's grasp (:meth:`_labels_changed`) forgets it."""
        if self._box_check is None:
            return None
        rows, cols, thr, lim = self._box_check
        d = self.data
        obst = self._obst[cols]
        centres = d.geom_xpos[self._side[rows]]
        key = d.geom_xpos[obst].tobytes() + self.model.geom_size[obst].tobytes()  # moved or resized
        frames = self._box_frames
        if frames is None or frames[0] != key:
            frames = self._box_frames = (key, d.geom_xpos[obst][:, None, :].copy(),
                                         d.geom_xmat[obst].reshape(-1, 3, 3).copy(),
                                         self.model.geom_size[obst][:, None, :].copy(), None)
        last = frames[4]
        if last is not None:
            moved = centres - last[0]
            if ((moved * moved).sum(axis=1) < last[1]).all():
                return None
        _, pos, rot, half, _ = frames
        slack = _outside_boxes(centres, pos, rot, half) - lim  # (E, R); < 0: measure the pair
        near = slack.min(axis=0)
        self._box_frames = (*frames[:4], (centres.copy(), np.where(near > 0, near * near, -1.0)))
        if (near > 0).all():
            return None
        for j, i in np.argwhere(slack < 0):
            a, b = int(self._side[rows[i]]), int(obst[j])
            dist = mujoco.mj_geomDistance(self.model, d, a, b, float(thr[j, i]), None)
            if dist < thr[j, i]:
                return a, b, float(dist)
        return None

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

    # --- obstacle geometry ------------------------------------------------------------
    def apply_plant(self, plant) -> None:
        """Give the compartment's front wall and man-way the geometry of ``plant`` (a
        :class:`twin.plant_model.PlantModel`: its collision model, the uncertainty folded
        in), whatever the model was built from (a twin built as-built included); the
        compartment's pose stays :meth:`sync`'s. :attr:`plant` names the model in force."""
        if getattr(self, "plant", None) is not None and self.plant.id == plant.id:
            return
        self.set_boxes(plant.collision_boxes(self.segment_slots()), c.BODY_COMPARTMENT)
        self.plant = plant

    def segment_slots(self) -> list[tuple]:
        """The compartment's segment slots (:data:`twin.assets_gen.SEGMENT_SLOT_PREFIX`) as
        the MJCF parks them: ``(name, centre, half sizes, quat wxyz, "seated")`` in C [m]."""
        return [(name, *pose, "seated") for name, pose in self._slot_park.items()]

    def set_boxes(self, boxes, body: str) -> None:
        """Resize and move box geoms of ``body`` (``(name, centre (3,), half sizes (3,), quat
        wxyz (4,), ...)`` [m] in the body's frame; every name a box geom of that body, checked
        before anything changes): their bounding spheres and boxes follow, and so does the
        body's bounding volume hierarchy (MuJoCo's broadphase and midphase cull by it, in the
        body's inertial frame; it was compiled for the old sizes): each node's box is again
        the union of its children's."""
        m = self.model
        b = lookup(m, mujoco.mjtObj.mjOBJ_BODY, body)
        rows = []
        for name, centre, half, quat, *_ in boxes:
            g = lookup(m, mujoco.mjtObj.mjOBJ_GEOM, name)
            if m.geom_bodyid[g] != b or m.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX:
                raise InvalidInputError(f"geom {name!r} is not a box of body {body!r}")
            half = check_finite(f"{name} half sizes", half, (3,))
            if np.any(half <= 0):
                raise InvalidInputError(f"geom {name!r}: half sizes must be positive, got {half.tolist()}")
            quat = check_finite(f"{name} quat", quat, (4,))
            rows.append((g, check_finite(f"{name} centre", centre, (3,)), half, quat / np.linalg.norm(quat)))
        for g, centre, half, quat in rows:
            m.geom_pos[g], m.geom_size[g], m.geom_quat[g] = centre, half, quat
            # a geom compiled level is flagged to take its body's orientation (BODYROT) and its
            # quat is then never read: a seated segment on the 30 deg seat was checked level
            m.geom_sameframe[g] = mujoco.mjtSameFrame.mjSAMEFRAME_NONE
            m.geom_rbound[g] = float(np.linalg.norm(half))
            m.geom_aabb[g] = [0.0, 0.0, 0.0, *half]
        refit_body_bvh(self.model, b)
        self._labels_changed()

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
        box = self._box_collides()
        if box is not None and (m.geom(box[0]).name, m.geom(box[1]).name) not in {(a, b) for a, b, _ in out}:
            out.append((m.geom(box[0]).name, m.geom(box[1]).name, box[2]))
        if not self.holding:
            return out
        seat = set(self._seat_geoms.tolist())
        out = [c for c in out if not (c[0] == "held_dam" and m.geom(c[1]).id in seat and c[2] >= self.seat_margin_m)]
        hit = self._held_touches_wrist()
        if hit is not None:
            out.append((m.geom(hit[0]).name, "held_dam", hit[1]))
        return out

    def clearance(self, q, max_distance_m: float = 0.3, include_seat: bool = False) -> np.ndarray:
        """``(N,)`` smallest distance [m] from the robot (and held dam) to the environment,
        capped at ``max_distance_m``; negative when penetrating. Self-contacts ignored; the
        held dam's distance to the seat plate it is placed on counts only with
        ``include_seat`` (or where they overlap).

        Measured pair by pair with ``mj_geomDistance``, nearest bound first
        (:meth:`_lower_bounds`): once the bound reaches the best distance so far no later pair
        can be closer. (MuJoCo's contacts at a large margin are not distances: a cup 3 mm from
        the seat plate came out 61 mm deep.)"""
        q = self._prepare(q)
        return np.array([self._clearance_at(qi, float(max_distance_m), include_seat) for qi in q])

    def min_clearance(self, q, max_distance_m: float = 0.3, include_seat: bool = False) -> float:
        """``clearance(q).min()`` [m] over configurations ``q`` (N, 6) [rad], faster: each
        configuration's search stops at the smallest distance found so far along the path."""
        q = self._prepare(q)
        best = float(max_distance_m)
        for qi in q:
            best = self._clearance_at(qi, best, include_seat)
        return best

    def check_path(self, q, clearance: bool = True, max_distance_m: float = 0.3, include_seat: bool = False):
        """A path's ``in_collision(q)`` and ``min_clearance(q)`` at once (:mod:`twin.path_collision`):
        a :class:`~twin.path_collision.PathCheck` with the index of the first configuration of
        ``q`` (N, 6) [rad] that collides, the same one ``in_collision`` finds first, and, when
        none does and ``clearance`` is asked, the minimum clearance [m] (capped at
        ``max_distance_m``), the number ``min_clearance`` gives. Bounds on every pair at every
        point decide most of it; the rest is measured exactly (~10x faster than the two
        point-by-point queries on a passage)."""
        from manway.twin.path_collision import check_path

        return check_path(self, self._prepare(q), clearance, float(max_distance_m), include_seat)

    def _clearance_at(self, qi: np.ndarray, best: float, include_seat: bool) -> float:
        """The clearance [m] at one configuration, or ``best`` [m] where nothing is nearer."""
        if not (np.isfinite(best) and best <= 1.0):
            raise InvalidInputError(f"max_distance_m must be at most 1 m, got {best}")
        m, d = self.model, self.data
        d.qpos[self._arm] = qi
        mujoco.mj_kinematics(m, d)
        bound = np.where(self._clear_live, self._lower_bounds(), np.inf).ravel()
        held_seat = self._clear_held_seat.ravel()
        n_obst = len(self._obst)
        for k in np.argsort(bound):
            if bound[k] >= best:
                break
            a, b = int(self._side[k // n_obst]), int(self._obst[k % n_obst])
            if held_seat[k] and not include_seat:
                dist = mujoco.mj_geomDistance(m, d, a, b, 0.0, None)
                if dist < 0.0:  # an overlap counts
                    best = min(best, dist)
                continue
            best = min(best, mujoco.mj_geomDistance(m, d, a, b, best, None))
        return best
