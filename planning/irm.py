"""Base placement by inverse reachability: paper Algorithm 1 lines 1-5, Eqs. 3-8, 11, 13.

The arm's reachability map (Eq. 3) is the set of TCP poses its IK can solve from its base;
here it is exact and closed form (:mod:`planning.ik`): a TCP pose is reachable iff its
wrist centre is at least d2 off the joint-1 axis and within the elbow's annulus with
|q3| <= 160 deg. The inverse map (Eq. 4) turns that around: for the attach pose ``T_t``
(fixed in the compartment frame C) and a candidate base pose ``b_i`` = (x, y, yaw) on a
grid in C, the target in the arm base frame is ``(b_i M)^-1 T_t`` (``M``: the arm mount on
the base). Each base pose is scored (Eqs. 5-7) by ``|b_i|``, the number of its IK branches
that are collision free (the whole robot against the compartment, the stand and the dam,
with the checker's safety margin; joint limits by the IK), and ``d_i = |b_i| / max_j |b_j|``.
Each geometric branch stands for its 2 pi joint variants (32 with the M1013's +-360 deg
joints): they share one geometry, so they are counted once.

Speed (the full 50 x 50 x 361 grid is 902,500 base poses): reachability is computed for
every pose in closed form, vectorised (the wrist centre is fixed in C, so reach depends
only on the arm base's horizontal distance to it; where one branch exists all 8 do).
Collision labels come from the real MuJoCo checker (its own query, unrolled, on two threads
with a copy of its state each: MuJoCo lets go of the GIL; each level's IK is split over the
same threads) at the nodes
of an adaptive subdivision of the (x, y, yaw) grid, branch by branch: blocks start at
7 x 7 cells x 4 deg; a branch is *decided* in a block when its label (free / colliding)
is the same at the block's reachable corners, and then every reachable pose inside takes
that label; blocks with undecided branches are halved along each axis, and only the
undecided branches are checked at the new corners, down to single cells. Where a block
straddles the reach limit only "colliding at every reachable corner" is inferred. That
assumes no collision feature thinner than a block between agreeing corners;
``verify_inference`` measures the failures on random inferred poses (the benchmark reports
them) and ``exhaustive_masks`` is the check-everything reference the tests compare with.

Robustness to base error (Eq. 13 with a margin): ``b_opt`` maximises first the worst
feasibility over the box of base errors the navigation allows (+-``robust_xy_m`` in x and
y, +-``robust_yaw_deg`` in yaw: a minimum filter), then, among the poses that tie, a
Gaussian-weighted mean feasibility around the pose (sigma ``wide_xy_m`` in x and y,
``wide_yaw_deg`` in yaw), so that ``b_opt`` sits well inside the best region, and last the
base facing the target. Poses off the grid count as infeasible in both filters (nothing is
known there).

The world base pose (Eq. 11) is ``p* = T_WC b_opt`` from the perceived compartment pose.
Units: metres, radians unless a name says deg; planar poses are (x, y, yaw).
"""

from __future__ import annotations

import functools
import os
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass

import mujoco
import numpy as np
from pydantic import Field
from scipy import ndimage

from manway.planning.ik import A2, D1, D2, D4, D6, _as_poses, ik_branches
from manway.twin import constants as c
from manway.twin.collision import CollisionChecker
from manway.twin.errors import InvalidInputError, PlanningError, VerificationError, check_finite
from manway.twin.kinematics import TOOL_FROM_FLANGE
from manway.twin.records import Record
from manway.twin.transforms import planar, wrap_angle

_MOUNT = np.eye(4)
_MOUNT[:3, 3] = c.ARM_MOUNT_M
_Q3_MAX = float(c.JOINT_LIMITS_RAD[2, 1])
_POPCOUNT = np.array([bin(i).count("1") for i in range(256)], np.int16)
SPLIT_MIN_PAIRS = 2000  # fewer (pose, branch) pairs in a level are checked on one thread
SPLIT_MIN_IK = 4000  # fewer poses in a level have their IK solved on one thread
BASE_BIT, TOOL_BIT = 8, 16  # the labels' own bits for the base and tool groups (_Evaluator._models)


@dataclass(frozen=True)
class BaseGrid:
    """Candidate base poses in the compartment frame C: ``nx`` x ``ny`` cells over
    ``x_m`` x ``y_m`` [m] (cell centres) and yaws from ``yaw_deg[0]`` to ``yaw_deg[1]`` in
    ``yaw_step_deg`` steps (both ends included).

    The default grid (0.40 m deep x 0.20 m wide, 8 mm x 4 mm cells) stands in front of the
    man-way, from 1.15 m to 0.75 m before its wall: it spans the arm's reach limit (no IK
    beyond about x = -1.10 m) and the near poses where the base crowds the wall, with the
    arm base (0.2 m ahead of the base centre, 0.75 m up) about 1 m from the seat."""

    x_m: tuple[float, float] = (-1.15, -0.75)
    y_m: tuple[float, float] = (-0.10, 0.10)
    nx: int = 50
    ny: int = 50
    yaw_deg: tuple[float, float] = (-90.0, 90.0)
    yaw_step_deg: float = 0.5

    def __post_init__(self):
        for name in ("x_m", "y_m", "yaw_deg"):
            lo, hi = check_finite(name, getattr(self, name), (2,))
            if not lo < hi:
                raise InvalidInputError(f"{name} must be (low, high) with low < high, got {(lo, hi)}")
        if self.nx < 2 or self.ny < 2:
            raise InvalidInputError(f"nx and ny must be >= 2, got {self.nx}, {self.ny}")
        if not (np.isfinite(self.yaw_step_deg) and self.yaw_step_deg > 0):
            raise InvalidInputError(f"yaw_step_deg must be > 0, got {self.yaw_step_deg}")

    @property
    def dx(self) -> float:
        return (self.x_m[1] - self.x_m[0]) / self.nx

    @property
    def dy(self) -> float:
        return (self.y_m[1] - self.y_m[0]) / self.ny

    def xs(self) -> np.ndarray:
        return self.x_m[0] + (np.arange(self.nx) + 0.5) * self.dx

    def ys(self) -> np.ndarray:
        return self.y_m[0] + (np.arange(self.ny) + 0.5) * self.dy

    def yaws_deg(self) -> np.ndarray:
        n = int(round((self.yaw_deg[1] - self.yaw_deg[0]) / self.yaw_step_deg)) + 1
        return self.yaw_deg[0] + np.arange(n) * self.yaw_step_deg

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.nx, self.ny, len(self.yaws_deg())

    def pose(self, idx) -> np.ndarray:
        """Planar pose (x [m], y [m], yaw [rad]) in C of grid index (i, j, k)."""
        i, j, k = (int(v) for v in idx)
        return np.array([self.xs()[i], self.ys()[j], np.deg2rad(self.yaws_deg()[k])])


