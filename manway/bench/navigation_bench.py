"""``manway bench navigation``: drive the base from randomised start poses to p* (the IRM's
b_opt placed by the compartment pose, Eq. 11) and measure the final pose errors."""

from __future__ import annotations

import sys
import time

import numpy as np

from manway.planning.irm import irm_search, target_in_compartment, world_base_pose
from manway.planning.navigation import Navigator
from manway.twin.errors import InvalidInputError
from manway.twin.transforms import wrap_angle
from manway.twin.twin import Twin

MAX_SLIP = 0.05  # wheel slip drawn per trial from U(0, MAX_SLIP)


def _stats(v) -> dict:
    v = np.asarray(v, float)
    return {"mean": round(float(v.mean()), 6), "max": round(float(v.max()), 6)}


def bench_navigation(args) -> dict:
    trials = getattr(args, "trials", None)
    trials = 10 if trials is None else int(trials)
    if trials < 1:
        raise InvalidInputError(f"--trials must be >= 1, got {trials}")
    seed = int(getattr(args, "seed", 0) or 0)
    twin = Twin()
    twin.reset(seed=seed)
    print("bench navigation: IRM search for b_opt...", file=sys.stderr)
    irm = irm_search(twin.checker, target_in_compartment(twin))
    b_opt = irm.b_opt
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(trials):
        s = seed + i
        twin.reset(seed=s)
        twin.slip = float(rng.uniform(0.0, MAX_SLIP))
        t = twin.compartment_transform()
        # Eq. 11 with the twin's compartment pose (the perceived one comes from perception)
        comp = np.array([t[0, 3], t[1, 3], np.arctan2(t[1, 0], t[0, 0])])
        goal = world_base_pose(comp, b_opt)
        start = twin.base_pose()
        t0 = time.perf_counter()
        res = Navigator(twin).drive_to(goal, comp)
        wall = time.perf_counter() - t0
        fin = res.final_pose
        d, d_star = np.linalg.norm(goal[:2] - start[:2]), np.linalg.norm(fin[:2] - start[:2])
        psi = float(wrap_angle(goal[2] - start[2]))
        psi_star = float(wrap_angle(fin[2] - start[2]))
        rows.append({
            "seed": s, "slip": twin.slip, "t": res.translation_error_m, "yaw": res.yaw_error_deg,
            "t_rate": abs(d_star - d) / d * 100.0,
            "yaw_rate": abs(psi_star - psi) / abs(psi) * 100.0 if abs(psi) >= np.deg2rad(1.0) else None,
            "sim_s": res.sim_seconds, "wall_s": wall, "contacts": len(res.contacts),
            "corrections": res.corrections, "path_m": res.path.length_m,
        })
        print(f"bench navigation: trial {i + 1}/{trials} seed {s}: {res.translation_error_m * 1000:.2f} mm, "
              f"{res.yaw_error_deg:.3f} deg, {res.sim_seconds:.1f} s sim, {len(res.contacts)} contacts",
              file=sys.stderr)
    twin.close()
    yaw_rates = [r["yaw_rate"] for r in rows if r["yaw_rate"] is not None]
    return {
        "trials": trials,
        "translation_m": _stats([r["t"] for r in rows]),
        "yaw_deg": _stats([r["yaw"] for r in rows]),
        "translation_error_rate_pct": {"mean": round(float(np.mean([r["t_rate"] for r in rows])), 4)},
        "yaw_error_rate_pct": {"mean": round(float(np.mean(yaw_rates)), 4) if yaw_rates else None,
                               "trials_used": len(yaw_rates)},
        "collisions": int(sum(r["contacts"] > 0 for r in rows)),
        "seconds": _stats([r["sim_s"] for r in rows]),
        "wall_seconds": _stats([r["wall_s"] for r in rows]),
        "corrections": _stats([r["corrections"] for r in rows]),
        "path_m": _stats([r["path_m"] for r in rows]),
        "slip": {"min": round(min(r["slip"] for r in rows), 4), "max": round(max(r["slip"] for r in rows), 4)},
        "b_opt": {"x": round(float(b_opt[0]), 4), "y": round(float(b_opt[1]), 4),
                  "yaw_deg": round(float(np.rad2deg(b_opt[2])), 2)},
    }
