"""The man-way passage task: fixed base pose, start pose, target region, goal configurations.

Everything the learning environment, the OMPL baselines and the benchmark share about the
task lives here, in the compartment frame C of ``twin/constants.py`` (metres, wxyz).

- **Base pose** :data:`BASE_POSE_C`: the IRM's robust b_opt for the nominal attach pose
  (:func:`planning.irm.irm_search` on its default grid with the console's 10 mm margin,
  paper Algorithm 1 lines 1-5): the AMR centre at C (-0.938 m, 0.002 m, yaw 5.5 deg), the
  pose PLAN_BASE and NAVIGATE put the base at, so the policy trained here (Algorithm 1
  lines 6-22, after b_opt is applied) runs where the task stands. A literal, so that
  importing this module stays cheap; ``tests/planning/test_passage.py`` keeps it equal to
  the search's b_opt within one grid cell and one yaw step. (Before the IRM existed the
  base stood at C (-0.90, 0, 0), from a 1-D search along x.)
- **Start**: the twin's ``home`` keyframe (the arm folded up, outside the compartment).
- **Target region**: the attach pose of the MJCF site ``target`` moved by ``u, v`` in
  [-40, 40] mm along the seat plane's two axes and backed off by ``w`` in [0, 40] mm
  along the tool axis (out of the seat); the TCP orientation stays the site's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from manway.twin import constants as c
from manway.twin.collision import CollisionChecker
from manway.twin.errors import InvalidInputError, PlanningError, check_finite
from manway.twin.model import keyframe_arm_q, load_model
from manway.twin.transforms import make_transform, mat_to_quat, planar

BASE_POSE_C = (-0.938, 0.002, 0.0959931088596881)  # AMR centre x [m], y [m], yaw [rad] (5.5 deg) in C: IRM b_opt
HOME_Q = keyframe_arm_q("home")  # the MJCF's 'home' keyframe [rad], joint_1..joint_6
# The attach site in C (from the generated compartment: seat face + 35 mm along its normal).
_SEAT_TILT = np.deg2rad(c.SEAT_TILT_DEG)
SEAT_NORMAL_C = np.array([-np.sin(_SEAT_TILT), 0.0, np.cos(_SEAT_TILT)])  # out of the seat face
TARGET_SITE_C = c.SEAT_FACE_CENTER_C + SEAT_NORMAL_C * (c.SEAT_STANDOFF_M + c.DAM_SIZE_M[2] + 0.0)
TARGET_QUAT_C = np.array([0.0, 0.96592583, 0.0, 0.25881905])  # tool z into the seat
REGION_UV_M = 0.040  # half-width along the seat plane's axes
REGION_W_M = (0.0, 0.040)  # back-off along the tool axis, out of the seat
# A seed for the goal IK: the elbow-up solution through the man-way at the nominal target.
GOAL_SEED_Q = np.array([-0.032, 0.966, 1.078, 3.083, -0.576, 0.105])
# The same seed with the wrist turned over (joint 4 and 6 a half turn, joint 5 mirrored): the
# branch that reaches a seat beside the testbed's (testbed_two's seat 1, 0.29 m across) with the
# forearm clear of the man-way's rim, where GOAL_SEED_Q's branch puts link 4 into it
GOAL_SEED_WRIST_FLIPPED_Q = GOAL_SEED_Q + np.array([0.0, 0.0, 0.0, -np.pi, 2 * 0.576, np.pi])
SUCCESS_RADIUS_M = 0.010
SUCCESS_ANGLE_DEG = 3.0  # the seat lock's orientation tolerance (twin), demanded of the policy alone
# The paper evaluates its policy on five fixed target points (Fig. 10, not given
# numerically): here the attach site and four points 30 mm off it along the seat axes,
# (u, v, w) [m] in the region's frame (:func:`region_axes`); the "paper5" ablation trains
# and tests on these alone.
FIXED_TARGETS_UVW = np.array([[0.0, 0.0, 0.0], [0.03, 0.03, 0.01], [-0.03, 0.03, 0.03],
                              [0.03, -0.03, 0.02], [-0.03, -0.03, 0.0]])
_DH_ALPHA, _DH_A, _DH_D, _DH_OFFSET = (c.DH_TABLE[:, k] for k in range(4))
_CA, _SA = np.cos(_DH_ALPHA), np.sin(_DH_ALPHA)


NOMINAL_GRASP_M = np.array([0.0, 0.0, c.DAM_SIZE_M[2] / 2])  # the dam's centre in the tool frame, as designed
DAM_ATTACH_C = TARGET_SITE_C - SEAT_NORMAL_C * (c.DAM_SIZE_M[2] / 2)  # the dam's centre at its attach pose


def grasp_target_c(grasp_m=NOMINAL_GRASP_M, geometry=None) -> np.ndarray:
    """(3,) the TCP target [m] in C that puts a dam held at ``grasp_m`` (its centre in the
    tool frame [m], e.g. as PICK measured it) at its attach pose, the tool at the attach
    orientation: the attach site for the nominal grasp (``geometry``: a
    :class:`PassageGeometry`'s seat; None: the testbed's, :data:`TARGET_SITE_C`)."""
    from manway.twin.transforms import quat_to_mat

    g = check_finite("grasp_m", grasp_m, (3,))
    site_c, quat = (TARGET_SITE_C, TARGET_QUAT_C) if geometry is None else (geometry.target_site_c,
                                                                             geometry.target_quat_c)
    return site_c + quat_to_mat(quat) @ (NOMINAL_GRASP_M - g)


def dam_error(tcp_c: np.ndarray, tool_rot_c: np.ndarray, grasp_m=NOMINAL_GRASP_M, geometry=None
              ) -> tuple[float, float]:
    """The held dam's error to its attach pose: position [m] of its centre (the TCP at
    ``tcp_c`` (3,) [m] in C, the tool's rotation ``tool_rot_c`` (3, 3), the dam at
    ``grasp_m`` in the tool frame) and the tool's angle to the attach orientation [deg]
    (``geometry``: a :class:`PassageGeometry`'s seat; None: the testbed's)."""
    tcp = check_finite("tcp_c", tcp_c, (3,))
    rot = check_finite("tool_rot_c", tool_rot_c, (3, 3))
    g = check_finite("grasp_m", grasp_m, (3,))
    from manway.twin.transforms import quat_to_mat

    if geometry is None:
        quat, attach = TARGET_QUAT_C, DAM_ATTACH_C
    else:
        quat = geometry.target_quat_c
        attach = geometry.target_site_c - geometry.seat_normal_c * (c.DAM_SIZE_M[2] / 2)
    r_t = quat_to_mat(quat)
    cos = (np.trace(r_t.T @ rot) - 1.0) / 2.0
    return (float(np.linalg.norm(tcp + rot @ g - attach)),
            float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))))


def region_axes() -> np.ndarray:
    """(3, 3) rows: the seat plane's two axes and the back-off direction, in C."""
    e1 = np.array([np.cos(_SEAT_TILT), 0.0, np.sin(_SEAT_TILT)])
    e2 = np.array([0.0, 1.0, 0.0])
    return np.stack([e1, e2, SEAT_NORMAL_C])


