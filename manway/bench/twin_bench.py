"""``manway bench twin``: simulation speed, collision-query speed, RGB-D render time."""

from __future__ import annotations

import sys
import time

import numpy as np

from manway.twin import constants as c
from manway.twin.twin import Twin


def bench_twin(args) -> dict:
    rng = np.random.default_rng(args.seed)
    twin = Twin()
    twin.reset(seed=args.seed)
    print("bench twin: stepping the full scene under control...", file=sys.stderr)
    q_a = twin.state().q
    q_b = q_a + np.deg2rad([25, -10, -20, 15, 20, 30])
    twin.command_twist(0.4, 0.2)
    sim_s, wall = 0.0, 0.0
    for goal in (q_b, q_a, q_b, q_a):
        dur = twin.move_joints(goal, speed=0.8)
        n = int(dur / c.TIMESTEP_S) + 50
        t0 = time.perf_counter()
        twin.step(n)
        wall += time.perf_counter() - t0
        sim_s += n * c.TIMESTEP_S
    print("bench twin: collision queries...", file=sys.stderr)
    qs = rng.uniform(c.JOINT_LIMITS_RAD[:, 0], c.JOINT_LIMITS_RAD[:, 1], (4096, 6))
    per = []
    for _ in range(5):
        t0 = time.perf_counter()
        twin.checker.in_collision(qs)
        per.append((time.perf_counter() - t0) / len(qs) * 1e6)
    print("bench twin: RGB-D frames...", file=sys.stderr)
    twin.render_rgbd()  # warm-up: context and texture upload
    ms = []
    for _ in range(10):
        t0 = time.perf_counter()
        frame = twin.render_rgbd()
        ms.append((time.perf_counter() - t0) * 1e3)
    twin.close()
    return {
        "step_realtime_factor": round(sim_s / wall, 2),
        "sim_seconds": round(sim_s, 3),
        "collision_check_us": round(float(np.median(per)), 2),
        "collision_batch": len(qs),
        "rgbd_ms": round(float(np.median(ms)), 1),
        "rgbd_resolution": [frame.k_color.width, frame.k_color.height],  # as rendered (the MJCF's)
    }