class IrmStats(Record):
    """Counts and wall times of an IRM search (one record: the API's and the run log's,
    :mod:`twin.records`)."""

    cells: int = Field(description="grid cells (x, y)")
    yaw_samples: int
    poses_evaluated: int = Field(description="base poses scored (cells x yaws)")
    reachable_poses: int
    ik_solutions: int = Field(description="geometric IK branches of the reachable poses")
    feasible_poses: int = Field(description="poses with at least one collision-free branch")
    best_count: int = Field(description="|b| at b_opt: collision-free branches")
    collision_checked_poses: int
    collision_checks: int
    inferred_poses: int = Field(description="poses labelled from their block's corners")
    levels: int = Field(description="subdivision levels")
    seconds_reach: float = Field(description="wall time [s]")
    seconds_collision: float = Field(description="wall time [s]")
    seconds_search: float = Field(description="wall time [s]")
    seconds: float = Field(description="wall time of the whole search [s]")


@dataclass
class IRMResult:
    """The scored grid. ``free_mask`` (nx, ny, nyaw) uint8: bit b set when IK branch b is
    reachable and collision free; ``reachable`` (nx, ny, nyaw) bool; ``feasibility`` d_i
    (Eq. 7); ``robust`` the worst d over the base-error box; ``b_opt`` (x, y, yaw [rad]) in C
    and its index; ``q_opt`` (K, 6) the collision-free IK solutions at b_opt (verified by
    the checker), best clearance first; ``stats``: counts and timings."""

    grid: BaseGrid
    target_c: np.ndarray
    free_mask: np.ndarray
    reachable: np.ndarray
    evaluated: np.ndarray
    feasibility: np.ndarray
    robust: np.ndarray
    b_opt: np.ndarray
    b_opt_index: tuple[int, int, int]
    q_opt: np.ndarray
    stats: IrmStats

    @property
    def counts(self) -> np.ndarray:
        """|b_i|: collision-free IK branches per base pose, (nx, ny, nyaw)."""
        return _POPCOUNT[self.free_mask]

    def heatmap(self) -> tuple[np.ndarray, np.ndarray]:
        """Per cell (nx, ny): the best feasibility over yaw, and the yaw [deg] giving it
        (best robust score first, then feasibility)."""
        key = self.robust * 2.0 + self.feasibility  # robust dominates; both in [0, 1]
        k = np.argmax(key, axis=2)
        best = np.take_along_axis(self.feasibility, k[..., None], 2)[..., 0]
        return best, self.grid.yaws_deg()[k]

    def cell_scores(self) -> np.ndarray:
        """(nx, ny) the paper's per-cell score (Eqs. 5-8 with B = the 2,500 cells): the
        collision-free (yaw, IK branch) pairs of each cell over the most of any cell."""
        per_cell = self.counts.sum(axis=2).astype(float)
        return per_cell / max(per_cell.max(), 1.0)

    def paper_cell(self) -> np.ndarray:
        """Eq. 13 over cells as the paper does it: (x, y) of the best cell and its best
        yaw [rad] (robust score first, then facing the target), in C."""
        i, j = np.unravel_index(int(np.argmax(self.cell_scores())), self.cell_scores().shape)
        x, y, yaws = self.grid.xs()[i], self.grid.ys()[j], np.deg2rad(self.grid.yaws_deg())
        facing = np.abs(wrap_angle(yaws - np.arctan2(self.target_c[1, 3] - y, self.target_c[0, 3] - x)))
        key = self.robust[i, j] * 2.0 + self.feasibility[i, j] - 1e-3 * facing  # ties: face the target
        return np.array([x, y, yaws[int(np.argmax(key))]])

    def heatmap_cells(self, compartment_w=None) -> list[dict]:
        """The heat map as data to draw on the floor: one dict per cell with its centre
        ``x``, ``y`` [m] in C (and ``wx``, ``wy`` in the world when ``compartment_w`` =
        (x, y, yaw) of C is given), ``score`` (best d over yaw), ``mean`` (mean d over yaw),
        ``cell_score`` (the paper's per-cell score, :meth:`cell_scores`), ``robust`` (best
        robust score over yaw) and ``yaw_deg`` (the yaw giving it, in C)."""
        best, yaw = self.heatmap()
        rob = self.robust.max(axis=2)
        mean = self.feasibility.mean(axis=2)
        cscore = self.cell_scores()
        xs, ys = self.grid.xs(), self.grid.ys()
        t = None if compartment_w is None else planar(*check_finite("compartment_w", compartment_w, (3,)))
        out = []
        for i, x in enumerate(xs):
            for j, y in enumerate(ys):
                cell = {"x": round(float(x), 4), "y": round(float(y), 4), "score": round(float(best[i, j]), 4),
                        "mean": round(float(mean[i, j]), 4), "cell_score": round(float(cscore[i, j]), 4),
                        "robust": round(float(rob[i, j]), 4),
                        "yaw_deg": round(float(yaw[i, j]), 2)}
                if t is not None:
                    w = t @ np.array([x, y, 0.0, 1.0])
                    cell["wx"], cell["wy"] = round(float(w[0]), 4), round(float(w[1]), 4)
                out.append(cell)
        return out


def target_in_compartment(twin) -> np.ndarray:
    """The attach target (MJCF site ``target``, the TCP at attach) in C, 4 x 4 [m]."""
    from manway.twin.transforms import make_transform

    p, q = twin.site_pose(c.SITE_TARGET)
    return np.linalg.inv(twin.compartment_transform()) @ make_transform(p, q)


def world_base_pose(compartment_w, b_c) -> np.ndarray:
    """Eq. 11: the world base pose (x, y, yaw) of base pose ``b_c`` (x, y, yaw in C) given
    the (perceived) compartment pose ``compartment_w`` = (x, y, yaw) in the world."""
    cw = check_finite("compartment_w", compartment_w, (3,))
    b = check_finite("b_c", b_c, (3,))
    t = planar(*cw) @ planar(*b)
    return np.array([t[0, 3], t[1, 3], float(wrap_angle(cw[2] + b[2]))])


