"""A rough compartment pose from depth alone, for when the network finds nothing (a wall
texture or colour it never saw, a black wall, a view so near that the cuboid's corners are
all outside the image): the dominant vertical plane facing the camera.

RANSAC over pairs of depth points between 0.3 and 1.8 m high: each pair defines a vertical
plane; its support is the points within 3 cm of it. The best plane with enough support
(and its normal towards the camera) gives C's x axis (into the wall) and yaw; the origin is
put on the plane at the middle of its supporting points. The along-wall position is then
the as-built fit's to find (:func:`perception.wallfit.align_envelope` searches +-1 m).
"""

from __future__ import annotations

import numpy as np

from manway.twin.errors import check_finite
from manway.twin.transforms import planar

MIN_SUPPORT = 1500  # points (of the subsampled cloud) on the plane
PLANE_TOL_M = 0.03
MIN_WALL_LENGTH_M = 0.8  # the supporting points must span at least this along the plane


def vertical_planes(points_w: np.ndarray, cam_w: np.ndarray, rng: np.random.Generator | None = None,
                    iters: int = 200, max_planes: int = 2, max_points: int = 12000) -> list[np.ndarray]:
    """Up to ``max_planes`` rough poses ``T_W_C`` (4 x 4) of vertical planes in the cloud
    ``points_w`` (N, 3) [m] (world) seen from ``cam_w`` (3,), best supported first."""
    points_w = check_finite("points_w", points_w)
    rng = np.random.default_rng(0) if rng is None else rng
    p = points_w[(points_w[:, 2] > 0.3) & (points_w[:, 2] < 1.8)]
    if len(p) > max_points:
        p = p[rng.choice(len(p), max_points, replace=False)]
    out: list[np.ndarray] = []
    xy = p[:, :2]
    for _ in range(max_planes):
        if len(xy) < MIN_SUPPORT:
            break
        best, best_n, best_in = None, 0, None
        for _ in range(iters):
            i, j = rng.choice(len(xy), 2, replace=False)
            d = xy[j] - xy[i]
            nd = np.linalg.norm(d)
            if nd < 0.3:
                continue
            n = np.array([-d[1], d[0]]) / nd
            inl = np.abs((xy - xy[i]) @ n) < PLANE_TOL_M
            cnt = int(inl.sum())
            if cnt > best_n:
                best, best_n, best_in = (xy[i], n), cnt, inl
        if best is None or best_n < MIN_SUPPORT:
            break
        # least squares on the support, then the pose
        q = xy[best_in]
        ctr = q.mean(0)
        _, _, vt = np.linalg.svd(q - ctr, full_matrices=False)
        n = vt[1]
        along = (q - ctr) @ vt[0]
        if along.max() - along.min() >= MIN_WALL_LENGTH_M:
            if n @ (cam_w[:2] - ctr) > 0:  # C's x points away from the camera, into the wall
                n = -n
            out.append(planar(float(ctr[0]), float(ctr[1]), float(np.arctan2(n[1], n[0]))))
        xy = xy[~best_in]
    return out
