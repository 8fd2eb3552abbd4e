"""Navigation of the differential-drive base to the placement pose p* (paper Alg. 1).

Four parts, each a small typed piece over numpy arrays (planar poses are (x [m], y [m],
yaw [rad]) in the world W):

- **Obstacles and footprint** (:class:`FloorMap`): the compartment's outer cuboid and the
  dam stand as oriented rectangles on the floor (from the perceived compartment pose and
  ``twin.constants``), treated as full height. The robot's footprint is the base
  (0.8 x 0.6 m) grown to cover the arm as it is carried (its collision geoms' bounding
  spheres at the arm's configuration, e.g. the tool overhanging the front at ``home``).
- **Path** (:func:`plan_path`): A* on a 5 cm floor grid where the footprint's
  circumscribed disc (any heading) clears the obstacles by ``margin_m``, shortcut by line
  of sight, to a *pre-goal* ``approach_m`` behind p* on p*'s heading; from there one
  straight approach along that heading, checked with the footprint rectangle itself (the
  base may end closer to the wall than its turning disc). Every pose along the path
  (5 cm apart, turns included) is then checked with the twin's MuJoCo collision checker
  (whole robot, margin). A goal whose footprint overlaps an obstacle, an unreachable goal
  or a blocked path raises :class:`~twin.errors.PlanningError`.
- **Localisation** (:class:`Localiser`): an extended Kalman filter on (x, y, yaw) that
  predicts with the wheel odometry increments (process noise 5 % of the distance and
  3 % of the turn per step, plus a floor: wheel slip up to 5 %) and corrects with an
  absolute pose fix; while the base stands still, the pose is the mean of the fixes.
  The fix (:class:`AbsoluteFix`) models an external localiser (scan matching against the
  compartment / floor markers): ground truth plus zero-mean Gaussian noise, independent
  per axis and per fix, sigma 5 mm in x and y and 0.2 deg in yaw, at 10 Hz, from a seeded
  generator. Odometry drifts under ``Twin.slip``; the fix bounds that drift.
- **Tracking and alignment** (:class:`Navigator`): turn in place to each segment's
  heading, drive it with a line-tracking law (omega = k_psi e_psi + k_y v e_y) under a
  speed profile that decelerates at 80 % of the base's limit (the twin also applies its
  own speed and acceleration limits), stop, average the fixes for ``settle_s`` (2 s, 20
  fixes: about 1.1 mm and 0.05 deg) while standing, then correct: creep along the heading
  for a longitudinal error, back off and re-approach the line for a lateral error, turn in
  place for yaw; until the estimate is within ``tol_m`` / ``tol_deg`` (or
  ``max_corrections``). The base then holds zero twist.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

import numpy as np

from manway.twin import constants as c
from manway.twin.errors import InvalidInputError, PlanningError, StateError, check_finite
from manway.twin.transforms import planar_error, wrap_angle

CONTROL_DT_S = 0.02
_STEPS = int(round(CONTROL_DT_S / c.TIMESTEP_S))
MAX_GRID_CELLS = 1_000_000  # A* cells at most (the site's floor at 5 cm: 130 x 120 = 15,600)
PLAN_TIME_LIMIT_S = 10.0  # wall time A* may take [s]


# --- floor geometry -------------------------------------------------------------------------
@dataclass(frozen=True)
class Rect:
    """An oriented rectangle on the floor: centre (x, y) [m], yaw [rad], half sizes [m]."""

    cx: float
    cy: float
    yaw: float
    hx: float
    hy: float
    name: str = ""

    def to_local(self, p: np.ndarray) -> np.ndarray:
        cy, sy = np.cos(self.yaw), np.sin(self.yaw)
        d = np.asarray(p, float)[..., :2] - [self.cx, self.cy]
        return np.stack([cy * d[..., 0] + sy * d[..., 1], -sy * d[..., 0] + cy * d[..., 1]], -1)

    def distance(self, p: np.ndarray) -> np.ndarray:
        """Distance [m] from points (..., 2) to the rectangle (0 inside)."""
        q = np.abs(self.to_local(p)) - [self.hx, self.hy]
        return np.linalg.norm(np.maximum(q, 0.0), axis=-1)

    def corners(self) -> np.ndarray:
        cy, sy = np.cos(self.yaw), np.sin(self.yaw)
        loc = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * [self.hx, self.hy]
        return loc @ np.array([[cy, sy], [-sy, cy]]) + [self.cx, self.cy]


def rects_gap(a: Rect, b: Rect) -> float:
    """Separation [m] of two rectangles along the best of their 4 axes (> 0: apart; a
    lower bound of the true distance; <= 0: overlapping)."""
    ca, cb = a.corners(), b.corners()
    best = -np.inf
    for r in (a, b):
        for ang in (r.yaw, r.yaw + np.pi / 2):
            ax = np.array([np.cos(ang), np.sin(ang)])
            pa, pb = ca @ ax, cb @ ax
            best = max(best, pb.min() - pa.max(), pa.min() - pb.max())
    return float(best)


@dataclass(frozen=True)
class Footprint:
    """The robot's floor footprint in the base frame: x from ``back`` to ``front``, y within
    +-``half_width`` [m]."""

    back: float = -c.BASE_FOOTPRINT_M[0] / 2
    front: float = c.BASE_FOOTPRINT_M[0] / 2
    half_width: float = c.BASE_FOOTPRINT_M[1] / 2

    @classmethod
    def with_arm(cls, checker, q) -> Footprint:
        """The base footprint grown by the arm's collision geoms (bounding spheres) at
        configuration ``q`` (6,) [rad], as the twin's checker places them."""
        import mujoco

        q = check_finite("q", q, (6,))
        m, d, ids = checker.model, checker.data, checker.ids
        saved = d.qpos.copy()
        d.qpos[ids.base_qpos] = 0.0
        d.qpos[ids.arm_qpos] = q
        mujoco.mj_kinematics(m, d)
        lo, hi = np.array([cls.back, -cls.half_width]), np.array([cls.front, cls.half_width])
        deck = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "deck")
        for g in ids.robot_geoms:
            if g == deck:
                continue
            p, r = d.geom_xpos[g][:2], m.geom_rbound[g]
            lo, hi = np.minimum(lo, p - r), np.maximum(hi, p + r)
        d.qpos[:] = saved
        mujoco.mj_kinematics(m, d)
        return cls(back=float(lo[0]), front=float(hi[0]), half_width=float(max(-lo[1], hi[1])))

    @property
    def radius(self) -> float:
        """Circumscribed radius about the base centre [m] (the disc a turn in place sweeps)."""
        return float(np.hypot(max(-self.back, self.front), self.half_width))

    def rect(self, pose) -> Rect:
        x, y, yaw = pose
        mid = (self.front + self.back) / 2
        return Rect(x + mid * np.cos(yaw), y + mid * np.sin(yaw), yaw,
                    (self.front - self.back) / 2, self.half_width)


