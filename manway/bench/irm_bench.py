"""``manway bench irm``: the inverse-reachability base-pose search (Algorithm 1, lines 1-5)
over the full 50 x 50 cell x 361 yaw grid, b_opt verified in the twin."""

from __future__ import annotations

import os
import sys
import tempfile
import time

import mujoco
import numpy as np

from manway.planning import irm as irm_cache
from manway.planning.irm import (
    BaseGrid,
    irm_search,
    save_heatmap_png,
    target_in_compartment,
    verify_inference,
    world_base_pose,
)
from manway.twin.errors import InvalidInputError
from manway.twin.twin import Twin


def verify_in_twin(twin: Twin, base_w: np.ndarray, q: np.ndarray) -> dict:
    """Put the twin's base at ``base_w`` (x, y, yaw) and the arm at ``q``; report the
    physics contacts of the robot with the compartment and the TCP error to the target.
    The twin's state is restored afterwards."""
    m, d, ids = twin.model, twin.data, twin.ids
    saved = d.qpos.copy()
    try:
        d.qpos[ids.base_qpos] = base_w
        d.qpos[ids.arm_qpos] = q
        mujoco.mj_forward(m, d)
        env = {m.geom(g).name for g in ids.env_geoms}
        contacts = [ct for ct in twin.robot_contacts() if ct[1] in env and ct[2] < 0]
        tcp, _ = twin.tcp_pose()
        tgt, _ = twin.site_pose("target")
        twin.checker.sync(m, d)
        clearance = float(twin.checker.clearance(q)[0])
        return {"contacts": len(contacts), "tcp_error_m": float(np.linalg.norm(tcp - tgt)),
                "clearance_m": round(clearance, 4)}
    finally:
        d.qpos[:] = saved
        mujoco.mj_forward(m, d)
        twin.checker.sync(m, d)


