"""``manway bench perception``: the paper's Table 3 on fresh randomised scenes.

Each scene is the scenario of seed ``seed + i`` (far below the training seeds, which start
at 1 000 000) seen from where the robot stops to perceive, 1.3-2.6 m from the man-way wall
(:func:`perception.dataset.perception_view`), one noisy D435i frame.
Methods: DOPE alone (network + planar PnP), ICP alone (uninformed start, 6D, no crop) and
the hybrid. Errors are those of the pose each method arrives at (before its confidence
gate); a success is a pose reported as found within 2 cm and 2 deg. The Fig. 8-like figure
shows the first scene: the raw cloud, the model at the DOPE pose and after ICP.
"""

from __future__ import annotations

import platform
import sys
from pathlib import Path

import numpy as np

from manway.twin.transforms import rotation_angle_deg

SUCCESS_M, SUCCESS_DEG = 0.02, 2.0


def _stats(xs: list[float]) -> dict:
    a = np.array([x for x in xs if np.isfinite(x)])
    if a.size == 0:
        return {"mean": None, "std": None, "min": None, "max": None}
    return {"mean": round(float(a.mean()), 5), "std": round(float(a.std()), 5),
            "min": round(float(a.min()), 5), "max": round(float(a.max()), 5)}


def figure_fig8(path: Path | str, frame, est, model) -> Path:
    """Raw scene cloud, the model at the DOPE pose (before ICP) and after ICP, as the depth
    camera would see it; top and front views in the world frame."""
    from matplotlib.figure import Figure

    from manway.perception import icp

    pts = frame.point_cloud("world", stride=4)
    cloud = icp.sample_compartment_model(model, 0.025)

    def placed(t):  # the model points the depth camera would see at pose t
        return icp.visible_model_points(cloud, t, frame.k_depth, frame.t_world_depth, cell_px=20)

    before, after = placed(est.dope_candidate), placed(est.candidate)
    crop = icp.crop_scene(pts, est.candidate)
    fig = Figure(figsize=(15, 8.5))  # its own figure: no pyplot state
    axes = fig.subplots(2, 3)
    views = ((0, 1, "top view: x [m]", "y [m]"), (1, 2, "front view: y [m]", "z [m]"))
    for row, (i, j, xl, yl) in enumerate(views):
        panels = (("raw depth cloud (cropped)", [(crop, "0.35", 0.6)]),
                  ("before ICP: model at the DOPE pose", [(crop, "0.75", 0.4), (before, "tab:red", 0.8)]),
                  ("after ICP (hybrid)", [(crop, "0.75", 0.4), (after, "tab:green", 0.8)]))
        for ax, (title, layers) in zip(axes[row], panels, strict=True):
            for p, col, s in layers:
                ax.scatter(p[:, i], p[:, j], s=s, c=col, linewidths=0)
            ax.set_aspect("equal")
            ax.set_xlabel(xl)
            ax.set_ylabel(yl)
            ax.set_title(title, fontsize=10)
    fig.suptitle(f"Compartment registration (cf. paper Fig. 8): fitness {est.fitness:.3f}, "
                 f"inlier RMSE {est.rmse_m * 1000:.1f} mm")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    return path


def bench_perception(args) -> dict:
    if getattr(args, "shift", False):
        from manway.bench.perception_shift import bench_shift

        return bench_shift(args)
    from manway.perception.dataset import perception_view
    from manway.perception.estimator import default_network, estimate_compartment_pose
    from manway.perception.train import DEFAULT_CHECKPOINT
    from manway.twin.errors import NotFoundError
    from manway.twin.twin import Twin

    if not DEFAULT_CHECKPOINT.exists():
        raise NotFoundError(f"no checkpoint at {DEFAULT_CHECKPOINT}; run `manway train pose`")
    n = 30 if getattr(args, "scenes", None) is None else int(args.scenes)
    seed0 = int(getattr(args, "seed", 0) or 0)
    out = getattr(args, "out", None)  # a figure only where asked for: never into the tree by default
    fig_path = getattr(args, "figure", None) or (str(Path(out) / "perception_icp.png") if out else None)
    net = default_network()
    twin = Twin()
    errs = {m: ([], []) for m in ("dope", "icp", "hybrid")}
    succ = {m: 0 for m in errs}
    found = {m: 0 for m in errs}
    lat = []
    # warm-up: model sampling and the first network call are not per-frame costs
    perception_view(twin, seed0)
    estimate_compartment_pose(twin.render_rgbd(), "hybrid", model=twin.model, net=net)
    for i in range(n):
        perception_view(twin, seed0 + i)
        frame = twin.render_rgbd()
        gt = twin.compartment_transform()
        for m in ("dope", "icp", "hybrid"):
            est = estimate_compartment_pose(frame, m, model=twin.model, net=net)
            if m == "hybrid":
                lat.append(est.timing_ms["total"])
                if fig_path and i == 0 and est.candidate is not None and est.dope_candidate is not None:
                    figure_fig8(fig_path, frame, est, twin.model)
            if est.candidate is None:
                et = ea = float("nan")
            else:
                et = float(np.linalg.norm(est.candidate[:3, 3] - gt[:3, 3]))
                ea = rotation_angle_deg(est.candidate[:3, :3], gt[:3, :3])
            errs[m][0].append(et)
            errs[m][1].append(ea)
            found[m] += int(est.found)
            succ[m] += int(est.found and et <= SUCCESS_M and ea <= SUCCESS_DEG)
        h = errs["hybrid"]
        print(f"bench perception: scene {i + 1}/{n} seed {seed0 + i}: dope {errs['dope'][0][-1]:.3f} m "
              f"{errs['dope'][1][-1]:.2f} deg, hybrid {h[0][-1] * 1000:.1f} mm {h[1][-1]:.3f} deg, "
              f"{lat[-1]:.0f} ms", file=sys.stderr, flush=True)
    twin.close()
    return {
        "scenes": n,
        "methods": {m: {"translation_m": _stats(errs[m][0]), "orientation_deg": _stats(errs[m][1]),
                        "successes": succ[m]} for m in errs},
        "hybrid_latency_ms": {"median": round(float(np.median(lat)), 1), "max": round(float(np.max(lat)), 1)},
        "found": found,
        "no_candidate": {m: int(np.sum(~np.isfinite(errs[m][0]))) for m in errs},
        "seeds": [seed0, seed0 + n - 1],
        "figure": None if fig_path is None else str(fig_path),
        "machine": f"{platform.machine()} CPU, {__import__('os').cpu_count()} cores",
    }