@dataclass
class FloorMap:
    """Obstacles on the floor (world frame) built from a compartment pose (x, y, yaw)."""

    obstacles: list[Rect] = field(default_factory=list)

    @classmethod
    def from_compartment(cls, compartment_w, stands=None) -> FloorMap:
        """The compartment at ``compartment_w`` (x, y, yaw in W) and its stands (``stands``:
        ``((x, y) in C [m], size [m])`` each, :func:`twin.assets_gen.job_stands_c`, the
        job's first; None: the testbed's one) as obstacles."""
        if stands is None:
            stands = ((c.STAND_CENTER_C, c.STAND_SIZE_M),)
        cx, cy, cyaw = check_finite("compartment_w", compartment_w, (3,))
        t = np.array([[np.cos(cyaw), -np.sin(cyaw)], [np.sin(cyaw), np.cos(cyaw)]])

        def rect_c(center_c, half, name):
            p = t @ np.asarray(center_c, float) + [cx, cy]
            return Rect(float(p[0]), float(p[1]), float(cyaw), float(half[0]), float(half[1]), name)

        lo, hi = c.CUBOID_MIN_C[:2], c.CUBOID_MAX_C[:2]
        comp = rect_c((lo + hi) / 2, (hi - lo) / 2, "compartment")
        out = [comp]
        for k, (centre, size) in enumerate(stands):
            out.append(rect_c(centre, np.array(size[:2], float) / 2, "dam stand" if k == 0 else f"dam stand {k}"))
        return cls(out)

    def clearance(self, p: np.ndarray) -> np.ndarray:
        """Distance [m] from points (..., 2) to the nearest obstacle."""
        return np.min([o.distance(p) for o in self.obstacles], axis=0)

    def footprint_gap(self, pose, fp: Footprint) -> tuple[float, str]:
        """Smallest separation [m] of the footprint at ``pose`` from the obstacles, and the
        name of the nearest obstacle."""
        r = fp.rect(pose)
        gaps = [(rects_gap(r, o), o.name) for o in self.obstacles]
        return min(gaps)


