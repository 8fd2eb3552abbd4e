"""``manway bench ablation``: which conditions the paper's 100 % needs (README table).

Every policy of :data:`ABLATION` was trained by PPO from scratch at the paper's settings
(Table 1, its reward, 200-frame episodes) under one set of conditions: the paper's five
fixed targets or the region's random ones, the held dam in the collision query or the
robot alone, margin 15 mm or 0, with or without the waypoint reward. Each is rolled out
deterministically, alone (no final approach, no planner), on the five fixed targets and
on ``--targets`` random ones (``--seed`` + 1000, the planners bench's), once under its own
training conditions and once under the task's (held dam, 15 mm). Success is the paper's:
the TCP within 10 mm, no collision.
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

# name: (targets, held dam in the query, margin [m], waypoint) it was trained with
ABLATION = {
    "ablation_paper5_robot_m0": ("paper5", False, 0.0, True),
    "ablation_paper5_robot_m0_nowp": ("paper5", False, 0.0, False),
    "ablation_region_robot_m0": ("region", False, 0.0, True),
    "ablation_paper5_dam_m0": ("paper5", True, 0.0, True),
    "ablation_paper5_robot_m15": ("paper5", False, 0.015, True),
    "ppo_waypoint_paper": ("region", True, 0.015, True),  # the task's own conditions
    "ppo_no_waypoint": ("region", True, 0.015, False),
}


def evaluate_alone(actor, targets: np.ndarray, env_cfg) -> dict:
    """Deterministic rollouts of ``actor`` to ``targets`` (k, 3) [m] under ``env_cfg``
    (:func:`planning.dagger.rollout_alone`): the shares that succeeded, collided and passed
    the waypoint, and the median closest approach [m]."""
    from manway.planning.dagger import rollout_alone

    r = rollout_alone(actor, targets, env_cfg)
    return {"success_rate": r["success_rate"], "collision_rate": r["collision_rate"],
            "waypoint_rate": r["waypoint_rate"], "closest_m_median": r["closest_m"]["median"]}


def bench_ablation(args) -> dict:
    from manway.planning import passage as ps
    from manway.planning.ppo_planner import NumpyActor
    from manway.planning.train_policy import POLICY_DIR, load_policy, load_settings

    n = int(getattr(args, "targets", None) or 100)
    seed = int(getattr(args, "seed", 0) or 0)
    sets = {"paper5": ps.fixed_targets(), f"random{n}": ps.sample_targets(np.random.default_rng(seed + 1000), n)}
    rows = {}
    for name, (tset, holding, margin, waypoint) in ABLATION.items():
        if not (POLICY_DIR / f"{name}.pt").exists():
            print(f"{name}: not trained, skipped", file=sys.stderr)
            continue
        policy, cfg = load_policy(name)
        actor = NumpyActor(policy)
        task = dataclasses.replace(cfg, holding=True, margin_m=0.015, success_angle_deg=None)
        row = {"trained_on": {"targets": tset, "held_dam": holding, "margin_m": margin, "waypoint": waypoint,
                              "frames": load_settings(name)["trained_steps"]}}
        for label, conf in (("own_conditions", cfg), ("task_conditions", task)):
            row[label] = {k: evaluate_alone(actor, t, dataclasses.replace(conf, target_set="region"))
                          for k, t in sets.items()}
        rows[name] = row
        print(f"{name}: {row}", file=sys.stderr)
    return {"seed": seed, "targets": n, "success": "TCP within 10 mm, no collision (the paper's)", "rows": rows}

