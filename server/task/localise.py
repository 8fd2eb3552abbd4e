"""Where the base stands, as the robot knows it: its localiser's fixes, averaged standing still.

The AMR's localiser (:class:`planning.navigation.AbsoluteFix`: scan matching against the
compartment and floor markers, as a lidar AMCL does) gives the truth plus zero-mean
Gaussian noise of sigma 5 mm in x and y and 0.2 deg in yaw per fix, at 10 Hz, independent
per fix. Standing still for :data:`FIXES` fixes (4 s of simulated time) their mean has
sigma 5 / sqrt(40) = 0.8 mm and 0.032 deg; at the seat, ~1.3 m ahead of the base, the
yaw's share is another 0.7 mm, so the dam's error from the localisation alone is ~1.1 mm
across the base's heading and 0.8 mm along it. The seat's 3 mm tolerance sets the count:
with 20 fixes (1.5 mm across) about 8 % of seatings would land beyond 3 mm; with 40 about
2 %, the rest of the budget going to the perceived compartment (~1 mm) and the grasp's
measurement (~1 mm). That is the estimate INSERT plans the passage for and ATTACH measures
the dam with, never the twin's truth. (The fixes' noise is taken independent, as the
model has it; a real localiser's is partly correlated, so averaging longer gains less.)

Why not the depth camera: the wall plane and the opening's edge would measure the base
against the compartment directly, but the camera is on the wrist, which holds the dam at
home before INSERT and sits inside the compartment at ATTACH; a look costs a move and
0.4-1 s per frame, for an estimate no better than the fixes' mean (PERCEIVE's fused pose
is ~1 mm). The fixes cost 4 s of standing still and nothing else.
"""

from __future__ import annotations

import numpy as np

from manway.planning.irm import base_in_compartment
from manway.planning.navigation import AbsoluteFix
from manway.planning.passage import BASE_POSE_C
from manway.server.task.models import BaseEstimate, in_c, world
from manway.twin.errors import InvalidInputError
from manway.twin.transforms import planar, planar_of

FIXES = 40  # fixes averaged standing still (4 s at 10 Hz)


def fix_sensor(seed: int | None, k: int) -> AbsoluteFix:
    """The localiser's fix sensor for the ``k``-th localisation of a scene drawn with
    ``seed`` (None: the nominal scene): reproducible per trial, fresh noise per look."""
    return AbsoluteFix(rng=np.random.default_rng([0 if seed is None else int(seed) + 1, 7919, int(k)]))


def mean_pose(zs: np.ndarray) -> np.ndarray:
    """(3,) the mean of planar fixes ``zs`` (K, 3) (x [m], y [m], yaw [rad]; yaw circular)."""
    zs = np.asarray(zs, float)
    if zs.ndim != 2 or zs.shape[1] != 3 or not len(zs):
        raise InvalidInputError(f"fixes must have shape (K, 3) with K >= 1, got {zs.shape}")
    return np.array([zs[:, 0].mean(), zs[:, 1].mean(), np.arctan2(np.sin(zs[:, 2]).mean(), np.cos(zs[:, 2]).mean())])


def offset_in_base(base_c: np.ndarray, want_c=BASE_POSE_C) -> np.ndarray:
    """(3,) where ``base_c`` stands from ``want_c`` (both x [m], y [m], yaw [rad] in C), in
    the wanted pose's own frame: along its heading [m], to its left [m], yaw [rad]."""
    t = np.linalg.inv(planar(*want_c)) @ planar(*base_c)
    return planar_of(t)


def estimate(zs: np.ndarray, sigma: np.ndarray, compartment_w: np.ndarray, sim_s: float) -> tuple[np.ndarray,
                                                                                                 BaseEstimate]:
    """The standing estimate from fixes ``zs`` (K, 3) in W of per-fix ``sigma`` (3,) (m, m,
    rad), in W and in C by the perceived ``compartment_w``: (pose in W (3,), the model)."""
    pose_w = mean_pose(zs)
    pose_c = base_in_compartment(np.asarray(compartment_w, float), pose_w)
    s = np.asarray(sigma, float) / np.sqrt(len(zs))
    off = offset_in_base(pose_c)
    return pose_w, BaseEstimate(pose_w=world(pose_w), pose_c=in_c(pose_c), sigma_xy_m=float(s[0]),
                                sigma_yaw_deg=float(np.degrees(s[2])), fixes=len(zs), sim_s=float(sim_s),
                                offset_along_m=float(off[0]), offset_lateral_m=float(off[1]),
                                offset_yaw_deg=float(np.degrees(off[2])))


def localise(sim, compartment_w: np.ndarray, scratch: dict, cancel=None, n: int = FIXES
             ) -> tuple[np.ndarray, BaseEstimate]:
    """Stand still and average ``n`` fixes at the sensor's rate (the loop steps meanwhile:
    (n - 1) / 10 s of simulated time); ``scratch``: the run's, counting the looks."""
    k = scratch.get("localisations", 0)
    scratch["localisations"] = k + 1
    with sim.access() as twin:
        fix = fix_sensor(twin.scenario.seed, k)
        t0 = twin.time
    zs: list[np.ndarray] = []
    due = [t0]

    def take(twin) -> bool:
        if twin.time + 1e-9 >= due[0]:
            zs.append(fix.measure(twin.base_pose()))
            due[0] += fix.period_s
        return len(zs) >= n

    sim.wait_until(take, timeout_sim_s=n * fix.period_s + 5.0, cancel=cancel)
    with sim.access() as twin:
        dt = twin.time - t0
    return estimate(np.array(zs), fix.sigma, compartment_w, dt)


def localise_now(twin, compartment_w: np.ndarray, scratch: dict, n: int = FIXES) -> tuple[np.ndarray, BaseEstimate]:
    """:func:`localise` for a manual command, with the twin held (it does not step): the
    ``n`` fixes of the base standing where it is."""
    k = scratch.get("localisations", 0)
    scratch["localisations"] = k + 1
    fix = fix_sensor(twin.scenario.seed, k)
    zs = np.array([fix.measure(twin.base_pose()) for _ in range(n)])
    return estimate(zs, fix.sigma, compartment_w, 0.0)


def fuse(earlier: BaseEstimate, later: BaseEstimate, compartment_w: np.ndarray, k_sigma: float = 3.0
         ) -> tuple[np.ndarray, BaseEstimate] | None:
    """Two standing estimates of the same stand (e.g. INSERT's before the passage and
    ATTACH's at the seat), as one: their fix-weighted mean, when they agree within
    ``k_sigma`` times the sigma of their difference on every axis; None when they do not
    (the base moved in between, e.g. slipped under the arm's swing: the later stands
    alone). Without it, a correction at the seat would chase the later estimate's own
    noise (~1 mm at the seat), as big as the error it corrects."""
    a, b = earlier.pose_w.array(), later.pose_w.array()
    d = b - a
    d[2] = float(np.arctan2(np.sin(d[2]), np.cos(d[2])))
    sa = np.array([earlier.sigma_xy_m, earlier.sigma_xy_m, np.radians(earlier.sigma_yaw_deg)])
    sb = np.array([later.sigma_xy_m, later.sigma_xy_m, np.radians(later.sigma_yaw_deg)])
    if np.any(np.abs(d) > k_sigma * np.hypot(sa, sb)):
        return None
    wa, wb = earlier.fixes, later.fixes
    pose_w = a + d * wb / (wa + wb)
    per_fix = np.sqrt(wa) * sa  # the fixes' own sigma
    return estimate(np.repeat(pose_w[None], wa + wb, axis=0), per_fix, compartment_w,
                    earlier.sim_s + later.sim_s)