# --- path planning ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Path:
    """Waypoints (K, 3) (x, y, heading of the segment that ends there [rad]); the last
    is the goal pose; ``approach_from`` is the index of the pre-goal."""

    waypoints: np.ndarray
    approach_from: int

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.waypoints[:, :2], axis=0), axis=1).sum())


def check_on_floor(name: str, pose_w, compartment_w) -> None:
    """InvalidInputError unless the planar ``pose_w`` (x [m], y [m], yaw [rad] in W) lies on
    the site's floor (:data:`twin.constants.SITE_FLOOR_C_M`, in C placed at
    ``compartment_w``): a goal kilometres away is bad input, not a planning problem."""
    from manway.twin.transforms import planar

    x, y, _ = check_finite(name, pose_w, (3,))
    t_wc = planar(*check_finite("compartment_w", compartment_w, (3,)))
    p_c = t_wc[:3, :3].T @ (np.array([x, y, 0.0]) - t_wc[:3, 3])
    (x0, x1), (y0, y1) = c.SITE_FLOOR_C_M
    if not (x0 <= p_c[0] <= x1 and y0 <= p_c[1] <= y1):
        raise InvalidInputError(f"{name} ({x:.3f} m, {y:.3f} m in W) lies outside the site's floor: x in [{x0:g}, "
                                f"{x1:g}] m and y in [{y0:g}, {y1:g}] m in C expected, got ({p_c[0]:.3f} m, "
                                f"{p_c[1]:.3f} m) in C")


def check_goal(goal, floor: FloorMap, fp: Footprint, margin_m: float) -> None:
    """Raise PlanningError when the footprint at ``goal`` comes within ``margin_m`` of an
    obstacle (a goal inside the compartment or the stand)."""
    gap, name = floor.footprint_gap(goal, fp)
    if gap < margin_m:
        raise PlanningError(f"goal base pose ({goal[0]:.3f} m, {goal[1]:.3f} m, {np.rad2deg(goal[2]):.1f} deg) "
                            f"puts the robot's footprint {'inside' if gap < 0 else 'within'} "
                            f"{abs(gap):.3f} m of the {name} (margin {margin_m:.3f} m)")


def _line_free(floor: FloorMap, a, b, min_clear: float, step: float = 0.02) -> bool:
    n = max(2, int(np.ceil(np.linalg.norm(np.subtract(b, a)) / step)) + 1)
    pts = np.linspace(a, b, n)
    return bool(np.all(floor.clearance(pts) >= min_clear))


