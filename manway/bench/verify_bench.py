"""``manway bench verify``: the cost of verifying a whole passage, and that it agrees.

The passages are the committed policy's (``passage_dagger``) as INSERT verifies them first:
its own path where it reached the target alone, else its final approach, to ``--targets``
targets drawn as ``manway bench planners`` draws them (``--seed`` + 1000). Each is verified
by :func:`planning.trajectory.verify` at the console's 10 mm margin (the dam held; ~970
densified points at 5 mrad), ``--repeats`` times, and the same dense path is checked
point by point (``CollisionChecker.in_collision`` then ``min_clearance``, what ``verify`` did
before :meth:`CollisionChecker.check_path`), timed apart. Reported per passage (the median
of its repeats), then median / p90 / max over the passages [ms]:

- ``verify_ms``: the whole ``verify`` (densify, whole-path check, timing);
- ``check_path_ms`` and ``screen_ms``: the whole-path query, and its collision part alone
  (``clearance=False``);
- ``point_by_point``: ``in_collision_ms``, ``min_clearance_ms`` and their sum;
- ``agreement``: passages where both name the same first colliding point (or none) and the
  largest clearance difference [m]; ``full_checks`` / ``distance_calls``: the exact work.

The 1-minute load is recorded at the start and the end (the machine is shared). ``--out DIR``
writes the result as ``verify_bench.json`` there (nothing is written without it).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

MARGIN_M = 0.010


def _stats(xs: list[float]) -> dict:
    a = np.asarray(xs, float)
    return {"median": round(float(np.median(a)), 2), "p90": round(float(np.percentile(a, 90)), 2),
            "max": round(float(a.max()), 2)}


def _passages(n: int, seed: int, log) -> list[np.ndarray]:
    from manway.planning import passage as ps
    from manway.planning.ppo_planner import PolicyPlanner
    from manway.planning.train_policy import load_policy
    from manway.twin.errors import PlanningError

    policy, cfg = load_policy("passage_dagger")
    planner = PolicyPlanner(policy, cfg)
    out = []
    for p in ps.sample_targets(np.random.default_rng(seed + 1000), n):
        ro = planner.rollout(p)
        own = planner.policy_path(ro)
        if own is None:
            try:
                own = planner.approach_path(ro)
            except PlanningError:
                own = None
        if own is None:
            log("a target without a policy path (skipped)")
            continue
        out.append(own[0])
    return out


def _timed(fn, repeats: int) -> tuple[float, object]:
    ts, res = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = fn()
        ts.append(1e3 * (time.perf_counter() - t0))
    return float(np.median(ts)), res


def bench_verify(args) -> dict:
    from manway.planning import passage as ps
    from manway.planning.trajectory import densify, verify
    from manway.twin.errors import VerificationError

    def log(m):
        print(m, file=sys.stderr, flush=True)

    load0 = os.getloadavg()
    n = int(getattr(args, "targets", None) or 40)
    seed = int(getattr(args, "seed", 0) or 0)
    repeats = int(getattr(args, "repeats", None) or 3)
    paths = _passages(n, seed, log)
    ck = ps.PassageScene.nominal().checker(MARGIN_M)
    rows = []
    for i, path in enumerate(paths):
        dense = densify(path)

        def run_verify(path=path):
            try:
                return verify(path, ck, MARGIN_M)
            except VerificationError as e:
                return e

        v_ms, tr = _timed(run_verify, repeats)
        c_ms, found = _timed(lambda dense=dense: ck.check_path(dense), repeats)
        s_ms, _ = _timed(lambda dense=dense: ck.check_path(dense, clearance=False), repeats)
        ic_ms, col = _timed(lambda dense=dense: ck.in_collision(dense), repeats)
        first = int(np.argmax(col)) if col.any() else None
        mc_ms, clear = _timed(lambda dense=dense: ck.min_clearance(dense), repeats) if first is None else (0.0, None)
        diff = None if clear is None else abs(float(found.min_clearance_m) - float(clear))
        rows.append({"points": len(dense), "verify_ms": v_ms, "check_path_ms": c_ms, "screen_ms": s_ms,
                     "in_collision_ms": ic_ms, "min_clearance_ms": mc_ms, "first_collision": first,
                     "same_first": found.first_collision == first, "clearance_diff_m": diff,
                     "min_clearance_m": None if clear is None else float(clear),
                     "verified": not isinstance(tr, Exception),
                     "full_checks": found.full_checks, "distance_calls": found.distance_calls})
        log(f"passage {i}: {len(dense)} points, verify {v_ms:.1f} ms, point by point {ic_ms + mc_ms:.1f} ms")
    diffs = [r["clearance_diff_m"] for r in rows if r["clearance_diff_m"] is not None]
    result = {
        "targets": n, "seed": seed, "passages": len(rows), "repeats": repeats, "margin_m": MARGIN_M,
        "points": _stats([r["points"] for r in rows]),
        "verify_ms": _stats([r["verify_ms"] for r in rows]),
        "check_path_ms": _stats([r["check_path_ms"] for r in rows]),
        "screen_ms": _stats([r["screen_ms"] for r in rows]),
        "point_by_point": {"in_collision_ms": _stats([r["in_collision_ms"] for r in rows]),
                           "min_clearance_ms": _stats([r["min_clearance_ms"] for r in rows]),
                           "total_ms": _stats([r["in_collision_ms"] + r["min_clearance_ms"] for r in rows])},
        "agreement": {"same_first_collision": int(sum(r["same_first"] for r in rows)),
                      "max_clearance_diff_m": float(max(diffs)) if diffs else None},
        "verified": int(sum(r["verified"] for r in rows)),
        "full_checks": _stats([r["full_checks"] for r in rows]),
        "distance_calls": _stats([r["distance_calls"] for r in rows]),
        "machine": "2-core shared CPU box",
        "load_1min": [round(load0[0], 2), round(os.getloadavg()[0], 2)],
        "per_passage": rows,
    }
    out = getattr(args, "out", None)
    if out:
        from manway.twin.stack import versions

        result["versions"] = versions()
        path = Path(out) / "verify_bench.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result, indent=1) + "\n")
        log(f"wrote {path}")
    log(f"verify {result['verify_ms']} ms, point by point {result['point_by_point']['total_ms']} ms, "
        f"load {result['load_1min']}")
    return result