def base_in_compartment(compartment_w, base_w) -> np.ndarray:
    """Inverse of :func:`world_base_pose`: a world base pose (x, y, yaw) in C."""
    cw = check_finite("compartment_w", compartment_w, (3,))
    bw = check_finite("base_w", base_w, (3,))
    t = np.linalg.inv(planar(*cw)) @ planar(*bw)
    return np.array([t[0, 3], t[1, 3], float(wrap_angle(bw[2] - cw[2]))])


def reachable_poses(grid: BaseGrid, target_c: np.ndarray) -> np.ndarray:
    """(nx, ny, nyaw) bool: the attach pose has IK solutions from each base pose (Eq. 4
    with the closed-form reachability of Eq. 3). All 8 branches exist where one does
    (the shoulder branches have the same elbow geometry, q3 -> -q3 keeps |q3|)."""
    t = check_finite("target_c", target_c, (4, 4))
    reach_to_flange = D6 + TOOL_FROM_FLANGE[2, 3]
    pw = t[:3, 3] - reach_to_flange * t[:3, 2]  # wrist centre in C (fixed)
    x, y = grid.xs()[:, None, None], grid.ys()[None, :, None]
    yaw = np.deg2rad(grid.yaws_deg())[None, None, :]
    mx, my, mz = c.ARM_MOUNT_M
    ax = x + mx * np.cos(yaw) - my * np.sin(yaw)
    ay = y + mx * np.sin(yaw) + my * np.cos(yaw)
    r2 = (pw[0] - ax) ** 2 + (pw[1] - ay) ** 2
    u2 = r2 - D2 * D2
    w = pw[2] - mz - D1
    cos3 = (u2 + w * w - A2 * A2 - D4 * D4) / (2 * A2 * D4)
    return (u2 >= 0) & (cos3 <= 1.0) & (cos3 >= np.cos(_Q3_MAX))