def plan_path(start, goal, floor: FloorMap, fp: Footprint, margin_m: float = 0.05,
              approach_m: float = 0.5, resolution_m: float = 0.05, checker=None, q_arm=None,
              cancelled=None, max_cells: int = MAX_GRID_CELLS, time_limit_s: float = PLAN_TIME_LIMIT_S) -> Path:
    """A collision-free path from ``start`` to ``goal`` (planar poses in W); see the module
    docstring. With ``checker`` (a CollisionChecker) and ``q_arm`` the path's poses are
    also checked with the whole robot in MuJoCo. Bounded: at most ``max_cells`` grid cells
    and ``time_limit_s`` [s] of search (PlanningError beyond), and ``cancelled()`` (e.g.
    an e-stop) ends it at once with StateError."""
    start = check_finite("start", start, (3,))
    goal = check_finite("goal", goal, (3,))
    if not (0.0 <= margin_m <= 0.5 and 0.0 < approach_m <= 3.0 and 0.01 <= resolution_m <= 0.5):
        raise InvalidInputError(f"margin_m in [0, 0.5], approach_m in (0, 3], resolution_m in [0.01, 0.5] "
                                f"expected, got {margin_m}, {approach_m}, {resolution_m}")
    check_goal(goal, floor, fp, margin_m)
    heading = np.array([np.cos(goal[2]), np.sin(goal[2])])
    pre = goal[:2] - approach_m * heading
    clear_disc = fp.radius + margin_m
    # the straight approach: the footprint rectangle at the goal heading, every 2 cm
    for s in np.linspace(0.0, approach_m, max(2, int(approach_m / 0.02) + 1)):
        p = np.array([*(pre + s * heading), goal[2]])
        gap, name = floor.footprint_gap(p, fp)
        if gap < margin_m:
            raise PlanningError(f"the straight approach to the goal is blocked by the {name} "
                                f"({gap:.3f} m from it, {s:.2f} m along the approach)")
    if floor.clearance(pre) < clear_disc:
        raise PlanningError(f"the pre-goal {np.round(pre, 3).tolist()} m ({approach_m} m behind the goal) is within "
                            f"{clear_disc:.2f} m of an obstacle: the base cannot turn there")
    if floor.clearance(start[:2]) < clear_disc:
        raise PlanningError(f"the start {np.round(start[:2], 3).tolist()} m is within {clear_disc:.2f} m of an "
                            "obstacle: the base cannot turn there")
    pts = _astar(start[:2], pre, floor, clear_disc, resolution_m, cancelled, max_cells, time_limit_s)
    # shortcut by line of sight
    short = [pts[0]]
    i = 0
    while i < len(pts) - 1:
        j = len(pts) - 1
        while j > i + 1 and not _line_free(floor, pts[i], pts[j], clear_disc):
            j -= 1
        short.append(pts[j])
        i = j
    xy = np.array(short + [goal[:2]])
    keep = np.r_[True, np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-6]
    xy = xy[keep]
    hd = np.r_[start[2], np.arctan2(np.diff(xy[:, 1]), np.diff(xy[:, 0]))]
    hd[-1] = goal[2]
    wps = np.column_stack([xy, hd])
    path = Path(wps, approach_from=len(wps) - 2)
    if checker is not None:
        _verify_with_checker(path, start, checker, q_arm)
    return path


