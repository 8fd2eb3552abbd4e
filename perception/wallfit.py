"""The man-way wall as built, from depth: its plane, the man-way's centre and radius, the
wall's width and height, and how much of it the camera saw.

The nominal model is the design; a mock-up or a plant is built within tolerances of it
(a wall 5 % wider, a man-way 0.40 or 0.50 m across, its centre higher). Registering the
design to such a wall locks onto whichever feature fits best (the issue measured 39-46 mm
off for a 5 % scale error). Instead, given a pose whose wall plane is roughly right (ICP):

1. :func:`fit_wall_plane`: a robust fit of the vertical plane through the depth points near
   it (offset along the wall's normal and yaw; the floor prior holds the rest), in units of
   the expected stereo noise.
2. :func:`align_envelope`: the along-wall position, coarse and over +-1 m (DOPE can be a
   metre off on an unseen texture): every variant within tolerance has wall where the
   *envelope* has (the front face within +-0.845 m, 0.08-1.79 m high, outside every
   variant's opening), so the envelope slid along the wall contradicts the depth least over
   a plateau whose centre is the position.
3. :func:`fit_as_built`: a parametric model of the front wall (width, height, the man-way's
   centre and radius, the man-way's inner face and the side walls' outer faces, which a
   view at an angle sees behind the edges) scored against the depth image: each visible
   model point *agrees* (within 3 sigma of the measured noise, at least 1 cm), is
   *occluded* (something more than 0.12 m in front of it: an occluder, the dam stand;
   counted neither way) or *contradicts* (the depth sees through it, past it, misses, or
   sits just in front: the real surface is elsewhere); a pixel without depth within 3 px
   of one with depth is the sensor's band beside a depth edge and counts neither way (as a
   contradiction it pushed the fitted man-way ~5 mm wide, and off-centre where only one of
   its sides is seen), and so does a pixel on a depth step (an occluder's silhouette, whose
   depth lies between the occluder's and the wall's: as contradictions such a line along a
   cabinet's edge pulled a held-out pose 11 mm along the wall). The model also says where
   the wall is *not*: *opening probes*, rings on the front plane 12-36 mm inside the
   man-way's edge through which the camera would see the whole 0.10 m tunnel, *agree* where
   the depth sees past the wall's plane and *contradict* where it finds a surface on it (the
   wall goes on where the model has its opening). Without them a model whose opening is
   too large is blind to the wall inside it: the design's 0.45 m man-way over a 0.40 m one
   was accepted 10.9 mm off along the wall, 98.9 % agreeing. Coordinate search on
   ``agree - 2 contradict``, then the centre of the plateau of the along-wall position.

On a site of two man-ways (:class:`WallLayout`, the site's drawing about the asked one) the
envelope and the model are the site's wall: to its ends, with the other opening in it,
the half width not fitted. The testbed's model there (as much wall each side, ~0.8 m
fitted from the near end) put wall over the other opening and a wall's end where the wall
goes on: two_16in_mirror scored 1 correct, 8 refused and 1 wrong (13.7-15.2 mm along the
wall) of 10 sessions; with the site's wall 10 of 10 correct (issue #25).

C's origin lies under the man-way's centre (its definition), so the fitted man-way centre
is the pose along the wall, whatever the as-built width.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, computed_field

from manway.twin import constants as c
from manway.twin.camera import Intrinsics, stereo_sigma_m
from manway.twin.errors import InvalidInputError, check_finite
from manway.twin.records import Record, rounded, rounded_or_none
from manway.twin.transforms import planar

TAU_MIN_M = 0.01  # depth agreement: 3 sigma of the measured noise, at least this
OCCLUDER_GAP_M = 0.12  # something this much in front of a model point is an occluder
EDGE_BAND_PX = 3  # a pixel without depth this near one with depth counts neither way
STEP_REL = 0.06  # a depth step of this share across 4 px: a silhouette, counts neither way
WALL_Y_SPAN_M = 1.7  # the plane fit uses points within this of the man-way along the wall
# the as-built envelope (see the module doc)
ENVELOPE_HALF_WIDTH_M = 0.845
ENVELOPE_Z_M = (0.08, 1.79)
ENVELOPE_HOLE_Z_M = (1.0925, 1.2075)
ENVELOPE_HOLE_R_M = 0.26
FRONT_MARGIN_M = c.FRONT_WALL_HALF_WIDTH_M - ENVELOPE_HALF_WIDTH_M  # the envelope inside a wall's end
# the parameters the as-built fit may return, and its coordinate steps [m]
BOUNDS = {"y": (-0.05, 0.05), "zc": (1.0, 1.32), "r": (0.17, 0.28), "w": (0.78, 1.02), "h": (1.7, 2.1)}
STEPS = {"y": 0.004, "zc": 0.006, "r": 0.004, "w": 0.01, "h": 0.015}
RING_DEPTH_M = 0.10  # the man-way's inner face modelled this deep (the wall is 0.10 m thick)
SPACING_M = 0.02
MIN_INCIDENCE_COS = 0.35  # model faces seen more obliquely than ~70 deg are left out
PROBE_INSETS_M = (0.012, 0.024, 0.036)  # the opening probes' rings, this far inside its edge
R_PROFILE_M = np.arange(-0.006, 0.0061, 0.002)  # the radii about the fit's that the plateau profiles
REFINE_SPAN_M = 0.010  # the opening's radius and height refined over this about the fit's, in millimetres
# the man-way as built by the twin (and by the plant model's collision boxes,
# twin.assets_gen.front_wall_boxes) is MANWAY_RING_SEGMENTS flat segments tangent to its circle:
# the circle that fits such an opening best has its mean radius, this many times its inradius
# (the diameter's meaning): (1/a) ln(sec a + tan a) for a = pi / n, 1.0029 for 24 (+1.0 mm
# on a 0.36 m man-way, +1.4 mm on 0.50 m)
_A = np.pi / c.MANWAY_RING_SEGMENTS
RING_MEAN_RADIUS = float(np.log(1 / np.cos(_A) + np.tan(_A)) / _A)
# one frame's diameter sigma (diameter_sigma): the depth noise at the range times this factor,
# over the rim pixels in view relative to N_REF, and the refinement grid's share (the factor's
# fit: tools/calibrate_diameter_sigma.py)
SIGMA_D_DEPTH, SIGMA_D_N_REF = 0.25, 200.0
SIGMA_D_GRID_M = 0.002 / np.sqrt(12)
# one frame's centre-height sigma (centre_z_sigma): a circle through N rim points with radial
# noise e has var(r) = e^2/N and var(centre along any axis) = 2 e^2/N, so the height's edge term
# is sqrt(2) times the radius's (1/sqrt(2) of the diameter's); the refinement's 1 mm grid over zc
# (checked on held-out views: tools/calibrate_diameter_sigma.py reports |z error| <= 2 sigma)
SIGMA_Z_EDGE = 1.0 / np.sqrt(2.0)
SIGMA_Z_GRID_M = 0.001 / np.sqrt(12)
MAX_AS_BUILT_BEARING_DEG = 15.0  # an as-built man-way's centre is pinned only from this near its axis
MAX_BEARING_DEG = 25.0  # and the design's position along the wall from this near


@dataclass(frozen=True)
class WallLayout:
    """The front wall about the job's man-way as a site has it, in C [m] (that man-way's
    centre at y = 0): where the wall ends along y, ``ends_y_m`` (left, right), and the other
    man-ways' openings ``others``, each ``(y, z, radius)``. A fit given none models the
    testbed's wall: one opening, as much wall each side (its half width fitted). On a site
    with two man-ways the wall runs past the other opening on one side and ends a short way
    past the job's on the other; a symmetric wall there contradicts the depth where it puts
    wall over the other opening and a wall's end where the wall goes on (issue #25)."""

    ends_y_m: tuple[float, float]
    others: tuple[tuple[float, float, float], ...] = ()

    def __post_init__(self):
        lo, hi = (float(v) for v in self.ends_y_m)
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < -0.2 and hi > 0.2):
            raise InvalidInputError(f"WallLayout.ends_y_m must be finite (left, right) ends [m] either side of the "
                                    f"man-way (left < -0.2 < 0.2 < right), got {self.ends_y_m}")
        for o in self.others:
            if len(o) != 3 or not np.all(np.isfinite(o)) or o[2] <= 0:
                raise InvalidInputError(f"WallLayout.others: each opening is (y, z, radius) [m], finite with a "
                                        f"positive radius, got {o}")

    @classmethod
    def of_site(cls, site, manway_id: str | None = None) -> WallLayout:
        """The layout of ``site`` (:class:`twin.site.Site`) about its man-way ``manway_id``
        (None: the job's): the wall's ends and the other man-ways (twin.assets_gen.site_layout)."""
        from manway.twin.assets_gen import site_layout

        lay = site_layout(site, manway_id)
        return cls((float(lay.wall_y[0]), float(lay.wall_y[1])),
                   tuple((float(h.y), float(h.z), float(h.diameter) / 2) for h in lay.holes[1:]))

    def off_openings(self, gy: np.ndarray, gz: np.ndarray, y0: float = 0.0, margin_m: float = 0.0) -> np.ndarray:
        """Which front-plane points (C y ``gy``, z ``gz``) lie outside every other opening
        (grown by ``margin_m``), the job's man-way centred ``y0`` along the wall."""
        keep = np.ones(np.shape(gy), bool)
        for oy, oz, orad in self.others:
            keep &= np.hypot(gy - (y0 + oy), gz - oz) > orad + margin_m
        return keep