class _Evaluator:
    """Exact labels of grid nodes: closed-form IK + the MuJoCo collision checker."""

    def __init__(self, grid: BaseGrid, target_c: np.ndarray, checker: CollisionChecker, threads: int | None = None,
                 split_fixed: bool = False):
        self.grid, self.t, self.checker = grid, target_c, checker
        self.split_fixed = bool(split_fixed)
        self._split = None  # (labels' model, the constant pairs' model) once made (_models)
        self._const_collides = None
        ids = checker.ids
        pos = checker.model.body_pos[ids.compartment_body]
        quat = checker.model.body_quat[ids.compartment_body]
        yaw = 2.0 * np.arctan2(quat[3], quat[0])
        self.t_wc = planar(pos[0], pos[1], yaw)
        self.cyaw = float(yaw)
        self.xs, self.ys, self.yaws = grid.xs(), grid.ys(), np.deg2rad(grid.yaws_deg())
        self.threads = max(1, min(2, os.cpu_count() or 1)) if threads is None else int(threads)  # the checks'
        if self.threads < 1:
            raise InvalidInputError(f"threads must be >= 1, got {threads}")
        self.n_checks = 0
        self.n_nodes = 0
        self.seconds_collision = 0.0

    def arm_targets(self, nodes: np.ndarray) -> np.ndarray:
        """(K, 4, 4) the attach pose in the arm base frame from each node's base pose."""
        x, y, yaw = self.xs[nodes[:, 0]], self.ys[nodes[:, 1]], self.yaws[nodes[:, 2]]
        cy, sy = np.cos(yaw), np.sin(yaw)
        mx, my, mz = c.ARM_MOUNT_M
        a = np.stack([x + mx * cy - my * sy, y + mx * sy + my * cy, np.full_like(x, mz)], 1)
        rz_t = np.zeros((len(x), 3, 3))  # RotZ(-yaw)
        rz_t[:, 0, 0], rz_t[:, 0, 1], rz_t[:, 1, 0], rz_t[:, 1, 1], rz_t[:, 2, 2] = cy, sy, -sy, cy, 1.0
        out = np.zeros((len(x), 4, 4))
        out[:, :3, :3] = rz_t @ self.t[:3, :3]
        out[:, :3, 3] = (rz_t @ (self.t[:3, 3] - a)[:, :, None])[:, :, 0]
        out[:, 3, 3] = 1.0
        return out

    def base_world(self, pose_c: np.ndarray) -> tuple[float, float, float]:
        t = self.t_wc @ planar(*pose_c)
        return float(t[0, 3]), float(t[1, 3]), float(np.arctan2(t[1, 0], t[0, 0]))

    def solutions(self, nodes: np.ndarray, verify: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """IK branches (ik_branches) of the nodes' attach poses; a large batch in parts on the
        checks' threads (numpy lets go of the GIL; each pose's branches are computed alone,
        so the answers are the same whichever part holds it)."""
        targets = self.arm_targets(nodes)  # RotZ(-yaw) times the checked target: proper rotations
        n_parts = self.threads if len(nodes) >= SPLIT_MIN_IK else 1
        if n_parts == 1:
            return ik_branches(targets, verify=verify, checked_input=True)
        parts = np.array_split(np.arange(len(nodes)), n_parts)
        out: list = [None] * n_parts

        def run(i):
            out[i] = ik_branches(targets[parts[i]], verify=verify, checked_input=True)

        workers = [threading.Thread(target=run, args=(i,)) for i in range(n_parts)]
        for w in workers:
            w.start()
        for w in workers:
            w.join()
        return np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out])

    def _models(self) -> tuple:
        """(model the labels are computed on, model of the pairs left out of it or None).

        Without ``split_fixed``: the checker's model, None. With it, a copy whose bits leave
        out the pairs that are the same at every grid pose and branch: the TCP is at the
        attach pose in C at every node and branch, so the tool group (the joint-6 body and
        what it carries: link 6, the gripper, its cups, the camera) stands still in C, as do
        the compartment, the stand and the free dam; so the tool's pairs with them, and the
        pairs inside the tool group and inside the base group (the base and what it carries
        up to joint 1), have one answer for the whole search, checked once on the second
        model (:meth:`free_masks`). Every other pair (the moving links with everything, the
        base with the surroundings and the tool) is the checker's own, with its geoms,
        margins and colliders, so the labels are the same; only where the robot's geoms are
        labelled as the checker labels them when not holding (robot bit, conaffinity
        robot|env|dam), else no split."""
        if self._split is not None:
            return self._split
        m = self.checker.model
        self._split = (m, None)
        if not self.split_fixed:
            return self._split
        import copy

        from manway.twin.collision import DAM_BIT, ENV_BIT, ROBOT_BIT

        ids = self.checker.ids
        geoms = np.asarray(ids.robot_geoms, int)
        if not len(geoms) or np.any(m.geom_contype[geoms] != ROBOT_BIT) or \
                np.any(m.geom_conaffinity[geoms] != ROBOT_BIT | ENV_BIT | DAM_BIT):
            return self._split
        if np.any((m.geom_contype | m.geom_conaffinity) & (BASE_BIT | TOOL_BIT)):
            return self._split  # the bits are taken
        adr = [int(np.flatnonzero(m.jnt_qposadr == a)[0]) for a in np.asarray(ids.arm_qpos).tolist()]
        arm_bodies = [int(m.jnt_bodyid[j]) for j in adr]
        tool_root = arm_bodies[-1]

        def group(b: int) -> int:
            chain = [b]
            while chain[-1] != 0:
                chain.append(int(m.body_parentid[chain[-1]]))
            if tool_root in chain:
                return TOOL_BIT
            return ROBOT_BIT if any(a in chain for a in arm_bodies) else BASE_BIT

        grp = np.array([group(int(m.geom_bodyid[g])) for g in geoms])
        everything = ROBOT_BIT | ENV_BIT | DAM_BIT
        red, const = copy.copy(m), copy.copy(m)
        # labels: the moving links against all; the base against all but itself; the tool
        # against the moving links and the base only
        red.geom_contype[geoms] = grp
        red.geom_conaffinity[geoms] = np.select([grp == ROBOT_BIT, grp == BASE_BIT],
                                                [everything | BASE_BIT | TOOL_BIT, everything | TOOL_BIT],
                                                ROBOT_BIT | BASE_BIT)
        # the constant pairs: the tool against the surroundings and itself, the base against itself
        const.geom_contype[geoms] = np.where(grp == ROBOT_BIT, 0, grp)
        const.geom_conaffinity[geoms] = np.select([grp == TOOL_BIT, grp == BASE_BIT],
                                                  [ENV_BIT | DAM_BIT | TOOL_BIT, BASE_BIT], 0)
        for mm in (red, const):  # the broadphase's body filter follows the geoms' bits
            for geom_bits, body_bits in ((mm.geom_contype, mm.body_contype),
                                         (mm.geom_conaffinity, mm.body_conaffinity)):
                ors = np.zeros(mm.nbody, dtype=body_bits.dtype)
                np.bitwise_or.at(ors, np.asarray(mm.geom_bodyid, np.intp), geom_bits.astype(body_bits.dtype))
                body_bits[:] = ors
        self._split = (red, const)
        return self._split

    def _datas(self, n: int) -> list:
        """``n`` copies of the checker's MjData (its bits, margins and poses), made once."""
        m, d = self._models()[0], self.checker.data
        if len(getattr(self, "_copies", [])) != n:
            self._copies = [mujoco.MjData(m) for _ in range(n)]
        for dd in self._copies:
            mujoco.mj_copyData(dd, m, d)
        return self._copies

    def _constant_collides(self, bw: np.ndarray, q: np.ndarray) -> bool:
        """Whether the pairs left out of the labels' model collide (the same at every pose and
        branch: :meth:`_models`), checked once at base pose ``bw`` with arm ``q``."""
        const = self._models()[1]
        if const is None:
            return False
        if self._const_collides is None:
            ids = self.checker.ids
            d = mujoco.MjData(const)
            mujoco.mj_copyData(d, const, self.checker.data)
            d.qpos[ids.base_qpos] = bw
            d.qpos[ids.arm_qpos] = q
            mujoco.mj_kinematics(const, d)
            mujoco.mj_collision(const, d)
            self._const_collides = bool(d.ncon > 0)
        return self._const_collides

    def _label(self, d, pairs_n: np.ndarray, bw: np.ndarray, qsel: np.ndarray, free: np.ndarray,
               out_idx: np.ndarray | None = None) -> None:
        """The checker's own query (CollisionChecker.in_collision: set qpos, kinematics,
        collision, any contact) on ``d``, unrolled over (base pose, branch) pairs to save the
        per-call overhead; ``free[out_idx]`` (default: all) gets the answers."""
        m = self._models()[0]
        ids = self.checker.ids
        bsl, asl = _as_slice(ids.base_qpos), _as_slice(ids.arm_qpos)
        qpos = d.qpos
        kin, col = mujoco.mj_kinematics, mujoco.mj_collision
        res = np.zeros(len(pairs_n), bool)
        last = -1
        for i, n in enumerate(pairs_n.tolist()):
            if n != last:
                qpos[bsl] = bw[n]
                last = n
            qpos[asl] = qsel[i]
            kin(m, d)
            col(m, d)
            res[i] = d.ncon == 0
        if out_idx is None:
            free[:] = res
        else:
            free[out_idx] = res

    def free_masks(self, nodes: np.ndarray, bits: np.ndarray | None = None) -> np.ndarray:
        """(K,) uint8 bit masks of the collision-free IK branches at grid nodes (K, 3);
        only the branches in ``bits`` (K,) are checked (default: all), others read 0."""
        out = np.zeros(len(nodes), np.uint8)
        if not len(nodes):
            return out
        # labels need existence only (exact: reach and limits); b_opt's solutions are
        # recomputed with the forward-kinematics check
        q, valid = self.solutions(nodes, verify=False)
        if bits is not None:
            valid &= (np.asarray(bits, np.uint8)[:, None] >> np.arange(8, dtype=np.uint8)) & 1 == 1
        t0 = time.perf_counter()
        x, y, yaw = self.xs[nodes[:, 0]], self.ys[nodes[:, 1]], self.yaws[nodes[:, 2]]
        bw = np.stack([self.t_wc[0, 3] + self.t_wc[0, 0] * x + self.t_wc[0, 1] * y,
                       self.t_wc[1, 3] + self.t_wc[1, 0] * x + self.t_wc[1, 1] * y,
                       self.cyaw + yaw], axis=1)
        # the checker's own query, unrolled (_label), on the cores: labels are the same
        # whichever thread computes them
        pairs_n, pairs_b = np.nonzero(valid)
        qsel = q[pairs_n, pairs_b]
        free = np.zeros(len(pairs_n), bool)
        parts = np.array_split(np.arange(len(pairs_n)), self.threads if len(pairs_n) >= SPLIT_MIN_PAIRS else 1)
        if len(pairs_n) and self._constant_collides(bw[pairs_n[0]], qsel[0]):
            pass  # a pair the same everywhere collides: every label is "colliding"
        elif len(parts) == 1 and self._models()[1] is None:
            self._label(self.checker.data, pairs_n, bw, qsel, free)
        elif len(parts) == 1:
            self._label(self._datas(1)[0], pairs_n, bw, qsel, free)
        else:  # MuJoCo lets go of the GIL: each thread its own copy of the checker's state
            datas = self._datas(len(parts))
            threads = [threading.Thread(target=self._label, args=(dd, pairs_n[p], bw, qsel[p], free, p))
                       for dd, p in zip(datas, parts, strict=True)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
        np.bitwise_or.at(out, pairs_n[free], np.left_shift(1, pairs_b[free]).astype(np.uint8))
        self.n_checks += len(pairs_n)
        self.n_nodes += len(nodes)
        self.seconds_collision += time.perf_counter() - t0
        return out


def _restores_checker(pos: int):
    """Run with the checker as at attach, without the held dam (it touches the seat there
    by design: 5 mm standoff, inside the margin), and give its state back afterwards
    (base pose, arm, holding)."""

    def wrap(fn):
        @functools.wraps(fn)
        def inner(*args, **kwargs):
            checker = kwargs["checker"] if "checker" in kwargs else args[pos]
            qpos, holding = checker.data.qpos.copy(), checker.holding
            checker.set_holding(False)
            try:
                return fn(*args, **kwargs)
            finally:
                checker.data.qpos[:] = qpos
                if holding:
                    checker.set_holding(True)

        return inner

    return wrap


def _as_slice(idx: np.ndarray):
    """A slice for contiguous increasing indices (faster qpos writes), else the indices."""
    idx = np.asarray(idx)
    if len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx


def _fill_blocks(lo: np.ndarray, hi: np.ndarray, ref: np.ndarray, mask: np.ndarray, known: np.ndarray,
                 filled: np.ndarray) -> None:
    """Give the poses of the decided blocks (corners ``lo``, ``hi`` (B, 3), inclusive) their
    block's label ``ref`` (B,) on every bit not known yet; where blocks share a face the
    first block in order gives it (as filling them one after another would). In place."""
    if not len(lo):
        return
    dims = hi - lo + 1  # (B, 3)
    sizes = np.prod(dims, axis=1)
    block = np.repeat(np.arange(len(lo)), sizes)
    local = np.arange(int(sizes.sum())) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    dz, dy = dims[block, 2], dims[block, 1]
    ix = lo[block, 0] + local // (dz * dy)
    iy = lo[block, 1] + (local // dz) % dy
    iz = lo[block, 2] + local % dz
    lin = np.ravel_multi_index((ix, iy, iz), mask.shape)
    lin, first = np.unique(lin, return_index=True)  # the first block covering each pose
    kb = known.flat[lin]
    mask.flat[lin] = (mask.flat[lin] & kb) | (ref[block[first]] & ~kb)
    filled.flat[lin] |= kb != 0xFF
    known.flat[lin] = 0xFF


def _lattice(n: int, stride: int) -> np.ndarray:
    return np.unique(np.concatenate([np.arange(0, n - 1, stride), [n - 1]]))


def _robust(feas: np.ndarray, grid: BaseGrid, robust_xy_m: float, robust_yaw_deg: float) -> np.ndarray:
    """The worst feasibility over the base-error box (+-``robust_xy_m`` [m], +-``robust_yaw_deg``
    [deg]) of every pose; off the grid counts as infeasible."""
    kx = max(0, int(round(robust_xy_m / grid.dx)))
    ky = max(0, int(round(robust_xy_m / grid.dy)))
    kk = max(0, int(round(robust_yaw_deg / grid.yaw_step_deg)))
    return ndimage.minimum_filter(feas, size=(2 * kx + 1, 2 * ky + 1, 2 * kk + 1), mode="constant", cval=0.0)


@_restores_checker(0)
def irm_search(checker: CollisionChecker, target_c: np.ndarray, grid: BaseGrid | None = None,
               block_cells: tuple[int, int] = (7, 7), block_yaw_deg: float = 4.0,
               robust_xy_m: float = 0.02, robust_yaw_deg: float = 1.0,
               wide_xy_m: float = 0.05, wide_yaw_deg: float = 10.0, prefer_c=None,
               threads: int | None = None, split_fixed: bool = True) -> IRMResult:
    """Score every base pose of ``grid`` for the attach pose ``target_c`` (4 x 4 in C).

    ``checker``: the twin's collision checker (its compartment pose and margin as they
    are; the held dam is left out, see ``_restores_checker``; its state is given back).
    ``prefer_c`` (x [m], y [m], yaw [rad] in C, e.g. where the passage policy was trained
    to stand): b_opt is its grid pose wherever that is as robust as the best (the wide
    filter and the heading only break ties, and move with the geometry: on a plant model
    whose opening is a few mm smaller the tie-break moved b_opt 3-5 deg off the pose the
    policy runs from).
    ``threads``: the collision checks' threads (default: two, or one on one core; the labels
    are the same whichever).
    ``split_fixed``: check the pairs that are the same at every pose and branch once, not at
    every node (``_Evaluator._models``; the labels are the same, ~30 % less collision time);
    False: every pair at every node, as before.
    Raises PlanningError when no base pose of the grid has a collision-free IK solution.
    See the module docstring for the method.
    """
    grid = grid or BaseGrid()
    target_c = check_finite("target_c", target_c, (4, 4))
    _as_poses(target_c)  # a proper rotation (the IK's check, made once here: its poses are RotZ times this)
    t_start = time.perf_counter()
    shape = grid.shape
    reach = reachable_poses(grid, target_c)
    t_reach = time.perf_counter() - t_start
    # integral volume of reach for O(1) block counts
    cum = np.zeros(tuple(s + 1 for s in shape), np.int32)
    cum[1:, 1:, 1:] = reach.astype(np.int32).cumsum(0).cumsum(1).cumsum(2)

    ev = _Evaluator(grid, target_c, checker, threads, split_fixed=split_fixed)
    mask = np.zeros(shape, np.uint8)  # free branches (bits), exact or inferred
    known = np.where(reach, 0, 0xFF).astype(np.uint8)  # bits whose label is set
    evaluated = np.zeros(shape, bool)  # poses where the checker ran
    filled = np.zeros(shape, bool)  # poses given a label by inference

    stride_yaw = max(1, int(round(block_yaw_deg / grid.yaw_step_deg)))
    lx, ly, lk = _lattice(shape[0], block_cells[0]), _lattice(shape[1], block_cells[1]), _lattice(shape[2], stride_yaw)
    lo = np.stack(np.meshgrid(lx[:-1], ly[:-1], lk[:-1], indexing="ij"), -1).reshape(-1, 3)
    hi = np.stack(np.meshgrid(lx[1:], ly[1:], lk[1:], indexing="ij"), -1).reshape(-1, 3)
    unc = np.full(len(lo), 0xFF, np.uint8)  # per block: branches still undecided
    val = np.zeros(len(lo), np.uint8)  # per block: the label of its decided branches
    corner_sel = np.array([[a, b, g] for a in (0, 1) for b in (0, 1) for g in (0, 1)], bool)
    levels = 0
    while len(lo):
        levels += 1
        corners = np.where(corner_sel[None], hi[:, None], lo[:, None])  # (B, 8, 3)
        flat = corners.reshape(-1, 3)
        lin = np.ravel_multi_index(flat.T, shape)
        unc8, val8 = np.repeat(unc, 8), np.repeat(val, 8)
        kn = known.flat[lin]
        # decided branches of the block: take the block's label where not yet set
        dec = ~unc8 & ~kn
        if dec.any():
            np.bitwise_or.at(mask.reshape(-1), lin, val8 & dec)
            np.bitwise_or.at(known.reshape(-1), lin, dec)
        need_bits = np.zeros(int(np.prod(shape)), np.uint8)
        np.bitwise_or.at(need_bits, lin, unc8 & ~known.flat[lin])
        need_lin = np.unique(lin[need_bits[lin] != 0])
        if len(need_lin):
            nodes = np.stack(np.unravel_index(need_lin, shape), 1)
            bits = need_bits[need_lin]
            got = ev.free_masks(nodes, bits)
            mflat, kflat = mask.reshape(-1), known.reshape(-1)
            mflat[need_lin] = (mflat[need_lin] & ~bits) | (got & bits)
            kflat[need_lin] |= bits
            evaluated.flat[need_lin] = True
        cm = mask.flat[lin].reshape(-1, 8)  # (B, 8)
        rc = reach.flat[lin].reshape(-1, 8)
        has_ref = rc.any(axis=1)
        ref = cm[np.arange(len(cm)), np.argmax(rc, axis=1)]  # label of the first reachable corner
        diff = np.bitwise_or.reduce(np.where(rc, cm ^ ref[:, None], 0), axis=1).astype(np.uint8) & unc
        diff = np.where(has_ref, diff, unc)
        # near the reach boundary (mixed reach) only "in collision at every reachable corner"
        # is inferred; a branch free at a corner stays undecided (refined down to the poses)
        any_free = np.bitwise_or.reduce(np.where(rc, cm, 0), axis=1).astype(np.uint8)
        h1 = hi + 1
        n_reach = (cum[h1[:, 0], h1[:, 1], h1[:, 2]] - cum[lo[:, 0], h1[:, 1], h1[:, 2]]
                   - cum[h1[:, 0], lo[:, 1], h1[:, 2]] - cum[h1[:, 0], h1[:, 1], lo[:, 2]]
                   + cum[lo[:, 0], lo[:, 1], h1[:, 2]] + cum[lo[:, 0], h1[:, 1], lo[:, 2]]
                   + cum[h1[:, 0], lo[:, 1], lo[:, 2]] - cum[lo[:, 0], lo[:, 1], lo[:, 2]])
        mixed = n_reach < np.prod(h1 - lo, axis=1)
        diff = np.where(mixed, diff | (any_free & unc), diff)
        leaf = np.all(hi - lo <= 1, axis=1)
        # decided: the reachable corners agree on every undecided branch; the block's
        # reachable poses take their label (unreachable poses are exact zeros already)
        done = (diff == 0) & ~leaf & (n_reach > 0)
        _fill_blocks(lo[done], hi[done], ref[done], mask, known, filled)
        split = ~(done | leaf | (n_reach == 0))
        lo_s, hi_s = lo[split], hi[split]
        unc_s, val_s = diff[split], ref[split]
        mid = (lo_s + hi_s) // 2
        can = hi_s - lo_s > 1
        new = []
        for sel in corner_sel:
            keep = np.all(can | ~sel, axis=1)  # an unsplittable axis has one child only
            clo = np.where(sel & can, mid, lo_s)[keep]
            chi = np.where(~sel & can, mid, hi_s)[keep]
            new.append((clo, chi, unc_s[keep], val_s[keep]))
        lo = np.concatenate([n[0] for n in new])
        hi = np.concatenate([n[1] for n in new])
        unc = np.concatenate([n[2] for n in new])
        val = np.concatenate([n[3] for n in new])
    t_search = time.perf_counter() - t_start

    counts = _POPCOUNT[mask]
    best = int(counts.max())
    if best == 0:
        raise PlanningError("no base pose of the grid has a collision-free IK solution for the attach "
                            f"pose (grid x {grid.x_m} m, y {grid.y_m} m, yaw {grid.yaw_deg} deg in C)")
    feas = counts / best  # Eq. 7
    modes = "constant"  # off the grid counts as infeasible: nothing is known there
    robust = _robust(feas, grid, robust_xy_m, robust_yaw_deg)
    wide = ndimage.gaussian_filter(feas, sigma=(wide_xy_m / grid.dx, wide_xy_m / grid.dy,
                                                wide_yaw_deg / grid.yaw_step_deg), mode=modes, cval=0.0)
    # last tie-break: the base facing the target (its heading error to the target, small)
    heading = np.arctan2(target_c[1, 3] - grid.ys()[None, :, None], target_c[0, 3] - grid.xs()[:, None, None])
    facing = np.abs(wrap_angle(np.deg2rad(grid.yaws_deg())[None, None, :] - heading))
    key = np.where(robust == robust.max(), np.round(wide, 6) - 1e-7 * facing, -1.0)
    idx = np.unravel_index(int(np.argmax(key)), shape)
    if prefer_c is not None:
        px, py, pyaw = check_finite("prefer_c", prefer_c, (3,))
        near = (int(np.argmin(np.abs(grid.xs() - px))), int(np.argmin(np.abs(grid.ys() - py))),
                int(np.argmin(np.abs(wrap_angle(np.deg2rad(grid.yaws_deg()) - pyaw)))))
        if robust[near] >= robust.max():
            idx = near
    b_opt = grid.pose(idx)
    # verify b_opt exactly (it may be an inferred pose): collision-free IK solutions
    q, valid = ev.solutions(np.array([idx]))
    checker.set_base_pose(*ev.base_world(b_opt))
    qv = q[0, valid[0]]
    qv = qv[~checker.in_collision(qv)] if len(qv) else qv
    if not len(qv):
        raise VerificationError(f"b_opt {np.round(b_opt, 4).tolist()} (C) has no collision-free IK solution "
                                "when checked exactly; the inference missed a collision")
    qv = qv[np.argsort(-checker.clearance(qv))]
    t_total = time.perf_counter() - t_start
    n_reach = int(reach.sum())
    stats = IrmStats(**{
        "cells": grid.nx * grid.ny,
        "yaw_samples": shape[2],
        "poses_evaluated": int(np.prod(shape)),
        "reachable_poses": n_reach,
        "ik_solutions": n_reach * 8,  # geometric branches (x 32 joint variants each)
        "feasible_poses": int((counts > 0).sum()),
        "best_count": best,
        "collision_checked_poses": int(evaluated.sum()),
        "collision_checks": ev.n_checks,
        "inferred_poses": int(filled.sum()),
        "levels": levels,
        "seconds_reach": round(t_reach, 3),
        "seconds_collision": round(ev.seconds_collision, 3),
        "seconds_search": round(t_search, 3),
        "seconds": round(t_total, 3),
    })
    return IRMResult(grid, target_c, mask, reach, evaluated, feas, robust, b_opt,
                     tuple(int(v) for v in idx), qv, stats)


_CACHE: OrderedDict = OrderedDict()
CACHE_SIZE = 4  # a result holds ~30 MB of grids
DISK_CACHE_ENV = "MANWAY_IRM_CACHE"  # a folder: cached_search keeps its results there too (a prepared site's)
DISK_CACHE_VERSION = 1  # bump when the search's labels or scores change


def _model_hash(checker: CollisionChecker) -> str:
    """A hash of what the search's labels depend on in the checker's model, in C: every
    geom's type, size, local pose, bits and margin, and every body's local pose except the
    compartment body's (its pose is C itself: the result holds for any)."""
    import hashlib

    m = checker.model
    keep = np.arange(m.nbody) != checker.ids.compartment_body
    h = hashlib.sha256()
    for a in (m.geom_type, m.geom_bodyid, m.geom_contype, m.geom_conaffinity, np.round(m.geom_size, 7),
              np.round(m.geom_pos, 7), np.round(m.geom_quat, 7), np.round(m.geom_margin, 7),
              np.round(m.body_pos[keep], 7), np.round(m.body_quat[keep], 7), np.round(m.body_margin, 7)):
        h.update(np.ascontiguousarray(a + 0 if a.dtype.kind == "f" else a).tobytes())
    return h.hexdigest()


@_restores_checker(0)
def disk_key(checker: CollisionChecker, target_c: np.ndarray, grid: BaseGrid, prefer_c=None) -> str:
    """The file stem of a search's result in a disk cache: a hash of the target (to the
    micrometre), the grid, the margin, the checker's model (:func:`_model_hash`, without the
    held dam, as the search sees it), its plant model's geometry and ``prefer_c``. Like the
    in-memory cache it leaves out the free dam's pose."""
    import hashlib
    import json

    t = (np.round(check_finite("target_c", target_c, (4, 4)), 6) + 0.0).tolist()
    body = {"v": DISK_CACHE_VERSION, "target_c": t, "grid": repr(grid), "margin_m": round(float(checker.margin_m), 6),
            "holding": False, "model": _model_hash(checker),
            "plant": None if checker.plant is None else checker.plant.geometry_id,
            "prefer_c": None if prefer_c is None else np.round(np.asarray(prefer_c, float), 6).tolist()}
    return "irm-" + hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:16]


def save_result(result: IRMResult, path) -> str:
    """Write ``result`` to ``path`` (.npz): the masks, b_opt's index and solutions and the
    stats; :func:`load_result` rebuilds the scores from them."""
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, free_mask=result.free_mask, reachable=result.reachable, evaluated=result.evaluated,
                            target_c=result.target_c, b_opt_index=np.array(result.b_opt_index), q_opt=result.q_opt,
                            stats=np.array(result.stats.model_dump_json()))
    tmp.replace(path)  # whole or not at all
    return str(path)


