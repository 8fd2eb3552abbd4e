"""Figures of the passage study (like the paper's Figs. 10-13), written as PNGs with matplotlib."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from manway.twin import constants as c


def _figure(**kw):
    """A figure of its own (matplotlib's object API, drawn by Agg when saved): no pyplot
    state, so figures may be drawn from any thread at once."""
    from matplotlib.figure import Figure

    return Figure(**kw)


def _manway(ax, view: str) -> None:
    r, (x0, y0, z0) = c.MANWAY_DIAMETER_M / 2, c.MANWAY_CENTER_C
    t = np.linspace(0, 2 * np.pi, 100)
    if view == "front":  # y-z, looking along +x
        ax.plot(y0 + r * np.cos(t), z0 + r * np.sin(t), color="tab:orange", lw=2, label="man-way rim")
        ax.plot([y0], [z0], "o", color="limegreen", ms=10, mec="k", label="waypoint")
    else:  # top (x-y) or side (x-z): the wall as a band, the opening as a gap
        lo, hi = (y0 - r, y0 + r) if view == "top" else (z0 - r, z0 + r)
        span = (-0.9, 0.9) if view == "top" else (0.0, 1.9)
        for a, b in ((span[0], lo), (hi, span[1])):
            ax.fill_between([0.0, c.WALL_THICKNESS_M], [a, a], [b, b], color="0.7")
        ax.plot([x0], [y0 if view == "top" else z0], "o", color="limegreen", ms=10, mec="k", label="waypoint")


def trajectories(paths: dict[str, list[np.ndarray]], targets: np.ndarray, out: Path) -> Path:
    """TCP paths (lists of (K, 3) [m] in C) per method, in top, side and front views."""
    fig = _figure(figsize=(15, 5))
    axes = fig.subplots(1, 3)
    views = (("top", 0, 1, "x [m]", "y [m]"), ("side", 0, 2, "x [m]", "z [m]"), ("front", 1, 2, "y [m]", "z [m]"))
    colors = {"passage_dagger": "tab:green", "ppo_waypoint": "tab:red", "ppo_no_waypoint": "tab:blue"}
    for ax, (view, i, j, xl, yl) in zip(axes, views, strict=True):
        _manway(ax, view)
        for name, ps_ in paths.items():
            for k, p in enumerate(ps_):
                ax.plot(p[:, i], p[:, j], color=colors.get(name, "tab:gray"), lw=1.2, alpha=0.8,
                        label=name.replace("_", " ") if k == 0 else None)
                ax.plot(p[0, i], p[0, j], "s", color="k", ms=4)
        ax.plot(targets[:, i], targets[:, j], "x", color="k", ms=7, label="targets")
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        lims = {"top": ((-0.35, 0.6), (-0.45, 0.45)), "side": ((-0.35, 0.6), (0.6, 1.5)),
                "front": ((-0.3, 0.3), (0.7, 1.45))}[view]
        ax.set_xlim(*lims[0])
        ax.set_ylim(*lims[1])
        ax.set_aspect("equal")
        ax.set_title(f"{view} view (compartment frame)")
    axes[0].legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out


def reward_curves(logs: dict[str, tuple[Path, int]], out: Path) -> Path:
    """Mean episode return, waypoint / collision rates and success against training
    frames; ``logs`` maps a run's name to its CSV and the frame count it started from.
    The success panel also marks the deterministic evaluations on held-out targets that a
    run's JSON record holds (``evaluations``)."""
    fig = _figure(figsize=(16, 4.5))
    a1, a2, a3 = fig.subplots(1, 3)
    for k, (name, (path, offset)) in enumerate(logs.items()):
        if not Path(path).exists():
            continue
        with open(path) as f:
            rows = list(csv.DictReader(f))
        s = (np.array([float(r["steps"]) for r in rows]) + offset) / 1e6
        col = f"C{k}"
        a1.plot(s, [float(r["mean_return"]) for r in rows], color=col, label=name)
        a2.plot(s, [float(r["waypoint_rate"]) for r in rows], color=col, label=f"{name}: waypoint passed")
        a2.plot(s, [float(r["collision_rate"]) for r in rows], ":", color=col, alpha=0.7,
                label=f"{name}: collided")
        a3.plot(s, [float(r["success_rate"]) for r in rows], color=col, alpha=0.5, lw=0.8,
                label=f"{name}: training episodes")
        meta = Path(path).with_name(f"{name}.json")
        evals = json.loads(meta.read_text()).get("evaluations") or [] if meta.exists() else []
        if evals:
            a3.plot([(e["steps"] + offset) / 1e6 for e in evals], [e["success_rate"] for e in evals], "o-",
                    color=col, ms=3, lw=1.5, label=f"{name}: deterministic, 64 held-out targets")
    a1.set_xlabel("training frames [M]")
    a1.set_ylabel("mean accumulated reward per episode")
    a1.legend(fontsize=8)
    a2.set_xlabel("training frames [M]")
    a2.set_ylabel("fraction of episodes")
    a2.legend(fontsize=7)
    a3.set_xlabel("training frames [M]")
    a3.set_ylabel("reached the target (within 10 mm, no collision)")
    a3.legend(fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out


def success_bars(rates: dict[str, float], out: Path, counts: dict[str, int] | None = None) -> Path:
    """Success rate per method (bar chart, like the paper's Fig. 13); ``counts``: targets each."""
    fig = _figure(figsize=(9, 4))
    ax = fig.subplots()
    names = list(rates)
    ax.bar(range(len(names)), [100 * rates[n] for n in names], color="tab:cyan", edgecolor="k")
    for i, n in enumerate(names):
        ax.text(i, 100 * rates[n] + 1.5, f"{100 * rates[n]:.0f} %", ha="center", fontsize=9)
    labels = [n.replace("_", "\n") + (f"\n(n={counts[n]})" if counts else "") for n in names]
    ax.set_xticks(range(len(names)), labels, fontsize=8)
    ax.set_ylabel("success rate [%]")
    ax.set_ylim(0, 110)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out


def success_vs_time(curves: dict[str, dict], out: Path, title: str = "") -> Path:
    """The paper's Fig. 13 extended: for each method the share of targets solved (verified)
    within a planning time t [s] (a step curve over the solved targets' times) and, as
    markers, the measured success at each budget. ``curves[name]``: ``times_s`` (the solved
    targets' planning times), ``targets`` (how many were tried), ``budgets`` ({budget_s:
    success rate}, optional), ``ls`` (line style, optional)."""
    fig = _figure(figsize=(9, 5.5))
    ax = fig.subplots()
    for k, (name, cv) in enumerate(curves.items()):
        col = f"C{k % 10}"
        t = np.sort(np.asarray(cv.get("times_s", []), float))
        n = max(1, int(cv["targets"]))
        xs = np.concatenate([[1e-3], t, [60.0]])
        ys = np.concatenate([[0.0], np.arange(1, len(t) + 1) / n, [len(t) / n]]) * 100
        ax.step(xs, ys, where="post", color=col, ls=cv.get("ls", "-"), lw=1.6, label=f"{name} (n={n})")
        for b, rate in (cv.get("budgets") or {}).items():
            ax.plot([float(b)], [100 * rate], "o", color=col, ms=6, mec="k")
    ax.set_xscale("log")
    ax.set_xlim(3e-3, 60)
    ax.set_ylim(-2, 104)
    ax.set_xlabel("planning time t [s of CPU] (log)")
    ax.set_ylabel("targets solved and verified within t [%]")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title(title or "Success against planning time (Fig. 13 extended); dots: measured at each budget")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out