def _front_span(p: dict, layout: WallLayout | None) -> tuple[float, float]:
    """The front face's extent along C's y [m] for the parameters ``p``: the fitted half
    width about the man-way, or the layout's ends (moving with the man-way's centre)."""
    if layout is None:
        return p["y"] - p["w"], p["y"] + p["w"]
    return p["y"] + layout.ends_y_m[0], p["y"] + layout.ends_y_m[1]


def fit_wall_plane(points_w: np.ndarray, t_w_c: np.ndarray, cam_w: np.ndarray, fx: float,
                   noise: float = 1.0, iters: int = 6, exclude=None) -> tuple[np.ndarray, int]:
    """Refine the wall plane of the pose ``t_w_c`` (4 x 4) from depth points ``(N, 3)``
    [m] (world) seen from the camera at ``cam_w`` (3,): the vertical plane (offset along C's
    x and yaw) through the points within 3 sigma (at least 1 cm) + 2 cm of it (C y within
    +-1.7 m, heights 0.1-2.0 m), Tukey-weighted by the stereo noise (``noise`` times the
    model's, depth camera focal length ``fx`` [px]). ``exclude``: ``(y, z, r)`` [m], a disc
    of the wall left out (the man-way's rim, 3 mm proud of the wall). Returns the refined
    pose (the along-wall position unchanged) and the number of points used."""
    points_w = check_finite("points_w", points_w)
    rng_m = np.linalg.norm(points_w - np.asarray(cam_w, float), axis=1)
    sig = np.maximum(noise * stereo_sigma_m(rng_m, fx), 0.002)
    t = t_w_c.copy()
    used = 0
    for _ in range(iters):
        local = (points_w - t[:3, 3]) @ t[:3, :3]
        sel = (np.abs(local[:, 1]) < WALL_Y_SPAN_M) & (local[:, 2] > 0.1) & (local[:, 2] < 2.0)
        if exclude is not None:
            sel &= np.hypot(local[:, 1] - exclude[0], local[:, 2] - exclude[1]) > exclude[2]
        sel &= np.abs(local[:, 0]) < np.maximum(3 * sig, TAU_MIN_M) + 0.02
        if sel.sum() < 200:
            return t, 0
        p, sg = local[sel], sig[sel]
        # the plane x = a + b y: residual p_x - a - b p_y, Tukey weights in sigma units
        a_mat = np.column_stack([np.ones(len(p)), p[:, 1]])
        u = p[:, 0] / sg
        k = max(1.4826 * float(np.median(np.abs(u - np.median(u)))), 0.5)
        tt = u / (4.685 * k)
        w = np.where(np.abs(tt) < 1, (1 - tt**2) ** 2, 0.0) / sg**2
        sol = np.linalg.solve(a_mat.T @ (w[:, None] * a_mat) + 1e-12 * np.eye(2), a_mat.T @ (w * p[:, 0]))
        t = t @ planar(float(sol[0]), 0.0, -float(np.arctan(sol[1])))
        used = int(np.count_nonzero(w))
        if abs(sol[0]) < 2e-5 and abs(sol[1]) < 2e-5:
            break
    return t, used


class Score(Record):
    """Model points judged against the depth image."""

    expected: int = Field(description="model points visible from the camera")
    agree: int = Field(description="of which the depth agrees with")
    contradict: int = Field(description="of which the depth contradicts (seen through)")
    occluded: int = Field(description="of which something stands in front of")

    @classmethod
    def of(cls, expected: int, agree: int, contradict: int, occluded: int) -> Score:
        return cls(expected=expected, agree=agree, contradict=contradict, occluded=occluded)

    @property
    def value(self) -> int:
        return self.agree - 2 * self.contradict

    @computed_field(description="agree / (agree + contradict) [0, 1]", return_type=Annotated[float, rounded(4)])
    @property
    def agreement(self) -> float:
        return self.agree / max(self.agree + self.contradict, 1)

    @computed_field(description="share of the model's points hidden behind occluders [0, 1]",
                    return_type=Annotated[float, rounded(3)])
    @property
    def occluded_share(self) -> float:
        return self.occluded / max(self.expected, 1)