@_restores_checker(1)
def load_result(path, checker: CollisionChecker, grid: BaseGrid, robust_xy_m: float = 0.02,
                robust_yaw_deg: float = 1.0) -> IRMResult | None:
    """The result :func:`save_result` wrote, its scores (Eq. 7, the robust filter) computed
    again; b_opt's solutions are checked again with ``checker`` (None when they collide or
    the file does not fit ``grid``: the caller searches)."""
    with np.load(path) as z:
        mask, reach, evaluated = z["free_mask"], z["reachable"], z["evaluated"]
        target_c, idx, q_opt = z["target_c"], tuple(int(v) for v in z["b_opt_index"]), z["q_opt"]
        stats = IrmStats.model_validate_json(str(z["stats"]))
    if mask.shape != grid.shape or not len(q_opt):
        return None
    b_opt = grid.pose(idx)
    ev = _Evaluator(grid, target_c, checker, 1)
    checker.set_base_pose(*ev.base_world(b_opt))
    if checker.in_collision(q_opt).any():
        return None
    counts = _POPCOUNT[mask]
    feas = counts / int(counts.max())
    robust = _robust(feas, grid, robust_xy_m, robust_yaw_deg)
    return IRMResult(grid, target_c, mask, reach, evaluated, feas, robust, b_opt, idx, q_opt, stats)


