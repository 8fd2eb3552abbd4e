"""A brute-force reference for the collision checker: every geom pair measured by
``mujoco.mj_geomDistance``, with the contact filter written out here (not MuJoCo's
broadphase or midphase, which are what the checker relies on and what is under test).

The rules are the checker's (twin/collision.py): a robot geom (or the held dam) closer than
the margin to a compartment geom or the free dam is a collision, the held dam against the
seat plate counts from its own seat margin, the floor and the robot itself count when they
overlap. Robot self pairs follow MuJoCo's filter: not within one weld group, not a weld
parent and child, not an ``<exclude>`` of the MJCF. The held dam is a body of its own in the
physics, so it meets every robot geom outside the gripper's weld group.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from manway.twin.collision import CollisionChecker

DIST_MAX_M = 0.3  # farther pairs are reported at this distance


@dataclass(frozen=True)
class Pair:
    a: int  # robot side (a robot geom or the held dam)
    b: int
    threshold_m: float  # a collision when the distance is below this
    kind: str  # "env", "seat", "dam", "floor", "self", "held_robot"
    clearance: bool  # counted by CollisionChecker.clearance (without include_seat)


class Reference:
    """Pairs and thresholds for one checker state (margin, seat margin, holding)."""

    def __init__(self, ck: CollisionChecker):
        m = ck.model
        self.model = m
        self.data = mujoco.MjData(m)
        ids = ck.ids
        weld = m.body_weldid
        floor = m.geom("floor").id
        seat = set(int(g) for g in ck._seat_geoms)
        held = int(ck._held)
        excluded = {int(s) for s in m.exclude_signature}
        robot = [int(g) for g in ids.robot_geoms]
        side = robot + ([held] if ck.holding else [])
        free_dam = [] if ck.holding else [int(g) for g in ck._dam_geoms if m.geom_contype[g]]
        pairs: list[Pair] = []
        for a in side:
            for b in [int(g) for g in ids.env_geoms]:
                if a == held and b in seat:
                    pairs.append(Pair(a, b, ck.seat_margin_m, "seat", False))
                else:
                    thr = max(ck.margin_m, ck.seat_margin_m) if b in seat else ck.margin_m
                    pairs.append(Pair(a, b, thr, "seat" if b in seat else "env", True))
            pairs += [Pair(a, b, ck.margin_m, "dam", True) for b in free_dam]
            pairs.append(Pair(a, floor, 0.0, "floor", False))

        def body_pair_filtered(ga: int, gb: int) -> bool:
            ba, bb = int(m.geom_bodyid[ga]), int(m.geom_bodyid[gb])
            wa, wb = int(weld[ba]), int(weld[bb])
            if wa == wb:
                return True
            if wa and wb and (wa == weld[m.body_parentid[wb]] or wb == weld[m.body_parentid[wa]]):
                return True
            return ((min(ba, bb) << 16) + max(ba, bb)) in excluded

        for i, a in enumerate(robot):
            for b in robot[i + 1:]:
                if not body_pair_filtered(a, b):
                    pairs.append(Pair(a, b, 0.0, "self", False))
        if ck.holding:
            grip_weld = weld[ids.gripper_body]
            pairs += [Pair(held, b, 0.0, "held_robot", False) for b in robot
                      if weld[m.geom_bodyid[b]] != grip_weld]
        self.pairs = pairs
        self._arm = ck._arm
        self.data.qpos[:] = ck.data.qpos

    def distances(self, q: np.ndarray) -> np.ndarray:
        """Signed distance [m] of every pair at ``q`` (6,) [rad], capped at DIST_MAX_M."""
        m, d = self.model, self.data
        d.qpos[self._arm] = q
        mujoco.mj_kinematics(m, d)
        return np.array([mujoco.mj_geomDistance(m, d, p.a, p.b, DIST_MAX_M, None) for p in self.pairs])

    def thresholds(self) -> np.ndarray:
        return np.array([p.threshold_m for p in self.pairs])

    def kinds(self) -> np.ndarray:
        return np.array([p.kind for p in self.pairs])

    def clearance_mask(self) -> np.ndarray:
        return np.array([p.clearance for p in self.pairs])

    def names(self, k: int) -> tuple[str, str]:
        p = self.pairs[k]
        return self.model.geom(p.a).name, self.model.geom(p.b).name