class DepthJudge:
    """Judges points (world frame) against one depth image: ``noise`` is the measured
    stereo noise over the noise model's."""

    def __init__(self, depth: np.ndarray, k: Intrinsics, t_world_cam: np.ndarray, noise: float = 1.0):
        from scipy.ndimage import maximum_filter

        self.depth, self.k, self.noise = depth, k, float(noise)
        self.t_cw = np.linalg.inv(t_world_cam)
        self.cam_w = t_world_cam[:3, 3].copy()
        # pixels without depth that have depth within EDGE_BAND_PX: the sensor's band beside a
        # depth edge (or a dropout), not a surface that is missing; and pixels on a depth step
        # (an occluder's or the stand's silhouette), whose depth lies between the two surfaces
        valid = depth > 0
        self.edge_band = ~valid & (maximum_filter(valid.astype(np.uint8), 2 * EDGE_BAND_PX + 1) > 0)
        step = np.zeros(depth.shape, bool)
        r = 2
        for ax in (0, 1):
            a, b = np.roll(depth, r, axis=ax), np.roll(depth, -r, axis=ax)
            step |= (a > 0) & (b > 0) & (np.abs(a - b) > STEP_REL * np.maximum(depth, 0.3))
        self.edge_band |= maximum_filter(step.astype(np.uint8), 3) > 0

    def project(self, p_w: np.ndarray):
        pc = p_w @ self.t_cw[:3, :3].T + self.t_cw[:3, 3]
        z = pc[:, 2]
        k = self.k
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.floor(k.fx * pc[:, 0] / z + k.cx)
            v = np.floor(k.fy * pc[:, 1] / z + k.cy)
        inside = (z > c.DEPTH_RANGE_M[0]) & (z < c.DEPTH_RANGE_M[1]) & (u >= 0) & (u < k.width)
        inside &= (v >= 0) & (v < k.height)
        return z, u, v, inside

    def classify(self, p_w: np.ndarray, in_view_only: bool = True):
        """(agree, contradict, occluded, inside) bool arrays for world points (N, 3). With
        ``in_view_only`` a point outside the image or the depth range is none of the three."""
        z, u, v, inside = self.project(p_w)
        zo = np.zeros(len(z))
        zo[inside] = self.depth[v[inside].astype(int), u[inside].astype(int)]
        tol = np.maximum(3 * self.noise * stereo_sigma_m(z, self.k.fx), TAU_MIN_M)
        has = zo > 0
        agree = inside & has & (np.abs(zo - z) < tol)
        occluded = inside & has & (zo < z - np.maximum(tol, OCCLUDER_GAP_M))
        band = np.zeros(len(z), bool)
        band[inside] = self.edge_band[v[inside].astype(int), u[inside].astype(int)]
        contradict = ~(agree | occluded | band)
        if in_view_only:
            contradict &= inside
        return agree, contradict, occluded, inside


    def classify_through(self, p_w: np.ndarray):
        """(agree, contradict, occluded, inside) bool arrays for points (N, 3) (world) where
        the model has *no* surface and the camera should see past them: agree where the depth
        lies beyond the point (more than the tolerance), contradict where it lies on it
        (within the tolerance: a surface the model does not have), occluded where something
        stands more than :data:`OCCLUDER_GAP_M` in front; a pixel without depth, in the edge
        band, or just in front of the point counts none of them."""
        z, u, v, inside = self.project(p_w)
        zo = np.zeros(len(z))
        ui, vi = u[inside].astype(int), v[inside].astype(int)
        zo[inside] = self.depth[vi, ui]
        tol = np.maximum(3 * self.noise * stereo_sigma_m(z, self.k.fx), TAU_MIN_M)
        has = inside & (zo > 0)
        band = np.zeros(len(z), bool)
        band[inside] = self.edge_band[vi, ui]
        agree = has & (zo > z + tol) & ~band
        contradict = has & (np.abs(zo - z) < tol) & ~band
        occluded = has & (zo < z - np.maximum(tol, OCCLUDER_GAP_M))
        return agree, contradict, occluded, inside


# --- the along-wall position from the as-built envelope ---------------------------------
def envelope_points(spacing_m: float = SPACING_M, layout: WallLayout | None = None) -> np.ndarray:
    """Points (N, 3) [m] in C on the front face's as-built envelope (see the module doc); on
    a site's ``layout`` the wall to its ends less the testbed's margin, outside its other
    openings too (each as much larger as the job's)."""
    margin = FRONT_MARGIN_M
    lo, hi = (-ENVELOPE_HALF_WIDTH_M, ENVELOPE_HALF_WIDTH_M) if layout is None else \
        (layout.ends_y_m[0] + margin, layout.ends_y_m[1] - margin)
    ys = np.arange(lo, hi + 1e-9, spacing_m)
    zs = np.arange(ENVELOPE_Z_M[0], ENVELOPE_Z_M[1] + 1e-9, spacing_m)
    gy, gz = np.meshgrid(ys, zs, indexing="ij")
    gy, gz = gy.ravel(), gz.ravel()
    zc = np.clip(gz, *ENVELOPE_HOLE_Z_M)
    keep = np.hypot(gy, gz - zc) > ENVELOPE_HOLE_R_M
    if layout is not None:
        grow = ENVELOPE_HOLE_R_M - c.MANWAY_DIAMETER_M / 2
        for oy, oz, orad in layout.others:
            dz = oz - float(c.MANWAY_CENTER_C[2])
            ozc = np.clip(gz, ENVELOPE_HOLE_Z_M[0] + dz, ENVELOPE_HOLE_Z_M[1] + dz)
            keep &= np.hypot(gy - oy, gz - ozc) > orad + grow
    return np.column_stack([np.zeros(keep.sum()), gy[keep], gz[keep]])


@dataclass(frozen=True)
class AlongWall:
    """The coarse along-wall alignment: ``dy_m`` [m] (C's y) to apply to the pose, the
    plateau ``lo_m``..``hi_m`` [m] of offsets where the envelope contradicts the depth
    least, whether it is ``bounded`` (the contradictions rise on both sides), and the
    envelope's score at ``dy_m``."""

    dy_m: float
    lo_m: float
    hi_m: float
    bounded: bool
    score: Score


def align_envelope(judge: DepthJudge, t_w_c: np.ndarray, span_m: float = 1.0, step_m: float = 0.02,
                   layout: WallLayout | None = None) -> AlongWall:
    """Slide the pose along the wall (C's y), +-``span_m`` [m] in ``step_m`` steps, to the
    centre of the plateau where the envelope (:func:`envelope_points`) contradicts the
    depth least. The envelope points visible at the pose are the fixed set every offset is
    judged on, so a point that leaves the image contradicts; occluded points count neither
    way. ``layout``: the site's wall (:class:`WallLayout`; None: the testbed's)."""
    env = envelope_points(0.04, layout)
    cam_c = (np.linalg.inv(t_w_c) @ np.append(judge.cam_w, 1.0))[:3]
    empty = AlongWall(0.0, 0.0, 0.0, False, Score.of(0, 0, 0, 0))
    if cam_c[0] >= -0.05:  # the camera is not in front of the wall
        return empty

    def world(p, dy):
        return (p + [0.0, dy, 0.0]) @ t_w_c[:3, :3].T + t_w_c[:3, 3]

    *_, inside = judge.classify(world(env, 0.0))
    if inside.sum() < 50:
        return empty
    env_s = env[inside]

    def score(dy) -> Score:
        a, cn, o, _ = judge.classify(world(env_s, dy), in_view_only=False)
        return Score.of(len(env_s), int(a.sum()), int(cn.sum()), int(o.sum()))

    grid = np.arange(-span_m, span_m + 1e-9, step_m)
    cn = np.array([score(d).contradict for d in grid])
    floor_ = int(cn.min())
    slack = max(3, int(0.01 * len(env_s)))
    i0 = int(np.argmin(cn))
    lo_i = hi_i = i0
    while lo_i > 0 and cn[lo_i - 1] <= floor_ + slack:
        lo_i -= 1
    while hi_i < len(grid) - 1 and cn[hi_i + 1] <= floor_ + slack:
        hi_i += 1
    rise = floor_ + 5 * slack
    bounded = bool(np.any(cn[:lo_i] > rise) and np.any(cn[hi_i + 1 :] > rise))
    dy = float(0.5 * (grid[lo_i] + grid[hi_i]))
    return AlongWall(dy, float(grid[lo_i]), float(grid[hi_i]), bounded, score(dy))