def cached_search(checker: CollisionChecker, target_c: np.ndarray, grid: BaseGrid | None = None,
                  prefer_c=None, disk_dir=None) -> IRMResult:
    """:func:`irm_search`, computed once per process for a given target, grid, margin and
    compartment geometry (the checker's plant model, :attr:`CollisionChecker.plant`)
    (the result lives in C, so it holds for any compartment pose); for the task and the
    console, which need b_opt and the heat map more than once. The target is compared to
    the micrometre, signed zeros made one (it comes through the inverse of each scene's
    compartment pose: its zeros came out as 0.0 or -0.0, different bytes, so every scene of
    a shift added a result of ~30 MB), and at most ``CACHE_SIZE`` results are kept (least
    recently used out).

    With ``disk_dir`` (default: the folder named by ``MANWAY_IRM_CACHE``, which ``manway
    site prepare``'s directory sets for serve and evaluate) a result is also read from and
    written to ``<disk_dir>/<disk_key>.npz`` (:func:`disk_key`: the same inputs and the
    checker's model), so a prepared site's search is a file read (~0.1 s) in every process."""
    from pathlib import Path

    grid = grid or BaseGrid()
    t = check_finite("target_c", target_c, (4, 4))
    key = ((np.round(t, 6) + 0.0).tobytes(), grid, round(float(checker.margin_m), 6),  # + 0.0: -0.0 is 0.0
           None if checker.plant is None else checker.plant.geometry_id,  # the compartment as the checker has it
           None if prefer_c is None else tuple(np.round(np.asarray(prefer_c, float), 6)))
    disk_dir = disk_dir if disk_dir is not None else os.environ.get(DISK_CACHE_ENV) or None
    path = None if disk_dir is None else Path(disk_dir) / f"{disk_key(checker, t, grid, prefer_c)}.npz"
    if key in _CACHE:
        _CACHE.move_to_end(key)
        if path is not None and not path.is_file():
            save_result(_CACHE[key], path)
    else:
        res = None
        if path is not None and path.is_file():
            res = load_result(path, checker, grid)
        if res is None:
            res = irm_search(checker, t, grid, prefer_c=prefer_c)
            if path is not None:
                save_result(res, path)
        _CACHE[key] = res
        while len(_CACHE) > CACHE_SIZE:
            _CACHE.popitem(last=False)
    return _CACHE[key]


