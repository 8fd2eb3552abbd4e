"""What can collide along a path, for one labelling of a :class:`CollisionChecker`: the robot
side's pairs with every other geom that can collide (the obstacles, the floor, anything else
with contact bits), their screens, which the clearance counts, and the self pairs as MuJoCo's
own filter lets them through (weld groups, parent and child, ``<exclude>``, contype and
conaffinity) plus the wrist's pairs with the held dam that the checker measures itself. Read
by :mod:`twin.path_collision`; rebuilt when the checker's bits or margins change.

A pair's *screen* [m]: MuJoCo's narrow phase can report it only within its contact margin (the
two geoms' margins summed), and its colliders' distances may be off by a little (measured
1.6 mm for box-box at a 15 mm margin), so a pair farther than :data:`SCREEN_FACTOR` times that
margin plus :data:`SCREEN_SLACK_M` cannot be reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from manway.twin.path_kinematics import PathKinematics

SCREEN_FACTOR = 1.5
SCREEN_SLACK_M = 0.005


@dataclass(frozen=True)
class Pairs:
    """What can collide, for one labelling of the checker (bits, margins, grasp)."""

    fallback: str | None
    others: np.ndarray  # (O,) non-robot geoms that can collide: the obstacles first, then the floor etc.
    moving: np.ndarray  # (R,) bool: robot-side geom moved by the arm's joints
    env_screen: np.ndarray  # (R, O) cut-off [m], -inf where the pair cannot collide
    clear_cap: np.ndarray  # (R, O): inf: clearance counts it; 0: counts an overlap; -inf: not counted
    self_pairs: np.ndarray  # (S, 2) indices into the robot side
    self_screen: np.ndarray  # (S,) cut-off [m]


def _compatible(ct, ca, a, b) -> np.ndarray:
    return ((ct[a] & ca[b]) | (ct[b] & ca[a])) != 0


def pairs_for(ck) -> Pairs:
    """The pairs for the checker's current labels (rebuilt when its bits or margins change)."""
    m = ck.model
    key = (m.geom_contype.tobytes(), m.geom_conaffinity.tobytes(), m.geom_margin.tobytes(), ck.holding,
           ck.seat_margin_m)
    cache = ck.__dict__.setdefault("_path_pairs", {})
    if key not in cache:
        if len(cache) >= 8:  # a few labellings alternate (the planners' margin and the verification's)
            cache.pop(next(iter(cache)))
        cache[key] = _build_pairs(ck)
    return cache[key]


def _build_pairs(ck) -> Pairs:
    m = ck.model
    ct, ca, margin = m.geom_contype, m.geom_conaffinity, m.geom_margin
    side = ck._side
    taken = set(side.tolist()) | set(ck._obst.tolist())
    extra = [g for g in range(m.ngeom) if (ct[g] or ca[g]) and g not in taken]
    others = np.array([*ck._obst, *extra], dtype=np.intp)
    kin = kinematics_for(ck)
    moving = kin.moved[m.geom_bodyid[side]]
    fallback = None
    if m.npair:
        fallback = f"the model has {m.npair} explicit contact pairs"
    elif kin.moved[m.geom_bodyid[others]].any():
        fallback = "an obstacle moves with the arm"
    elif not kin.supported:
        fallback = "a joint below the arm is neither a hinge nor a slide"
    gen = margin[side][:, None] + margin[others][None, :]
    live = _compatible(ct, ca, side[:, None], others[None, :])
    env_screen = np.where(live, SCREEN_FACTOR * gen + SCREEN_SLACK_M, -np.inf)
    cap = np.full((len(side), len(others)), -np.inf)
    n_obst = len(ck._obst)
    cap[:, :n_obst] = np.where(ck._clear_live, np.where(ck._clear_held_seat, 0.0, np.inf), -np.inf)
    weld, parent = m.body_weldid, m.body_parentid
    excluded = {int(s) for s in m.exclude_signature}
    filter_parent = not (m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
    pairs, screen = [], []
    for i in range(len(side)):
        for j in range(i + 1, len(side)):
            a, b = int(side[i]), int(side[j])
            ba, bb = int(m.geom_bodyid[a]), int(m.geom_bodyid[b])
            wa, wb = int(weld[ba]), int(weld[bb])
            if not _compatible(ct, ca, a, b) or wa == wb:
                continue
            if filter_parent and wa and wb and (wa == weld[parent[wb]] or wb == weld[parent[wa]]):
                continue
            if ((min(ba, bb) << 16) + max(ba, bb)) in excluded:
                continue
            pairs.append((i, j))
            screen.append(SCREEN_FACTOR * (margin[a] + margin[b]) + SCREEN_SLACK_M)
    if ck.holding:  # the wrist's pairs with the held dam, measured by the checker itself
        h = int(np.flatnonzero(side == ck._held)[0])
        for gid in ck._held_pairs:
            j = int(np.flatnonzero(side == gid)[0])
            if (min(h, j), max(h, j)) not in pairs:
                pairs.append((min(h, j), max(h, j)))
                screen.append(SCREEN_SLACK_M)
    return Pairs(fallback, others, moving, env_screen, cap,
                  np.array(pairs, dtype=np.intp).reshape(-1, 2), np.array(screen, float))


def kinematics_for(ck) -> PathKinematics:
    kin = ck.__dict__.get("_path_kinematics")
    if kin is None:
        kin = ck._path_kinematics = PathKinematics(ck.model, ck.ids.arm_qpos)
    return kin
