"""The shift benchmark's figure (cf. the paper's Fig. 8): one session the gate refused and
one it recovered, from the benchmark's own records: the colour image of the first view, and
the depth cloud seen from above with the model where each estimate put it."""

from __future__ import annotations

from pathlib import Path


def _model_top(ax, t, colour, label):
    from manway.perception import wallfit

    pts = wallfit.envelope_points(0.05)
    w = pts @ t[:3, :3].T + t[:3, 3]
    ax.plot(w[:, 0], w[:, 1], ".", ms=2, color=colour, label=label)


def _top(ax, frame, est, truth, title):
    pts = frame.point_cloud("world", stride=6)
    pts = pts[pts[:, 2] > 0.08]
    ax.plot(pts[:, 0], pts[:, 1], ".", ms=0.6, color="0.55")
    _model_top(ax, truth, "tab:blue", "truth")
    if est is not None and est.candidate is not None:
        _model_top(ax, est.candidate, "tab:green" if est.found else "tab:red",
                   "accepted pose" if est.found else "refused candidate")
    cam = frame.t_world_depth[:3, 3]
    ax.plot(*cam[:2], "k^", ms=8, label="camera")
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="best")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title, fontsize=9)


def _image(ax, frame, est, title):
    ax.imshow(frame.color)
    ax.set_axis_off()
    why = est.checks.get("gate", {}).get("reasons", []) if est is not None else []
    if est is not None and not why and not est.found:
        why = [est.reason]
    verdict = "accepted" if est is not None and est.found else "refused"
    text = "; ".join(why)
    ax.set_title(f"{title}: {verdict}" + (f"\n{text[:100]}" + (f"\n{text[100:200]}" if len(text) > 100 else "")
                                          if why else ""), fontsize=8)


def figure_sessions(path, recs: list[dict], model) -> Path | None:
    """Write the figure to ``path``: the first refused session, and the first whose first
    frame was refused and that then confirmed a correct pose. None if neither exists."""
    from matplotlib.figure import Figure

    refused = next((r for r in recs if not r["found"] and r["_session"].first_frame is not None), None)
    recovered = next((r for r in recs if r["found"] and r.get("correct") and not r.get("single", {}).get("found")
                      and r["_session"].final_frame is not None), None)
    if refused is None and recovered is None:
        return None
    fig = Figure(figsize=(17, 9.5))  # its own figure: no pyplot state
    axes = fig.subplots(2, 3)
    for row, rec in enumerate((refused, recovered)):
        if rec is None:
            for a in axes[row]:
                a.set_axis_off()
            continue
        sess, truth = rec["_session"], rec["_truth"]
        label = f"{rec['condition']} (seed {rec['seed']})"
        _image(axes[row, 0], sess.first_frame, sess.first, f"{label}, first view")
        _top(axes[row, 1], sess.first_frame, sess.first, truth, "first view, from above")
        if rec["found"]:
            err = f"{rec['err_m'] * 1000:.1f} mm / {rec['err_deg']:.2f} deg"
            _top(axes[row, 2], sess.final_frame, sess.estimate, truth,
                 f"confirmed after {' -> '.join(sess.views) or 'more frames'}: {err}")
        else:
            axes[row, 2].set_axis_off()
            axes[row, 2].text(0.0, 0.5, "\n".join(line[:90] for line in sess.log[-10:]), fontsize=7,
                              family="monospace", va="center")
            axes[row, 2].set_title("what the session did", fontsize=9)
    fig.suptitle("Perception under shift (cf. paper Fig. 8): a refused session (top) and a recovered one (bottom)")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    return path