# --- the parametric as-built fit ------------------------------------------------------
class AsBuilt(Record):
    """The front wall as built, fitted from depth in the frame C of the pose it was fitted
    in (one record: the API's and the run log's, :mod:`twin.records`). A parameter the view
    did not determine (``seen`` false: the score does not change with it) keeps the
    design's value."""

    model: Literal["design", "as_built"] = Field(description="'design': the design's wall with only its position "
                                                             "along the wall fitted; 'as_built': the man-way's "
                                                             "height and radius fitted too")
    manway_y_m: Annotated[float, rounded(5)] = Field(description="the man-way centre along the wall, in C [m] "
                                                                 "(the pose's correction)")
    manway_z_m: Annotated[float, rounded(5)] = Field(description="the man-way centre's height, in C [m]")
    manway_diameter_m: Annotated[float, rounded(5)] = Field(description="the man-way's diameter [m] (in a "
                                                                        "confirmed pose's record: the inverse-variance "
                                                                        "pool of the agreeing estimates' fits, "
                                                                        "perception.active.pool_diameter)")
    manway_diameter_sigma_m: Annotated[float | None, rounded_or_none(5)] \
        = Field(None, description="the diameter's 1-sigma uncertainty [m]: this frame's from what it measured "
                                  "(perception.wallfit.diameter_sigma), or the pooled one's "
                                  "(perception.active.pool_diameter); null: not fitted")
    manway_diameter_single_m: Annotated[float | None, rounded_or_none(5)] \
        = Field(None, description="this frame's own fit where the session pooled the diameter [m]; null otherwise")
    manway_diameter_single_sigma_m: Annotated[float | None, rounded_or_none(5)] \
        = Field(None, description="this frame's own sigma where the session pooled the diameter [m]; null otherwise")
    manway_z_sigma_m: Annotated[float | None, rounded_or_none(5)] \
        = Field(None, description="the centre height's 1-sigma uncertainty [m]: this frame's from what it measured "
                                  "(perception.wallfit.centre_z_sigma), or the pooled one's "
                                  "(perception.active.pool_diameter); null: not fitted")
    manway_z_single_m: Annotated[float | None, rounded_or_none(5)] \
        = Field(None, description="this frame's own centre height where the session pooled it [m]; null otherwise")
    manway_z_single_sigma_m: Annotated[float | None, rounded_or_none(5)] \
        = Field(None, description="this frame's own height sigma where the session pooled it [m]; null otherwise")
    manway_diameter_frames_m: tuple[float, ...] = Field((), description="the agreeing estimates' fits the diameter "
                                                                        "is pooled from [m]; empty: not pooled")
    manway_diameter_frames_sigma_m: tuple[float, ...] = Field((), description="their 1-sigma uncertainties [m] "
                                                                              "(the pool's weights)")
    half_width_m: Annotated[float, rounded(4)] = Field(description="half the front wall's width [m]")
    height_m: Annotated[float, rounded(4)] = Field(description="the front wall's height [m]")
    seen: dict[str, bool] = Field(description="which parameters (y, zc, r, w, h) the view determined")
    y_spread_m: Annotated[float, rounded(5)] = Field(description="half-width of the along-wall plateau: how well "
                                                                 "the position is pinned [m]")
    score: Score = Field(description="the fitted wall's points judged against the depth")
    rim_seen: Annotated[float, rounded(3)] = Field(0.0, description="share of the rim in view and not occluded "
                                                                    "[0, 1]")
    occluded_y_m: Annotated[float | None, rounded_or_none(3)] = Field(
        None, description="where along the wall the hidden model points lie (mean C y from the man-way's centre) "
                          "[m]; null when none are")

    @computed_field(description="share of the model's points hidden behind occluders [0, 1]",
                    return_type=Annotated[float, rounded(3)])
    @property
    def occluded_share(self) -> float:
        return self.score.occluded_share

    @property
    def r_m(self) -> float:
        """The man-way's radius [m]."""
        return self.manway_diameter_m / 2

    def params(self) -> dict:
        """The fit's parameters (see :data:`BOUNDS`): y, zc, r, w, h [m]."""
        return {"y": self.manway_y_m, "zc": self.manway_z_m, "r": self.r_m, "w": self.half_width_m,
                "h": self.height_m}

    def to_dict(self) -> dict:
        """The record as the run log and the API carry it (rounded, the derived fields in)."""
        return self.model_dump()


def design() -> dict:
    """The design's parameters (see :data:`BOUNDS`)."""
    return {"y": 0.0, "zc": float(c.MANWAY_CENTER_C[2]), "r": c.MANWAY_DIAMETER_M / 2,
            "w": c.FRONT_WALL_HALF_WIDTH_M, "h": c.FRONT_WALL_HEIGHT_M}


def model_points(p: dict, cam_c: np.ndarray, spacing_m: float = SPACING_M,
                 layout: WallLayout | None = None) -> np.ndarray:
    """The parametric wall's points (N, 3) in C that a camera at ``cam_c`` (3,) (C frame)
    can see: the front face (outside the opening), the opening's inner face where the ray
    to it passes through the opening, and the side wall's outer face on the camera's side.
    ``layout``: the site's wall (its ends and other openings; None: the testbed's, ``w``
    each side)."""
    y0, zc, r, h = p["y"], p["zc"], p["r"], p["h"]
    y_lo, y_hi = _front_span(p, layout)
    ys = np.arange(y_lo + spacing_m / 2, y_hi, spacing_m)
    zs = np.arange(0.08, h - spacing_m / 2, spacing_m)
    gy, gz = np.meshgrid(ys, zs, indexing="ij")
    gy, gz = gy.ravel(), gz.ravel()
    keep = np.hypot(gy - y0, gz - zc) > r
    if layout is not None:
        keep &= layout.off_openings(gy, gz, y0)
    front = np.column_stack([np.zeros(keep.sum()), gy[keep], gz[keep]])
    out = [front] if cam_c[0] < 0 else []
    # the opening's inner face (a cylinder of radius r along x) where the camera sees it
    n_a = max(int(2 * np.pi * r / spacing_m), 12)
    ang = (np.arange(n_a) + 0.5) * 2 * np.pi / n_a
    xs = np.arange(spacing_m / 2, RING_DEPTH_M, spacing_m)
    aa, xx = np.meshgrid(ang, xs, indexing="ij")
    aa, xx = aa.ravel(), xx.ravel()
    inner = np.column_stack([xx, y0 + r * np.cos(aa), zc + r * np.sin(aa)])
    nrm = -np.column_stack([np.zeros(len(aa)), np.cos(aa), np.sin(aa)])
    facing = np.einsum("ij,ij->i", cam_c - inner, nrm) > 0
    # the ray from the camera must cross the front plane x = 0 inside the opening
    s = cam_c[0] / np.where(np.abs(cam_c[0] - inner[:, 0]) > 1e-9, cam_c[0] - inner[:, 0], 1e-9)
    cross = cam_c + (inner - cam_c) * s[:, None]
    through = np.hypot(cross[:, 1] - y0, cross[:, 2] - zc) < r
    out.append(inner[facing & through])
    # the side wall's outer face on the camera's side, seen past the front wall's edge
    side = 1.0 if cam_c[1] > y_hi else (-1.0 if cam_c[1] < y_lo else 0.0)
    if side:
        xs2 = np.arange(spacing_m / 2, 1.0, spacing_m)
        zz, x2 = np.meshgrid(zs, xs2, indexing="ij")
        sp = np.column_stack([x2.ravel(), np.full(x2.size, y_hi if side > 0 else y_lo), zz.ravel()])
        ray = cam_c - sp
        # a face seen at a grazing angle gives no depth (every pixel straddles a depth step)
        steep = side * ray[:, 1] > MIN_INCIDENCE_COS * np.linalg.norm(ray, axis=1)
        out.append(sp[steep])
    return np.vstack(out) if out else np.zeros((0, 3))


def _rings(y0: float, zc: float, radii, spacing_m: float) -> np.ndarray:
    """Points (N, 3) on the front plane on circles of ``radii`` [m] about (y0, zc)."""
    out = []
    for rr in radii:
        n = max(int(2 * np.pi * rr / spacing_m), 12)
        ang = (np.arange(n) + 0.5) * 2 * np.pi / n
        out.append(np.column_stack([np.zeros(n), y0 + rr * np.cos(ang), zc + rr * np.sin(ang)]))
    return np.vstack(out)