def _astar(a: np.ndarray, b: np.ndarray, floor: FloorMap, clear: float, res: float, cancelled=None,
           max_cells: int = MAX_GRID_CELLS, time_limit_s: float = PLAN_TIME_LIMIT_S) -> list[np.ndarray]:
    import time

    pts = np.vstack([a, b, *[o.corners() for o in floor.obstacles]])
    lo, hi = pts.min(0) - clear - 1.0, pts.max(0) + clear + 1.0
    nx, ny = (np.ceil((hi - lo) / res).astype(int) + 1)
    if nx * ny > max_cells:  # before anything is allocated
        raise PlanningError(f"the floor grid from {np.round(a, 3).tolist()} m to {np.round(b, 3).tolist()} m would "
                            f"have {int(nx) * int(ny)} cells of {res:g} m; at most {max_cells}")
    t_end = time.monotonic() + time_limit_s
    gx, gy = np.meshgrid(lo[0] + np.arange(nx) * res, lo[1] + np.arange(ny) * res, indexing="ij")
    free = floor.clearance(np.stack([gx, gy], -1)) >= clear

    def cell(p):
        return tuple(np.clip(np.round((p - lo) / res).astype(int), 0, [nx - 1, ny - 1]))

    s, g = cell(a), cell(b)
    free[s] = free[g] = True
    moves = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)]
    cost = {s: 0.0}
    parent = {s: None}
    heap = [(0.0, s)]
    popped = 0
    while heap:
        _, cur = heapq.heappop(heap)
        if cur == g:
            break
        popped += 1
        if popped % 512 == 0:
            if cancelled is not None and cancelled():
                raise StateError("the path planning was cancelled (e-stop or abort); nothing moved")
            if time.monotonic() > t_end:
                raise PlanningError(f"no path found within {time_limit_s:g} s of search")
        for dx, dy in moves:
            nb = (cur[0] + dx, cur[1] + dy)
            if not (0 <= nb[0] < nx and 0 <= nb[1] < ny) or not free[nb]:
                continue
            ncost = cost[cur] + np.hypot(dx, dy)
            if ncost < cost.get(nb, np.inf):
                cost[nb] = ncost
                parent[nb] = cur
                heapq.heappush(heap, (ncost + np.hypot(g[0] - nb[0], g[1] - nb[1]), nb))
    if g not in parent:
        raise PlanningError(f"no collision-free path on the floor from {np.round(a, 3).tolist()} m to the "
                            f"pre-goal {np.round(b, 3).tolist()} m")
    out, cur = [], g
    while cur is not None:
        out.append(lo + np.array(cur) * res)
        cur = parent[cur]
    out = out[::-1]
    out[0], out[-1] = np.asarray(a, float), np.asarray(b, float)
    return out


def _verify_with_checker(path: Path, start, checker, q_arm) -> None:
    q = check_finite("q_arm", q_arm, (6,))
    poses = []
    prev = np.asarray(start, float)
    for wp in path.waypoints:
        hd = wp[2]
        turn = float(wrap_angle(hd - prev[2]))
        for a in np.linspace(0, turn, max(2, int(abs(turn) / 0.05) + 1)):
            poses.append([prev[0], prev[1], prev[2] + a])
        seg = np.linalg.norm(wp[:2] - prev[:2])
        for s in np.linspace(0, 1, max(2, int(seg / 0.05) + 1)):
            poses.append([*(prev[:2] + s * (wp[:2] - prev[:2])), hd])
        prev = np.array([wp[0], wp[1], hd])
    for p in poses:
        checker.set_base_pose(*p)
        if checker.in_collision(q)[0]:
            hits = sorted({o for _, o, _ in checker.contacts(q)})
            raise PlanningError(f"the path collides at base pose {np.round(p, 3).tolist()} (with {hits})")


# --- localisation ----------------------------------------------------------------------------------
class AbsoluteFix:
    """Simulated absolute pose fix: ground truth + N(0, sigma) per axis, at ``rate_hz``."""

    def __init__(self, sigma_xy_m: float = 0.005, sigma_yaw_deg: float = 0.2, rate_hz: float = 10.0,
                 rng: np.random.Generator | None = None):
        if not (sigma_xy_m >= 0 and sigma_yaw_deg >= 0 and rate_hz > 0):
            raise InvalidInputError("sigma_xy_m, sigma_yaw_deg >= 0 and rate_hz > 0 expected")
        self.sigma = np.array([sigma_xy_m, sigma_xy_m, np.deg2rad(sigma_yaw_deg)])
        self.period_s = 1.0 / rate_hz
        self.rng = rng or np.random.default_rng(0)

    def measure(self, true_pose: np.ndarray) -> np.ndarray:
        z = np.asarray(true_pose, float) + self.rng.normal(0.0, 1.0, 3) * self.sigma
        z[2] = float(wrap_angle(z[2]))
        return z