def place_base(checker: CollisionChecker, target_c: np.ndarray, compartment_w,
               grid: BaseGrid | None = None) -> tuple[np.ndarray, IRMResult]:
    """Algorithm 1, lines 1-5 and Eq. 11 in one call: search the grid for ``target_c``
    (4 x 4 in C) and place b_opt by the (perceived) compartment pose ``compartment_w``
    (x, y, yaw in W). Returns p* (x, y, yaw in W) and the search result (its ``q_opt``
    are the attach configurations at b_opt). The search is in C, so one result serves any
    compartment pose: it is cached (:func:`cached_search`)."""
    res = cached_search(checker, target_c, grid)
    return world_base_pose(compartment_w, res.b_opt), res


@_restores_checker(1)
def verify_inference(result: IRMResult, checker: CollisionChecker, samples: int = 500,
                     seed: int = 0) -> dict:
    """Check ``samples`` random inferred poses exactly; returns the number checked, how many
    have a different set of free branches, and how many differ in whether any is free."""
    idx = np.argwhere(~result.evaluated & result.reachable)
    if not len(idx):
        return {"samples": 0, "mask_mismatches": 0, "feasible_mismatches": 0}
    rng = np.random.default_rng(seed)
    pick = idx[rng.choice(len(idx), size=min(samples, len(idx)), replace=False)]
    ev = _Evaluator(result.grid, result.target_c, checker)
    exact = ev.free_masks(pick)
    got = result.free_mask[pick[:, 0], pick[:, 1], pick[:, 2]]
    return {"samples": len(pick), "mask_mismatches": int((exact != got).sum()),
            "feasible_mismatches": int(((exact > 0) != (got > 0)).sum())}