def _seen_through(probes: np.ndarray, p: dict, cam_c: np.ndarray) -> np.ndarray:
    """The probes whose ray from the camera, continued through the wall's thickness
    (:data:`RING_DEPTH_M`), stays inside the opening."""
    back = probes + (probes - cam_c) * (RING_DEPTH_M / -cam_c[0])  # the ray at the wall's back face
    return probes[np.hypot(back[:, 1] - p["y"], back[:, 2] - p["zc"]) < p["r"]]


def opening_probes(p: dict, cam_c: np.ndarray, spacing_m: float = SPACING_M) -> np.ndarray:
    """The opening probes (N, 3) in C of the parametric wall ``p`` for a camera at ``cam_c``
    (C frame; see the module doc): rings on the front plane :data:`PROBE_INSETS_M` inside
    the man-way's edge, kept where the ray from the camera, continued through the wall's
    thickness (:data:`RING_DEPTH_M`), stays inside the opening, so that the nearest surface
    behind such a probe is the compartment's inside, not the man-way's own inner face.
    Empty when the camera is not in front of the wall."""
    if cam_c[0] >= -0.05:
        return np.zeros((0, 3))
    return _seen_through(_rings(p["y"], p["zc"], [p["r"] - d for d in PROBE_INSETS_M], spacing_m), p, cam_c)


def score_params(judge: DepthJudge, t_w_c: np.ndarray, p: dict, cam_c: np.ndarray,
                 spacing_m: float = SPACING_M, layout: WallLayout | None = None) -> Score:
    """The parametric wall ``p`` (see :data:`BOUNDS`; on the site's ``layout``) judged
    against the depth: its surface points and its opening probes (:func:`opening_probes`)."""
    r_wc, t_wc = t_w_c[:3, :3], t_w_c[:3, 3]
    a, cn, o, inside = judge.classify(model_points(p, cam_c, spacing_m, layout) @ r_wc.T + t_wc)
    pa, pc, po, pin = judge.classify_through(opening_probes(p, cam_c, spacing_m) @ r_wc.T + t_wc)
    return Score.of(int(inside.sum() + pin.sum()), int(a.sum() + pa.sum()), int(cn.sum() + pc.sum()),
                 int(o.sum() + po.sum()))


def scan_start(judge: DepthJudge, t_w_c: np.ndarray, layout: WallLayout | None = None) -> dict:
    """Starting values of the as-built parameters by exhaustive scans over their bounds with
    the front face alone, judged once on a dense grid of wall points in C (2 cm): the
    man-way's centre height and radius together (a point outside the circle should agree
    with the wall; one inside it, within the opening probes' depth of the edge and seen
    through the wall's thickness, should see past the wall: +1, or is contradicted by a
    surface on it: -2), then its centre along the wall (+-5 cm) and radius together at that
    height, then the half width and the height. A parameter whose scan is flat (not in view)
    keeps the design value. On a site's ``layout`` the wall's ends are the layout's: the
    half width is not scanned."""
    p = design()
    ys = np.arange(-1.1, 1.1001, SPACING_M)
    zs = np.arange(0.08, 2.15, SPACING_M)
    gy, gz = (g.ravel() for g in np.meshgrid(ys, zs, indexing="ij"))
    pw = np.column_stack([np.zeros(len(gy)), gy, gz]) @ t_w_c[:3, :3].T + t_w_c[:3, 3]
    a, cn, _, _ = judge.classify(pw)
    val = a.astype(np.int32) - 2 * cn.astype(np.int32)
    if layout is not None:  # the other openings are neither wall nor the job's opening
        val = np.where(layout.off_openings(gy, gz, margin_m=0.03), val, 0)
    ta, tc_, _, _ = judge.classify_through(pw)
    val_in = ta.astype(np.int32) - 2 * tc_.astype(np.int32)  # as an opening probe
    cam_c = (np.linalg.inv(t_w_c) @ np.append(judge.cam_w, 1.0))[:3]
    # the man-way: points near it, every (centre height, radius) pair
    near = (np.abs(gy) < 0.34) & (gz > 0.65) & (gz < 1.65) & ((val != 0) | (val_in != 0))
    if near.sum() > 50:
        r = np.arange(BOUNDS["r"][0], BOUNDS["r"][1] + 1e-9, 0.0025)
        ny, nz, v, v_in = gy[near], gz[near], val[near], val_in[near]
        if cam_c[0] < -0.05:  # where each point's ray leaves the wall's back face
            k_back = RING_DEPTH_M / -cam_c[0]
            by, bz = ny + (ny - cam_c[1]) * k_back, nz + (nz - cam_c[2]) * k_back
        else:
            by = bz = None
        lo_in = PROBE_INSETS_M[0] - SPACING_M / 2
        hi_in = PROBE_INSETS_M[-1] + SPACING_M / 2

        def circles(cy: np.ndarray, cz: np.ndarray) -> np.ndarray:
            """Scores (K, R) of the circles about the K centres (cy, cz) [m] with every radius."""
            dist = np.hypot(ny[None, :] - cy[:, None], nz[None, :] - cz[:, None])  # (K, N)
            dist_b = (np.full_like(dist, np.inf) if by is None
                      else np.hypot(by[None, :] - cy[:, None], bz[None, :] - cz[:, None]))
            return np.stack([(v * (dist > rr)).sum(1)
                             + (v_in * ((dist < rr - lo_in) & (dist > rr - hi_in) & (dist_b < rr))).sum(1)
                             for rr in r], 1)

        zc = np.arange(BOUNDS["zc"][0], BOUNDS["zc"][1] + 1e-9, 0.005)
        score = circles(np.zeros(len(zc)), zc)  # (Z, R)
        if score.max() - score.min() > 4:
            i, j = np.unravel_index(int(np.argmax(score)), score.shape)
            p["zc"], p["r"] = float(zc[i]), float(r[j])
            # then the centre along the wall and the radius together at that height: from a
            # pose a few cm off, a small circle slid inside the real opening otherwise kept
            # the search there (a 0.40 m man-way fitted 0.37 m across, 25 mm off)
            yo = np.arange(BOUNDS["y"][0], BOUNDS["y"][1] + 1e-9, 0.005)
            score = circles(yo, np.full(len(yo), p["zc"]))  # (Y, R)
            if score.max() - score.min() > 4:
                i, j = np.unravel_index(int(np.argmax(score)), score.shape)
                p["y"], p["r"] = float(yo[i]), float(r[j])
    # the half width: points beyond it should not agree (off the wall), inside should
    gy = gy - p["y"]  # about the man-way's centre
    band = (gz > 0.15) & (gz < min(p["zc"] - p["r"] - 0.05, 0.9)) & (val != 0)
    w = np.arange(BOUNDS["w"][0], BOUNDS["w"][1] + 1e-9, 0.005)
    if band.sum() > 50 and layout is None:
        sw = np.array([(val[band] * (np.abs(gy[band]) <= ww)).sum() for ww in w])
        if sw.max() - sw.min() > 4:
            p["w"] = float(w[int(np.argmax(sw))])
    y_lo, y_hi = _front_span({**p, "y": 0.0}, layout)
    band = (gy > y_lo + 0.05) & (gy < y_hi - 0.05) & (np.hypot(gy, gz - p["zc"]) > p["r"] + 0.25) & (gz > 1.5) \
        & (val != 0)
    if layout is not None:
        band &= layout.off_openings(gy, gz, margin_m=0.25)
    h = np.arange(BOUNDS["h"][0], BOUNDS["h"][1] + 1e-9, 0.005)
    if band.sum() > 50:
        sh = np.array([(val[band] * (gz[band] <= hh)).sum() for hh in h])
        if sh.max() - sh.min() > 4:
            p["h"] = float(h[int(np.argmax(sh))])
    return p


