"""Calibrate (and check) the as-built fit's per-frame diameter sigma
(perception.wallfit.diameter_sigma) and centre-height sigma (centre_z_sigma): fits real
renders of a 0.40 / 0.50 m man-way from 1.2-3.0 m, 0-12 deg off its axis, and prints for
each view the fitted diameter's and height's errors, the sigmas and their ingredients, and
the share of views with |error| <= 2 sigma (each).

    MUJOCO_GL=egl .venv/bin/python tools/calibrate_diameter_sigma.py --seed 74100 --views 24 --out f.json
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--views", type=int, default=24)
    ap.add_argument("--out", required=True)
    ap.add_argument("--dist", type=float, nargs=2, default=(1.2, 3.0), help="the camera's floor distance range [m]")
    a = ap.parse_args()
    from manway.perception import wallfit as wf
    from manway.perception.dataset import place_view
    from manway.twin.plant import scene_path
    from manway.twin.transforms import planar
    from manway.twin.twin import Twin

    rng = np.random.default_rng(a.seed)
    rows = []
    terms: list[dict] = []
    of_terms = wf.diameter_sigma_terms

    def recorded(*args, **kw):  # the real terms, kept for the fit of the factors
        t = of_terms(*args, **kw)
        terms.append(t)
        return t

    wf.diameter_sigma_terms = recorded
    twins = {d: Twin(scene_path(1.0, d)) for d in (0.40, 0.50)}
    try:
        for i in range(a.views):
            d = (0.40, 0.50)[i % 2]
            twin = twins[d]
            dist = float(rng.uniform(*a.dist))
            bearing = float(rng.uniform(-12, 12))
            twin.reset(a.seed + i)
            place_view(twin, dist, np.radians(bearing), 0.0, float(rng.uniform(-0.2, 0.2)), 0.0,
                       np.radians(float(rng.uniform(-8, 0))))
            frame, gt = twin.render_rgbd(), twin.compartment_transform()
            start = gt @ planar(float(rng.uniform(-0.01, 0.01)), float(rng.uniform(-0.04, 0.04)),
                                np.radians(float(rng.uniform(-0.5, 0.5))))
            t0 = time.perf_counter()
            fit = wf.as_built_fit(frame.depth, frame.k_depth, frame.t_world_depth, frame.point_cloud("world", 3),
                                  start)
            ab = fit.as_built
            row = {"seed": a.seed + i, "d_true": d, "dist": round(dist, 3), "bearing": round(bearing, 2),
                   "model": fit.model, "determined": fit.determined, "reason": fit.reason,
                   "d_fit": ab.manway_diameter_m,
                   "err": ab.manway_diameter_m - d, "sigma": ab.manway_diameter_sigma_m, "rim": ab.rim_seen,
                   "z_err": ab.manway_z_m - 1.15, "z_sigma": ab.manway_z_sigma_m,
                   "s": round(time.perf_counter() - t0, 1),
                   "terms": terms[-1] if terms else None}
            rows.append(row)
            print(json.dumps(row), flush=True)
    finally:
        for t in twins.values():
            t.close()
    json.dump(rows, open(a.out, "w"), indent=1)
    ok = [r for r in rows if r["model"] == "as_built" and r["sigma"]]
    cov = np.mean([abs(r["err"]) <= 2 * r["sigma"] for r in ok]) if ok else float("nan")
    print(f"{len(ok)} as-built fits; |error| <= 2 sigma in {cov:.0%}")
    okz = [r for r in ok if r["z_sigma"]]
    covz = np.mean([abs(r["z_err"]) <= 2 * r["z_sigma"] for r in okz]) if okz else float("nan")
    print(f"{len(okz)} centre heights; |z error| <= 2 sigma in {covz:.0%}")


if __name__ == "__main__":
    main()