def bench_irm(args) -> dict:
    seed = getattr(args, "seed", 0)
    threads = getattr(args, "threads", None)
    threads = (1 if (os.cpu_count() or 1) < 2 else 2) if threads is None else int(threads)
    if threads < 1:
        raise InvalidInputError(f"--threads must be >= 1, got {threads}")
    twin = Twin()
    twin.reset(seed=seed)
    target_c = target_in_compartment(twin)
    grid = BaseGrid()
    repeats = getattr(args, "repeats", None)
    repeats = 5 if repeats is None else max(1, int(repeats))
    # each run of the search is followed by one of the path before the constant pairs were
    # split out (split_fixed=False: every pair at every node), under the same load, so the
    # ratio is the machine's whatever its load; both must give the same labels and b_opt
    runs, loads, old_runs = [], [], []
    same_as_old = True
    for r in range(repeats):
        print(f"bench irm: searching {grid.nx} x {grid.ny} cells x {grid.shape[2]} yaws ({r + 1}/{repeats})...",
              file=sys.stderr)
        loads.append(os.getloadavg()[0])
        t0 = time.perf_counter()
        res = irm_search(twin.checker, target_c, grid, threads=threads)
        runs.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        old = irm_search(twin.checker, target_c, grid, threads=threads, split_fixed=False)
        old_runs.append(time.perf_counter() - t0)
        same_as_old &= bool(np.array_equal(old.free_mask, res.free_mask) and old.b_opt_index == res.b_opt_index)
    st = res.stats.model_dump()
    p90 = float(np.percentile(runs, 90))
    print(f"bench irm: median {np.median(runs):.3f} s, p90 {p90:.3f} s of {repeats} (every pair at every node: "
          f"median {np.median(old_runs):.3f} s), {st['collision_checks']} collision checks, load (1 min) "
          f"{min(loads):.2f}-{max(loads):.2f} on {os.cpu_count()} cores; same labels and b_opt: {same_as_old}",
          file=sys.stderr)
    # the prepared site's path: the same result read from a disk cache (cached_search, disk_dir)
    with tempfile.TemporaryDirectory() as tmp:
        irm_cache._CACHE.clear()
        irm_cache.cached_search(twin.checker, target_c, grid, disk_dir=tmp)
        cached = []
        for _ in range(repeats):
            irm_cache._CACHE.clear()
            t0 = time.perf_counter()
            hit = irm_cache.cached_search(twin.checker, target_c, grid, disk_dir=tmp)
            cached.append(time.perf_counter() - t0)
        irm_cache._CACHE.clear()
        same = bool(np.array_equal(hit.free_mask, res.free_mask) and np.array_equal(hit.b_opt, res.b_opt))
    # Eq. 11 with the compartment pose the twin knows (perception supplies it in the task)
    t_wc = twin.compartment_transform()
    comp_w = np.array([t_wc[0, 3], t_wc[1, 3], np.arctan2(t_wc[1, 0], t_wc[0, 0])])
    p_star = world_base_pose(comp_w, res.b_opt)
    ver = verify_in_twin(twin, p_star, res.q_opt[0])
    n_samples = getattr(args, "verify_samples", None)
    n_samples = 1000 if n_samples is None else int(n_samples)
    print(f"bench irm: checking {n_samples} inferred poses exactly...", file=sys.stderr)
    inf = verify_inference(res, twin.checker, n_samples, seed=seed)
    out_png = getattr(args, "heatmap", None)
    if out_png:
        save_heatmap_png(res, out_png)
        print(f"bench irm: wrote {out_png}", file=sys.stderr)
    twin.close()

    x, y, yaw = res.b_opt
    pc = res.paper_cell()
    return {
        "b_opt": {"x": round(float(x), 4), "y": round(float(y), 4), "yaw_deg": round(float(np.rad2deg(yaw)), 2)},
        "p_star_world": {"x": round(float(p_star[0]), 4), "y": round(float(p_star[1]), 4),
                         "yaw_deg": round(float(np.rad2deg(p_star[2])), 2)},
        "cells": st["cells"],
        "yaw_samples": st["yaw_samples"],
        "poses_evaluated": st["poses_evaluated"],
        "ik_solutions": st["ik_solutions"],
        "feasible_poses": st["feasible_poses"],
        "seconds": st["seconds"],
        "repeats": repeats,
        "seconds_median": round(float(np.median(runs)), 3),
        "seconds_p90": round(p90, 3),
        "seconds_runs": [round(v, 3) for v in runs],
        "every_pair_seconds_median": round(float(np.median(old_runs)), 3),  # split_fixed=False, interleaved
        "every_pair_seconds_runs": [round(v, 3) for v in old_runs],
        "same_as_every_pair": same_as_old,
        "seconds_disk_cache_median": round(float(np.median(cached)), 3),  # a prepared site's search
        "disk_cache_equal": same,
        "threads": threads,
        "load_avg_1min_runs": [round(v, 2) for v in loads],
        "load_avg_1min": round(os.getloadavg()[0], 2),  # the machine's load as it was measured
        "cpus": os.cpu_count(),
        "best_count": st["best_count"],
        "reachable_poses": st["reachable_poses"],
        "collision_checked_poses": st["collision_checked_poses"],
        "collision_checks": st["collision_checks"],
        "inferred_poses": st["inferred_poses"],
        "seconds_collision": st["seconds_collision"],
        "paper_cell_b_opt": {"x": round(float(pc[0]), 4), "y": round(float(pc[1]), 4),
                             "yaw_deg": round(float(np.rad2deg(pc[2])), 2)},
        "b_opt_free_solutions": int(len(res.q_opt)),
        "b_opt_q": [round(float(v), 6) for v in res.q_opt[0]],
        "b_opt_twin_check": ver,
        "inference_check": inf,
        "grid": {"x_m": list(grid.x_m), "y_m": list(grid.y_m), "yaw_deg": list(grid.yaw_deg),
                 "yaw_step_deg": grid.yaw_step_deg},
    }