class Localiser:
    """EKF on (x, y, yaw): odometry increments predict, absolute fixes correct.
    ``init_sigma``: the initial standard deviations (m, m, rad)."""

    def __init__(self, pose0, odom0, fix_sigma: np.ndarray, init_sigma=(0.05, 0.05, 0.035)):
        self.x = check_finite("pose0", pose0, (3,)).copy()
        self.p = np.diag(np.square(init_sigma))
        self.r = np.diag(np.square(fix_sigma))
        self._odom = check_finite("odom0", odom0, (3,)).copy()

    def predict(self, odom: np.ndarray) -> None:
        odom = np.asarray(odom, float)
        d = odom[:2] - self._odom[:2]
        co, so = np.cos(self._odom[2]), np.sin(self._odom[2])
        fwd, lat = co * d[0] + so * d[1], -so * d[0] + co * d[1]
        dyaw = float(wrap_angle(odom[2] - self._odom[2]))
        self._odom = odom.copy()
        yaw = self.x[2]
        cy, sy = np.cos(yaw), np.sin(yaw)
        self.x += [cy * fwd - sy * lat, sy * fwd + cy * lat, dyaw]
        self.x[2] = float(wrap_angle(self.x[2]))
        f = np.eye(3)
        f[0, 2], f[1, 2] = -sy * fwd - cy * lat, cy * fwd - sy * lat
        dist = np.hypot(fwd, lat)
        q = np.diag([(0.05 * dist) ** 2 + 1e-8, (0.05 * dist) ** 2 + 1e-8,
                     (0.03 * abs(dyaw) + 0.005 * dist) ** 2 + 1e-9])
        self.p = f @ self.p @ f.T + q

    def correct(self, z: np.ndarray) -> None:
        y = np.asarray(z, float) - self.x
        y[2] = float(wrap_angle(y[2]))
        s = self.p + self.r
        k = self.p @ np.linalg.inv(s)
        self.x = self.x + k @ y
        self.x[2] = float(wrap_angle(self.x[2]))
        self.p = (np.eye(3) - k) @ self.p

    @property
    def sigma(self) -> np.ndarray:
        return np.sqrt(np.diag(self.p))


# --- tracking ------------------------------------------------------------------------------------
@dataclass
class NavResult:
    """Outcome of one drive: final ground-truth pose, its errors to the goal, the
    localiser's final estimate, sim time [s], the path and robot-environment contacts."""

    goal: np.ndarray
    final_pose: np.ndarray
    estimate: np.ndarray
    translation_error_m: float
    yaw_error_deg: float
    sim_seconds: float
    path: Path
    contacts: list = field(default_factory=list)
    corrections: int = 0