def fit_as_built(judge: DepthJudge, t_w_c: np.ndarray, start: dict | None = None,
                 free=("y", "zc", "r"), model: str = "as_built", layout: WallLayout | None = None) -> AsBuilt:
    """Fit the parametric front wall (see the module doc) in the frame C of ``t_w_c``:
    starting values from :func:`scan_start` (or ``start``); the along-wall position over
    +-5 cm with the whole model; the scans again at that position (the man-way's height
    and radius, the wall's width and height judged about a centre that is now right); a
    coordinate search of the ``free`` parameters within :data:`BOUNDS`; then the centre of
    the along-wall plateau in millimetres. ``free=("y",)`` from the design is the design's
    fit (``model="design"``). The searches use the model on a 3 cm grid, the plateau on 2 cm.
    ``layout``: the site's wall (:class:`WallLayout`; None: the testbed's)."""
    cam_c = (np.linalg.inv(t_w_c) @ np.append(judge.cam_w, 1.0))[:3]
    p = scan_start(judge, t_w_c, layout) if start is None else dict(start)
    seen = {k: False for k in BOUNDS}

    def line(name, p, offsets, spacing=0.03):
        lo, hi = BOUNDS[name]
        vals = np.unique(np.clip(p[name] + offsets, lo, hi))
        scores = [score_params(judge, t_w_c, {**p, name: float(v)}, cam_c, spacing, layout) for v in vals]
        values = np.array([s_.value for s_ in scores])
        if values.max() - values.min() > 2:
            seen[name] = True
        top = np.flatnonzero(values >= values.max())
        j = int(top[len(top) // 2])
        return float(vals[j]), scores[j]

    # the along-wall position first over +-5 cm in 1 cm steps (the envelope's plateau centre
    # is off by a few cm where an occluder hides one of its bounds), then +-4 mm about it;
    # with an opening no smaller than the design's: scanned from a pose a few cm off, the
    # radius comes out small, and a small circle slides inside the real opening at little
    # cost (a 0.43 m man-way was fitted 0.38 m across and 25 mm along the wall off, where the
    # truth scores 560 points better), while a large one is held by its opening probes
    p_y = {**p, "r": max(p["r"], design()["r"])} if start is None else p
    p["y"], best = line("y", p_y, np.arange(-0.05, 0.0501, 0.01))
    p["y"], best = line("y", {**p_y, "y": p["y"]}, np.arange(-0.006, 0.0061, 0.003))
    if start is None and any(n in free for n in ("zc", "r")):
        p2 = scan_start(judge, t_w_c @ planar(0.0, p["y"], 0.0), layout)
        p = {**p2, "y": float(np.clip(p["y"] + p2["y"], *BOUNDS["y"]))}
        seen.update(w=p["w"] != design()["w"], h=p["h"] != design()["h"])
        best = score_params(judge, t_w_c, p, cam_c, 0.03, layout)
        for name in [n for n in ("zc", "r", "y") if n in free]:
            v, sc = line(name, p, STEPS[name] * 0.5 * np.arange(-2, 3))
            if sc.value >= best.value:
                p[name], best = v, sc
    return plateau(judge, t_w_c, p, cam_c, seen, model=model, layout=layout)


def plateau(judge: DepthJudge, t_w_c: np.ndarray, p: dict, cam_c: np.ndarray, seen: dict,
            profile_r: bool = False, model: str = "as_built", layout: WallLayout | None = None) -> AsBuilt:
    """The along-wall position of the fitted wall ``p``: the centre of the plateau of its
    score over +-7 mm in millimetres (smoothed over 3 mm: with noisy depth the counts jitter
    by a few points per step), its half width the spread; the final score. With
    ``profile_r`` every position takes its best radius within :data:`R_PROFILE_M` (the
    profile over r): seen at an angle, the far edge of the opening is barely told from its
    inner face, and a centre moved towards it with a radius grown as much keeps the near
    edge where it is, so the radius held makes the plateau look narrower than it is."""
    p = dict(p)
    if profile_r:
        p = climb(judge, t_w_c, p, cam_c, layout=layout)
    ys = p["y"] + np.arange(-0.007, 0.0071, 0.001)
    radii = [p["r"]]
    if profile_r:
        radii = [float(v) for v in np.unique(np.clip(p["r"] + R_PROFILE_M, *BOUNDS["r"]))]
    table = np.array([[score_params(judge, t_w_c, {**p, "y": float(y), "r": rr}, cam_c, layout=layout).value
                       for rr in radii] for y in ys], float)
    vals = table.max(axis=1)
    sm = np.convolve(np.pad(vals, 1, mode="edge"), [0.25, 0.5, 0.25], mode="valid")
    top = ys[sm >= sm.max() - 1.5]
    p["y"] = float(0.5 * (top.min() + top.max()))
    if profile_r:
        p = refine_opening(judge, t_w_c, p, cam_c, layout=layout)
    final = score_params(judge, t_w_c, p, cam_c, layout=layout)
    spread = float(0.5 * (top.max() - top.min()))
    if top.min() <= ys[0] + 1e-9 or top.max() >= ys[-1] - 1e-9:
        spread = max(spread, 0.007)  # the plateau runs past the window: not pinned
    # the refined radius is the fitted circle's: the opening's inradius is its diameter's half
    diameter = 2 * p["r"] / RING_MEAN_RADIUS if profile_r else 2 * p["r"]
    rim = rim_seen(judge, t_w_c, p)
    sigma = diameter_sigma(judge, cam_c, p, rim) if profile_r else None
    sigma_z = centre_z_sigma(judge, cam_c, p, rim) if profile_r else None
    return AsBuilt(model=model, manway_y_m=p["y"], manway_z_m=p["zc"], manway_diameter_m=diameter,
                   manway_diameter_sigma_m=sigma, manway_z_sigma_m=sigma_z, half_width_m=p["w"], height_m=p["h"],
                   seen=seen,
                   y_spread_m=spread, score=final, rim_seen=rim,
                   occluded_y_m=occluded_y(judge, t_w_c, p, cam_c, layout))


def diameter_sigma(judge: DepthJudge, cam_c: np.ndarray, p: dict, rim: float) -> float:
    """The 1-sigma uncertainty [m] of one frame's fitted diameter (``p`` refined by
    :func:`refine_opening`), from what the frame measured (:func:`diameter_sigma_terms`):

    - the rim's edges: the depth noise at the man-way's range (``noise * stereo_sigma_m``,
      the D435i's z^2 law times the measured noise factor, at least 1; the rim is told from the tunnel
      behind it against a tolerance of 3 of those), times :data:`SIGMA_D_DEPTH`, averaged
      over the rim pixels in view, ``sqrt(SIGMA_D_N_REF / n)`` (a frame that sees less of
      the rim, or sees it smaller, pins it less);
    - the fit's own residual ambiguity: the radius plateau's half width (every radius in it
      scores alike), uniform over it;
    - the refinement's 1 mm radius grid, uniform over its 2 mm of diameter.

    Fitted on 44 views (0.40 / 0.50 m, 1.2-3.0 m, seeds 74100-74139, 74600-74608) by maximum likelihood
    (a pixel-footprint term was tried beside the depth term and took no weight), and checked
    on held-out views (tools/calibrate_diameter_sigma.py)."""
    return _sigma_of(diameter_sigma_terms(judge, cam_c, p, rim))


def _sigma_of(t: dict) -> float:
    edge = SIGMA_D_DEPTH * t["depth_sigma_m"] * np.sqrt(SIGMA_D_N_REF / t["rim_px"])
    return float(np.sqrt(edge**2 + t["band_m"] ** 2 + SIGMA_D_GRID_M**2))


def centre_z_sigma(judge: DepthJudge, cam_c: np.ndarray, p: dict, rim: float) -> float:
    """The 1-sigma uncertainty [m] of one frame's fitted centre height (``p`` refined by
    :func:`refine_opening`), from what the frame measured, as :func:`diameter_sigma` is:
    the rim's edge term (the depth noise at the range over the rim pixels in view) times
    :data:`SIGMA_Z_EDGE` (a circle's centre is pinned by its rim points as its diameter is,
    by 1/sqrt(2) as much), the height plateau's half width (uniform over it) and the
    refinement's 1 mm grid. Checked on held-out views (tools/calibrate_diameter_sigma.py)."""
    return _z_sigma_of(diameter_sigma_terms(judge, cam_c, p, rim))


def _z_sigma_of(t: dict) -> float:
    edge = SIGMA_Z_EDGE * SIGMA_D_DEPTH * t["depth_sigma_m"] * np.sqrt(SIGMA_D_N_REF / t["rim_px"])
    return float(np.sqrt(edge**2 + t.get("z_band_m", 0.0) ** 2 + SIGMA_Z_GRID_M**2))


def centre_z_sigma_at(range_m: float, diameter_m: float, fx_px: float, noise: float = 1.0) -> float:
    """:func:`centre_z_sigma` of a frame ``range_m`` [m] from a ``diameter_m`` man-way, its
    whole rim in view, with no plateau beyond the grid (:func:`diameter_sigma_at`'s view)."""
    for name, v in (("range_m", range_m), ("diameter_m", diameter_m), ("fx_px", fx_px), ("noise", noise)):
        if not (np.isfinite(v) and v > 0):
            raise InvalidInputError(f"centre_z_sigma_at: {name} must be a positive finite number, got {v}")
    return _z_sigma_of(_terms_at(float(range_m), float(fx_px), float(noise), diameter_m / 2, 1.0, 0.0))


def _terms_at(rng: float, fx: float, noise: float, r: float, rim: float, band_r: float) -> dict:
    px = rng / fx
    # a fused set's noise factor (under 1) is not taken: fusing frames from one pose averages
    # the depth's random noise but not the rim's error at that range (two fused sets of seed
    # 74004 at 2.8 m, noise factor 0.41, both fitted 0.39287 m on a 0.40 m man-way)
    noise = max(float(noise), 1.0)
    return {"range_m": rng, "px_m": px, "depth_sigma_m": noise * float(stereo_sigma_m(np.array(rng), fx)),
            "rim_px": float(max(rim, 0.05) * 2 * np.pi * r / px), "band_m": 2 * band_r / RING_MEAN_RADIUS / np.sqrt(3)}


def diameter_sigma_at(range_m: float, diameter_m: float, fx_px: float, noise: float = 1.0) -> float:
    """:func:`diameter_sigma` of a frame ``range_m`` [m] from a ``diameter_m`` man-way, its
    whole rim in view, with no plateau beyond the grid (what a benchmark's plant model
    assumes for a view from there; ``fx_px``: the depth camera's focal length [px])."""
    for name, v in (("range_m", range_m), ("diameter_m", diameter_m), ("fx_px", fx_px), ("noise", noise)):
        if not (np.isfinite(v) and v > 0):
            raise InvalidInputError(f"diameter_sigma_at: {name} must be a positive finite number, got {v}")
    return _sigma_of(_terms_at(float(range_m), float(fx_px), float(noise), diameter_m / 2, 1.0, 0.0))


def diameter_sigma_terms(judge: DepthJudge, cam_c: np.ndarray, p: dict, rim: float) -> dict:
    """What :func:`diameter_sigma` is made of: the pixel's footprint at the man-way's
    centre ``px_m``, the depth noise there ``depth_sigma_m``, the rim pixels in view
    ``rim_px``, the radius plateau's share of the diameter's sigma ``band_m`` and the height
    plateau's of the centre height's ``z_band_m`` [m] (:func:`centre_z_sigma`)."""
    rng = float(np.linalg.norm(cam_c - np.array([0.0, p["y"], p["zc"]])))
    t = _terms_at(rng, float(judge.k.fx), judge.noise, p["r"], rim, float(p.get("r_band", 0.0)))
    return {**t, "z_band_m": float(p.get("zc_band", 0.0)) / np.sqrt(3)}


def plateau_centre(xs: np.ndarray, vals: np.ndarray, slack: float = 1.5) -> tuple[float, float]:
    """The centre and half width of the plateau of ``vals`` over the sorted ``xs``: the run
    of values (smoothed over 3 steps) within ``slack`` of the top that holds the top. A
    model whose edge falls in the sensor's band beside a depth edge scores alike over the
    band's width, so the best-scoring value is any point of it; its centre is the estimate
    (the first or smallest of the ties is biased to one side of the band)."""
    sm = np.convolve(np.pad(np.asarray(vals, float), 1, mode="edge"), [0.25, 0.5, 0.25], mode="valid")
    i = int(np.argmax(sm))
    lo = hi = i
    while lo > 0 and sm[lo - 1] >= sm.max() - slack:
        lo -= 1
    while hi < len(sm) - 1 and sm[hi + 1] >= sm.max() - slack:
        hi += 1
    return float(0.5 * (xs[lo] + xs[hi])), float(0.5 * (xs[hi] - xs[lo]))


def climb(judge: DepthJudge, t_w_c: np.ndarray, p: dict, cam_c: np.ndarray, steps=(0.002, 0.001),
          max_moves: int = 12, layout: WallLayout | None = None) -> dict:
    """The man-way's centre (along the wall and its height) and radius of ``p`` moved
    together to the best score: a pattern search over the 26 neighbours in (y, zc, r) at each
    of ``steps`` [m], at most ``max_moves`` moves each. The coordinate search before it moves
    one parameter at a time, and a circle a few mm off centre and as much smaller than the
    opening keeps its near edge on the rim, so no single move improves it (a 0.36 m man-way
    seen 12 deg off its axis was fitted 11 mm narrow, 4 mm low and 3.5 mm aside)."""
    p = dict(p)
    dirs = np.array([(a, b, cc) for a in (-1, 0, 1) for b in (-1, 0, 1) for cc in (-1, 0, 1) if a or b or cc], float)
    best = score_params(judge, t_w_c, p, cam_c, layout=layout).value
    for s in steps:
        for _ in range(max_moves):
            cands = []
            for dy, dz, dr in dirs * s:
                q = {**p, "y": float(np.clip(p["y"] + dy, *BOUNDS["y"])),
                     "zc": float(np.clip(p["zc"] + dz, *BOUNDS["zc"])), "r": float(np.clip(p["r"] + dr, *BOUNDS["r"]))}
                cands.append((score_params(judge, t_w_c, q, cam_c, layout=layout).value, q))
            v, q = max(cands, key=lambda x: x[0])
            if v <= best:
                break
            best, p = v, q
    return p


def refine_opening(judge: DepthJudge, t_w_c: np.ndarray, p: dict, cam_c: np.ndarray, rounds: int = 1,
                   layout: WallLayout | None = None) -> dict:
    """The man-way's radius and centre height of the fitted wall ``p`` refined in
    millimetres, each the centre of its score's plateau (:func:`plateau_centre`) over
    :data:`REFINE_SPAN_M` about the fit's, the other held, ``rounds`` times. The coordinate
    search before it takes the middle of its coarse steps' ties and the profile over r the
    smallest: the opening's rim lies in the depth-edge band (a few pixels each side, one
    pixel ~5 mm at 2.5 m), over which every radius scores alike, so the smallest tie put
    the fitted diameter 2-4 mm under the truth on average and up to 20 mm under it. A
    second round moved no fitted diameter on 16 held-out views (0.40 and 0.50 m, seeds
    73100-73107) and cost ~60 ms of CPU, so one is the default."""
    p = dict(p)
    offs = np.arange(-REFINE_SPAN_M, REFINE_SPAN_M + 1e-9, 0.001)
    for _ in range(rounds):
        for name in ("r", "zc"):
            xs = np.unique(np.clip(p[name] + offs, *BOUNDS[name]))
            vals = [score_params(judge, t_w_c, {**p, name: float(v)}, cam_c, layout=layout).value for v in xs]
            p[name], p[f"{name}_band"] = plateau_centre(xs, np.array(vals))
    return p


def occluded_y(judge: DepthJudge, t_w_c: np.ndarray, p: dict, cam_c: np.ndarray,
               layout: WallLayout | None = None) -> float | None:
    """The mean C y [m] (from the man-way's centre) of the model points hidden behind
    something in front of them; None when none are."""
    pts = model_points(p, cam_c, 0.04, layout)
    _, _, o, _ = judge.classify(pts @ t_w_c[:3, :3].T + t_w_c[:3, 3])
    return float(np.mean(pts[o, 1]) - p["y"]) if o.sum() >= 10 else None


def rim_seen(judge: DepthJudge, t_w_c: np.ndarray, p: dict) -> float:
    """The share of the man-way's rim (its circle on the front face, 2 cm outside the
    opening, 72 points) that is in view, in range and not occluded."""
    ang = np.arange(72) * 2 * np.pi / 72
    r = p["r"] + 0.02
    pts = np.column_stack([np.zeros(72), p["y"] + r * np.cos(ang), p["zc"] + r * np.sin(ang)])
    a, cn, o, inside = judge.classify(pts @ t_w_c[:3, :3].T + t_w_c[:3, 3])
    return float(np.mean(inside & ~o))


def apply_along_wall(t_w_c: np.ndarray, dy_m: float) -> np.ndarray:
    """The pose moved by ``dy_m`` [m] along the wall (C's y)."""
    return t_w_c @ planar(0.0, float(dy_m), 0.0)


@dataclass(frozen=True)
class WallFit:
    """The result of :func:`as_built_fit`: the pose (C under the fitted man-way centre), the
    coarse along-wall alignment, the as-built fit and the design's fit (both in the frame
    of the pose before the last along-wall step), which of the two was taken (``model``:
    ``"design"`` when the as-built fit is not clearly better, else ``"as_built"``), and
    ``determined``: whether the view pins the taken model (the man-way's rim mostly in
    view for an as-built fit; the along-wall plateau narrow; the camera within
    :data:`MAX_BEARING_DEG` of the man-way's axis, :data:`MAX_AS_BUILT_BEARING_DEG` for an
    as-built fit)."""

    t_world_c: np.ndarray
    along: AlongWall
    as_built: AsBuilt
    design_fit: AsBuilt
    model: str
    determined: bool
    reason: str

    @property
    def taken(self) -> AsBuilt:
        return self.as_built if self.model == "as_built" else self.design_fit


MIN_RIM_SEEN = 0.85  # an as-built fit needs this share of the man-way's rim in view
MAX_Y_SPREAD_M = 0.004  # the along-wall plateau's half width the pose may have


def _bearing_deg(cam_c: np.ndarray, y_m: float) -> float:
    """How far [deg] the camera at ``cam_c`` (C frame) stands off the axis of a man-way
    centred ``y_m`` [m] along the wall."""
    return float(np.degrees(np.arctan2(abs(cam_c[1] - y_m), max(-cam_c[0], 1e-6))))


def as_built_fit(depth: np.ndarray, k: Intrinsics, t_world_cam: np.ndarray, points_w: np.ndarray,
                 t_w_c: np.ndarray, noise: float = 1.0, span_m: float = 1.0,
                 layout: WallLayout | None = None) -> WallFit:
    """The whole fit from a pose whose wall plane is roughly right: the plane, the envelope
    along the wall, the as-built and the design's fits (the design kept unless the as-built
    fit explains clearly more: 1 % of the points, at least 20), the plane again without the
    man-way's rim. ``layout``: the site's wall about the asked man-way (:class:`WallLayout`;
    None: the testbed's, one opening with as much wall each side)."""
    cam = t_world_cam[:3, 3]
    points_w = points_w[::2]  # the plane has points to spare
    t1, _ = fit_wall_plane(points_w, t_w_c, cam, k.fx, noise)
    judge = DepthJudge(depth, k, t_world_cam, noise)
    aw = align_envelope(judge, t1, span_m, layout=layout)
    t2 = apply_along_wall(t1, aw.dy_m)
    ab = fit_as_built(judge, t2, layout=layout)
    ds = fit_as_built(judge, t2, start=design(), free=("y",), model="design", layout=layout)
    gain = ab.score.value - ds.score.value
    cam_c = (np.linalg.inv(t2) @ np.append(cam, 1.0))[:3]
    if gain > max(30, 0.01 * ab.score.expected):
        # the radius is free here: its plateau profiled over r (the design's is not)
        ab = plateau(judge, t2, ab.params(), cam_c, ab.seen, profile_r=True, layout=layout)
        taken, model = ab, "as_built"
        bearing = _bearing_deg(cam_c, ab.manway_y_m)
        why = [f"only {ab.rim_seen:.0%} of its rim in view"] if ab.rim_seen < MIN_RIM_SEEN else []
        if ab.y_spread_m > MAX_Y_SPREAD_M:
            why.append(f"its centre not pinned along the wall (+-{ab.y_spread_m * 1000:.0f} mm)")
        if bearing > MAX_AS_BUILT_BEARING_DEG:
            # seen at an angle, the far edge of the opening is barely told from its inner
            # face: a centre moved towards it with the radius grown as much keeps the near
            # edge in place (one 27 deg view's frames spread 12 mm along the wall)
            why.append(f"seen {bearing:.0f} deg off its axis (its centre is pinned within "
                       f"{MAX_AS_BUILT_BEARING_DEG:.0f} deg)")
        ok = not why
        reason = "ok" if ok else (f"as-built man-way (diameter {ab.manway_diameter_m:.3f} m, centre "
                                  f"{ab.manway_z_m:.3f} m high) differs from the design; {' and '.join(why)}")
    else:
        taken, model = ds, "design"
        bearing = _bearing_deg(cam_c, ds.manway_y_m)
        why = [] if ds.y_spread_m <= MAX_Y_SPREAD_M else [
            f"the position along the wall is not pinned (+-{ds.y_spread_m * 1000:.0f} mm)"]
        if bearing > MAX_BEARING_DEG:
            # the far edges (the opening's, the wall's) then meet faces that recede from the
            # camera and look coplanar within the depth tolerance: the design's fits of views
            # 35 and 50-60 deg off came out 6-9 mm along the wall off, those near the axis ~1 mm
            why.append(f"the man-way seen {bearing:.0f} deg off its axis (the position along the wall is "
                       f"pinned within {MAX_BEARING_DEG:.0f} deg)")
        ok = not why
        reason = "ok" if ok else "; ".join(why)
    t3 = apply_along_wall(t2, taken.manway_y_m)
    t4, _ = fit_wall_plane(points_w, t3, cam, k.fx, noise, exclude=(0.0, taken.manway_z_m, taken.r_m + 0.22))
    return WallFit(t4, aw, ab, ds, model, bool(ok), reason)