def sample_targets(rng: np.random.Generator, n: int) -> np.ndarray:
    """``(n, 3)`` target positions [m] in C, uniform in the documented region."""
    uvw = np.column_stack([rng.uniform(-REGION_UV_M, REGION_UV_M, n),
                           rng.uniform(-REGION_UV_M, REGION_UV_M, n),
                           rng.uniform(*REGION_W_M, n)])
    return TARGET_SITE_C + uvw @ region_axes()


def fixed_targets() -> np.ndarray:
    """``(5, 3)`` the five fixed targets [m] in C (:data:`FIXED_TARGETS_UVW`)."""
    return TARGET_SITE_C + FIXED_TARGETS_UVW @ region_axes()


@dataclass(frozen=True, eq=False)
class PassageGeometry:
    """What the passage task knows of its man-way and seat, in C [m] (wxyz): the testbed's
    (:meth:`testbed`, the module constants above, exactly) or a site's man-way
    (:meth:`from_site`, issue #25). The environment, the expert, DAgger and the policy
    planner read these, never the constants, so one code trains for either."""

    target_site_c: np.ndarray  # (3,) the TCP at attach (the MJCF site ``target``)
    target_quat_c: np.ndarray  # (4,) wxyz, the tool's attach orientation
    axes_c: np.ndarray  # (3, 3) rows: the seat plane's two axes and its normal (out of the seat)
    waypoint_c: np.ndarray  # (3,) the man-way's centre on the wall's mid plane
    opening_radius_m: float
    wall_thickness_m: float
    base_pose_c: tuple[float, float, float] = BASE_POSE_C  # where the policy is trained to stand
    model_path: str | None = None  # the scene MJCF (None: the committed testbed scene)
    record: dict | None = None  # what the geometry came from (site name, sha256, man-way); None: testbed

    @property
    def seat_normal_c(self) -> np.ndarray:
        return self.axes_c[2]

    def seat_face_c(self) -> np.ndarray:
        """(4, 4) the seat's face in C: its centre (the attach site backed along the normal
        by the standoff and the dam's thickness), its axes the region's."""
        t = np.eye(4)
        t[:3, :3] = self.axes_c.T
        t[:3, 3] = self.target_site_c - self.seat_normal_c * (c.SEAT_STANDOFF_M + c.DAM_SIZE_M[2])
        return t

    @property
    def plane_x_m(self) -> float:
        return float(self.waypoint_c[0])

    @property
    def is_testbed(self) -> bool:
        return self.record is None

    @classmethod
    def testbed(cls) -> PassageGeometry:
        return _TESTBED

    @classmethod
    def from_site(cls, site, manway_id: str | None = None, base_pose_c=BASE_POSE_C,
                  workdir=None) -> PassageGeometry:
        """The job at ``site``'s man-way ``manway_id`` (None: the job's; its seat the job's
        there, else seat 0), the base at ``base_pose_c`` in C; the scene MJCF written into
        ``workdir`` (:func:`twin.plant.site_scene_path`)."""
        from manway.twin.plant import site_scene_path
        from manway.twin.site import attach_target, seat_transform

        m = site.manway(manway_id)
        k = site.job.seat if m.id == site.job.manway else 0
        seat = m.nozzle.seats[k]
        shift = np.array([0.0, m.center_m[0], 0.0])
        t_att = attach_target(seat, site.segments.size_m[2])
        rot = seat_transform(seat)[:3, :3]
        b = tuple(float(v) for v in check_finite("base_pose_c", base_pose_c, (3,)))
        return cls(t_att[:3, 3] - shift, mat_to_quat(t_att[:3, :3]), rot.T.copy(),
                   np.array([m.wall_thickness_m / 2, 0.0, m.center_m[1]]), m.diameter_m / 2, m.wall_thickness_m,
                   b, str(site_scene_path(site, m.id, workdir=workdir)),
                   {"site": site.name, "sha256": site.sha256, "manway": m.id, "seat": k})

    def summary(self) -> dict:
        """JSON-able: the numbers a policy record keeps (and :func:`check_geometry` compares)."""
        return {"target_site_c": np.round(self.target_site_c, 6).tolist(),
                "target_quat_c": np.round(self.target_quat_c, 6).tolist(),
                "waypoint_c": np.round(self.waypoint_c, 6).tolist(), "opening_radius_m": self.opening_radius_m,
                "wall_thickness_m": self.wall_thickness_m, "base_pose_c": list(self.base_pose_c),
                "source": self.record or {"site": "testbed"}}

    def sample_targets(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``(n, 3)`` target positions [m] in C, uniform in the region about this seat."""
        uvw = np.column_stack([rng.uniform(-REGION_UV_M, REGION_UV_M, n),
                               rng.uniform(-REGION_UV_M, REGION_UV_M, n),
                               rng.uniform(*REGION_W_M, n)])
        return self.target_site_c + uvw @ self.axes_c

    def fixed_targets(self) -> np.ndarray:
        return self.target_site_c + FIXED_TARGETS_UVW @ self.axes_c


_TESTBED = PassageGeometry(TARGET_SITE_C, TARGET_QUAT_C, region_axes(), np.asarray(c.MANWAY_CENTER_C, float),
                           c.MANWAY_DIAMETER_M / 2, c.WALL_THICKNESS_M)


@dataclass(frozen=True)
class PassageScene:
    """Transforms of the task: compartment C in the world, arm base in C, and the man-way
    and seat it is about (:class:`PassageGeometry`, the testbed's by default)."""

    world_from_c: np.ndarray  # (4, 4)
    c_from_arm: np.ndarray  # (4, 4)
    base_pose_c: tuple[float, float, float] = BASE_POSE_C
    geometry: PassageGeometry = _TESTBED

    @classmethod
    def nominal(cls, base_pose_c=None, geometry: PassageGeometry | None = None) -> PassageScene:
        """The compartment at its nominal world pose, the base at ``base_pose_c`` in C
        (None: the geometry's, :data:`BASE_POSE_C` for the testbed)."""
        return cls.at(planar(*c.COMPARTMENT_NOMINAL_W), base_pose_c, geometry)

    @classmethod
    def at(cls, world_from_c: np.ndarray, base_pose_c=None, geometry: PassageGeometry | None = None
           ) -> PassageScene:
        """The compartment at ``world_from_c`` (4, 4), the base at ``base_pose_c`` in C.
        Everything the policy sees is in C, so it serves any compartment pose."""
        g = _TESTBED if geometry is None else geometry
        w_c = check_finite("world_from_c", world_from_c, (4, 4))
        bp = g.base_pose_c if base_pose_c is None else base_pose_c
        b = tuple(float(v) for v in check_finite("base_pose_c", bp, (3,)))
        c_arm = planar(*b) @ make_transform(np.array(c.ARM_MOUNT_M), np.array([1.0, 0, 0, 0]))
        return cls(w_c, c_arm, b, g)

    def sample_targets(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return self.geometry.sample_targets(rng, n)

    def base_pose_world(self) -> tuple[float, float, float]:
        """The AMR's planar pose in the world (x [m], y [m], yaw [rad])."""
        t = self.world_from_c @ planar(*self.base_pose_c)
        return float(t[0, 3]), float(t[1, 3]), float(np.arctan2(t[1, 0], t[0, 0]))

    def checker(self, margin_m: float = 0.01, holding: bool = True, seat_margin_m: float = 0.0) -> CollisionChecker:
        """The twin's collision checker with the base at its pose and the dam held
        (``seat_margin_m``: the held dam's margin against the seat plate it is placed on)."""
        g = self.geometry
        ck = CollisionChecker(load_model() if g.model_path is None else load_model(g.model_path), margin_m,
                              seat_margin_m)
        b = ck.ids.compartment_body
        ck.model.body_pos[b] = self.world_from_c[:3, 3]
        ck.model.body_quat[b] = mat_to_quat(self.world_from_c[:3, :3])
        ck.set_base_pose(*self.base_pose_world())
        ck.set_holding(holding)
        return ck

    def points_c(self, q: np.ndarray) -> np.ndarray:
        """``(N, 3, 3)``: elbow (frame 3), wrist centre (frame 5) and TCP positions [m] in C.

        The DH chain of :func:`twin.kinematics.link_transforms`, with all six joint
        transforms built in one vectorised pass (the policy rollout calls this per frame)."""
        return self.points_and_tool_c(q)[0]

    def points_and_tool_c(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`points_c` and the tool's rotation ``(N, 3, 3)`` in C, from one pass."""
        q = np.asarray(q, float).reshape(-1, 6)
        th = q + _DH_OFFSET
        ct, st = np.cos(th), np.sin(th)
        m = np.empty((len(q), 6, 4, 4))
        m[..., 0, 0], m[..., 0, 1], m[..., 0, 2], m[..., 0, 3] = ct, -st, 0.0, _DH_A
        m[..., 1, 0], m[..., 1, 1], m[..., 1, 2], m[..., 1, 3] = st * _CA, ct * _CA, -_SA, -_SA * _DH_D
        m[..., 2, 0], m[..., 2, 1], m[..., 2, 2], m[..., 2, 3] = st * _SA, ct * _SA, _CA, _CA * _DH_D
        m[..., 3, :] = (0.0, 0.0, 0.0, 1.0)
        t = self.c_from_arm @ m[:, 0]
        out = np.empty((len(q), 3, 3))
        for i in range(1, 6):
            t = t @ m[:, i]
            if i == 2:
                out[:, 0] = t[:, :3, 3]
            elif i == 4:
                out[:, 1] = t[:, :3, 3]
        out[:, 2] = t[:, :3, 3] + t[:, :3, 2] * c.TCP_OFFSET_M
        return out, t[:, :3, :3]

    def tcp_c(self, q: np.ndarray) -> np.ndarray:
        """``(N, 3)`` TCP positions [m] in C."""
        return self.points_c(q)[:, 2]

    def target_pose_arm(self, p_target_c: np.ndarray) -> np.ndarray:
        """4 x 4 TCP pose in the arm base frame for a target position [m] in C."""
        p = check_finite("p_target_c", p_target_c, (3,))
        return np.linalg.inv(self.c_from_arm) @ make_transform(p, self.geometry.target_quat_c)


def goal_configuration(scene: PassageScene, checker: CollisionChecker, p_target_c: np.ndarray,
                       seeds: np.ndarray | None = None) -> np.ndarray:
    """A collision-free joint configuration [rad] (6,) with the TCP at the target pose (IK
    of the attach pose at ``p_target_c`` [m] in C); raises PlanningError if none is found.

    ``seeds`` (K, 6): the numeric IK's starts, the first collision-free answer taken; default
    :data:`GOAL_SEED_Q`, then :data:`GOAL_SEED_WRIST_FLIPPED_Q`. The testbed's seat is reached
    from the first (its answer unchanged); a seat turned off the opening's axis may be reached
    only with the wrist turned over (``two_42cm_thin``'s cold seat, 0.14 m off its man-way's
    axis and turned 10 deg: from the committed base pose GOAL_SEED_Q's branch puts link 4 into
    the rim and the wall's left part, the flipped branch is clear, as the IRM's search found it:
    branches 0 and 3 free there)."""
    from manway.planning.ik_numeric import solve_ik_numeric

    target = scene.target_pose_arm(p_target_c)
    seeds = np.atleast_2d(np.vstack([GOAL_SEED_Q, GOAL_SEED_WRIST_FLIPPED_Q]) if seeds is None else seeds)
    if seeds.shape[1] != 6:
        raise InvalidInputError(f"seeds must have shape (K, 6), got {seeds.shape}")
    for s in seeds:
        q = solve_ik_numeric(target, s)
        if q is not None and not checker.in_collision(q)[0]:
            return q
    raise PlanningError(f"no collision-free IK solution for the target {np.round(p_target_c, 4).tolist()} m")