class Navigator:
    """Drives a :class:`~twin.twin.Twin` base along a planned path to a goal pose."""

    def __init__(self, twin, fix: AbsoluteFix | None = None, margin_m: float = 0.05,
                 v_max: float = 1.0, v_approach: float = 0.25, tol_m: float = 0.003,
                 tol_deg: float = 0.15, settle_s: float = 2.0, max_corrections: int = 6):
        self.twin = twin
        seed = twin.scenario.seed
        self.fix = fix or AbsoluteFix(rng=np.random.default_rng(0 if seed is None else seed + 104729))
        self.margin_m, self.v_max, self.v_approach = margin_m, min(v_max, c.BASE_MAX_SPEED_M_S), v_approach
        self.tol_m, self.tol_rad = tol_m, np.deg2rad(tol_deg)
        self.settle_s, self.max_corrections = settle_s, max_corrections
        self.contacts: list = []
        self._standing: list | None = None
        self._env = set(twin.ids.env_geoms.tolist())
        self._robot = set(twin.ids.robot_geoms.tolist())

    # the twin, stepped under control at CONTROL_DT_S --------------------------------------
    def _tick(self, v: float, w: float) -> None:
        tw = self.twin
        tw.command_twist(float(np.clip(v, -c.BASE_MAX_SPEED_M_S, c.BASE_MAX_SPEED_M_S)),
                         float(np.clip(w, -c.BASE_MAX_YAW_RATE_RAD_S, c.BASE_MAX_YAW_RATE_RAD_S)))
        tw.step(_STEPS)
        self.loc.predict(tw.odometry())
        if tw.time + 1e-9 >= self._next_fix:
            z = self.fix.measure(tw.base_pose())
            self.loc.correct(z)
            if self._standing is not None:
                self._standing.append(z)
            self._next_fix += self.fix.period_s
        d, m = tw.data, tw.model
        for k in range(d.ncon):
            g1, g2 = int(d.contact.geom1[k]), int(d.contact.geom2[k])
            robot_env = (g1 in self._robot and g2 in self._env) or (g2 in self._robot and g1 in self._env)
            if robot_env and d.contact.dist[k] < 0:
                self.contacts.append((round(tw.time, 3), m.geom(g1).name, m.geom(g2).name))

    def _turn_to(self, yaw: float, timeout_s: float = 15.0) -> None:
        a = c.BASE_MAX_YAW_ACCEL_RAD_S2 * 0.8
        t_end = self.twin.time + timeout_s
        while self.twin.time < t_end:
            e = float(wrap_angle(yaw - self.loc.x[2]))
            if abs(e) < self.tol_rad * 0.5:
                break
            w = np.sign(e) * min(c.BASE_MAX_YAW_RATE_RAD_S * 0.9, np.sqrt(2 * a * abs(e)), 4.0 * abs(e) + 0.01)
            self._tick(0.0, w)
        self._stop()

    def _drive_line(self, a: np.ndarray, b: np.ndarray, v_max: float, reverse: bool = False,
                    timeout_s: float = 60.0) -> None:
        """Track the line a -> b (forward, or backward with ``reverse``), stop at b."""
        acc = c.BASE_MAX_ACCEL_M_S2 * 0.8
        u = (b - a) / max(np.linalg.norm(b - a), 1e-9)
        line_yaw = np.arctan2(u[1], u[0]) + (np.pi if reverse else 0.0)
        t_end = self.twin.time + timeout_s
        while self.twin.time < t_end:
            p = self.loc.x
            rem = float((b - p[:2]) @ u)
            if rem < 0.0005:
                break
            e_y = float(u[0] * (p[1] - a[1]) - u[1] * (p[0] - a[0]))  # left of the line > 0
            e_psi = float(wrap_angle(line_yaw - p[2]))
            v = min(v_max, np.sqrt(2 * acc * rem), 2.0 * rem + 0.01)
            # e_y' = -v e_psi and e_psi' = -omega in both directions of travel
            w = 3.0 * e_psi - 20.0 * v * e_y
            self._tick(-v if reverse else v, w)
        self._stop()

    def _stop(self, wait_s: float = 0.2) -> None:
        for _ in range(int(wait_s / CONTROL_DT_S)):
            self._tick(0.0, 0.0)

    def _settle(self) -> None:
        """Stand still for ``settle_s`` and take the mean of the fixes meanwhile as the pose
        (the odometry adds nothing while standing; this also undoes a filter that the
        slip has made overconfident)."""
        self._stop()
        self._standing = []
        for _ in range(int(self.settle_s / CONTROL_DT_S)):
            self._tick(0.0, 0.0)
        zs, self._standing = np.array(self._standing), None
        if len(zs):
            yaw = np.arctan2(np.sin(zs[:, 2]).mean(), np.cos(zs[:, 2]).mean())
            self.loc.x = np.array([zs[:, 0].mean(), zs[:, 1].mean(), yaw])
            self.loc.p = self.loc.r / len(zs)

    # the whole drive ------------------------------------------------------------------------
    def drive_to(self, goal, compartment_w, q_arm=None, plant=None) -> NavResult:
        """Plan and drive to ``goal`` (x, y, yaw in W), avoiding the compartment at
        ``compartment_w`` (x, y, yaw) and its dam stand; end aligned and holding still. With
        ``plant`` (a :class:`twin.plant_model.PlantModel`) the path is checked against the
        compartment at ``compartment_w`` with the plant model's geometry (a checker of its
        own), not the twin's."""
        tw = self.twin
        goal = check_finite("goal", goal, (3,))
        check_on_floor("goal", goal, compartment_w)
        q_arm = tw.state().q if q_arm is None else q_arm
        from manway.twin.assets_gen import job_stands_c

        floor = FloorMap.from_compartment(compartment_w, job_stands_c(tw.site))
        fp = Footprint.with_arm(tw.checker, q_arm)
        check_goal(goal, floor, fp, self.margin_m)  # refuse before anything moves
        t0 = tw.time
        self.contacts = []
        # localise first (the twin's ground truth only feeds the fix sensor), then plan
        self.loc = Localiser(self.fix.measure(tw.base_pose()), tw.odometry(), self.fix.sigma)
        self._next_fix = tw.time + self.fix.period_s
        self._settle()
        if plant is None:
            ck = tw.checker
            ck.sync(tw.model, tw.data)
        else:
            from manway.twin.collision import CollisionChecker

            ck = CollisionChecker(tw.model, tw.checker.margin_m)
            ck.sync(tw.model, tw.data, compartment_w)
            ck.apply_plant(plant)
        try:
            path = plan_path(self.loc.x, goal, floor, fp, self.margin_m, checker=ck, q_arm=q_arm,
                             cancelled=getattr(tw, "cancelled", None))
        finally:
            tw.checker.sync(tw.model, tw.data)
        wps = path.waypoints
        prev = self.loc.x[:2].copy()
        for k in range(1, len(wps)):
            target = wps[k, :2]
            seg_yaw = np.arctan2(*(target - self.loc.x[:2])[::-1])
            self._turn_to(seg_yaw)
            v = self.v_approach if k > path.approach_from else self.v_max
            self._drive_line(prev if k > path.approach_from else self.loc.x[:2].copy(), target, v)
            prev = target
        corrections = self._align(goal, wps[path.approach_from, :2])
        tw.command_twist(0.0, 0.0)
        final = tw.base_pose()
        err = planar_error(final, goal)
        return NavResult(goal=goal, final_pose=final, estimate=self.loc.x.copy(),
                         translation_error_m=err.translation_m, yaw_error_deg=err.yaw_deg,
                         sim_seconds=tw.time - t0, path=path, contacts=list(self.contacts),
                         corrections=corrections)

    def _align(self, goal: np.ndarray, pre: np.ndarray) -> int:
        """Final alignment at the goal: settle, measure, correct; returns corrections made."""
        u = np.array([np.cos(goal[2]), np.sin(goal[2])])
        n = 0
        for n in range(self.max_corrections + 1):
            self._settle()
            p = self.loc.x
            d = p[:2] - goal[:2]
            e_long, e_lat = float(d @ u), float(u[0] * d[1] - u[1] * d[0])
            e_yaw = float(wrap_angle(goal[2] - p[2]))
            if abs(e_long) <= self.tol_m and abs(e_lat) <= self.tol_m and abs(e_yaw) <= self.tol_rad:
                return n
            if n == self.max_corrections:
                break
            if abs(e_lat) > self.tol_m:
                # back off to a point on the approach line, turn onto it, re-approach
                back = goal[:2] - u * max(0.15, min(0.4, 40 * abs(e_lat)))
                away = p[:2] - back
                self._turn_to(float(np.arctan2(away[1], away[0])))
                self._drive_line(self.loc.x[:2].copy(), back, 0.15, reverse=True)
                self._turn_to(goal[2])
                self._drive_line(back, goal[:2], 0.12)
            elif abs(e_long) > self.tol_m:
                self._turn_to(goal[2])
                if e_long < 0:
                    self._drive_line(goal[:2] - u, goal[:2], 0.05)
                else:
                    self._drive_line(goal[:2] + u, goal[:2], 0.05, reverse=True)
            self._turn_to(goal[2])
        return n