@_restores_checker(0)
def exhaustive_masks(checker: CollisionChecker, target_c: np.ndarray, grid: BaseGrid) -> np.ndarray:
    """(nx, ny, nyaw) uint8 free-branch masks with the checker run at every pose (no
    inference): the reference that :func:`irm_search` is checked against (slow: ~8 checks
    per reachable pose)."""
    ev = _Evaluator(grid, check_finite("target_c", target_c, (4, 4)), checker)
    reach = reachable_poses(grid, target_c)
    out = np.zeros(grid.shape, np.uint8)
    nodes = np.argwhere(reach)
    for s in range(0, len(nodes), 20000):
        part = nodes[s:s + 20000]
        out[part[:, 0], part[:, 1], part[:, 2]] = ev.free_masks(part)
    return out


@_restores_checker(0)
def score_pose(checker: CollisionChecker, target_c: np.ndarray, pose_c) -> tuple[int, np.ndarray]:
    """|b| and the collision-free IK solutions (K, 6) of one base pose (x, y, yaw) in C,
    checked exactly."""
    pose_c = check_finite("pose_c", pose_c, (3,))
    grid = BaseGrid()
    ev = _Evaluator(grid, check_finite("target_c", target_c, (4, 4)), checker)
    ev.xs, ev.ys, ev.yaws = np.array([pose_c[0]]), np.array([pose_c[1]]), np.array([pose_c[2]])
    q, valid = ev.solutions(np.zeros((1, 3), int))
    qv = q[0, valid[0]]
    if not len(qv):
        return 0, qv
    checker.set_base_pose(*ev.base_world(pose_c))
    qv = qv[~checker.in_collision(qv)]
    return len(qv), qv


def save_heatmap_png(result: IRMResult, path, title: str | None = None) -> str:
    """Draw the heat map (paper Fig. 5a): best feasibility over yaw per cell, b_opt marked."""
    from matplotlib.figure import Figure

    best, yaw = result.heatmap()
    mean = result.feasibility.mean(axis=2)
    g = result.grid
    bx, by, byaw = result.b_opt
    fig = Figure(figsize=(11, 4.6), dpi=110)  # its own figure: no pyplot state, any thread
    axes = fig.subplots(1, 2)
    ext = (g.x_m[0], g.x_m[1], g.y_m[0], g.y_m[1])
    for ax, data, label in ((axes[0], best, "best d over yaw"), (axes[1], mean, "mean d over yaw (-90..90 deg)")):
        im = ax.imshow(data.T, origin="lower", cmap="viridis", vmin=0, vmax=1, aspect="equal", extent=ext)
        ax.plot([bx], [by], marker="*", color="red", markersize=14, markeredgecolor="white")
        ax.arrow(bx, by, 0.03 * np.cos(byaw), 0.03 * np.sin(byaw), color="red", width=0.002)
        ax.set_xlabel("base x in C [m] (man-way wall at x = 0)")
        ax.set_ylabel("base y in C [m]")
        ax.set_title(label, fontsize=9)
        fig.colorbar(im, ax=ax, label="feasibility d = |b| / max|b|", shrink=0.8)
    st = result.stats
    fig.suptitle(title or (f"IRM over {st.cells} cells x {st.yaw_samples} yaws; b_opt = "
                           f"({bx:.3f} m, {by:.3f} m, {np.rad2deg(byaw):.1f} deg) in C, |b| = {st.best_count}"),
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    return str(path)
