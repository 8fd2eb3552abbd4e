"""``manway site check FILE``: validate a site file, build its twin, render an overview, and
say per man-way what the robot has to work with.

For every man-way (its twin built with C at that man-way, :func:`twin.plant.site_scene_path`):
its diameter and wall, the segment's clearance through it, its seat's distance behind the
wall and from the opening's centre, the base poses on the floor whose arm reaches the
seat (closed form, :func:`twin.site.reachable_base_poses`), and the full IRM search
(:func:`planning.irm.irm_search`: collision-free base poses, b_opt, its time), and whether
the committed passage policy covers it (:func:`planning.coverage.uncovered`). A man-way
with no collision-free base pose is a problem: the check fails.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def check_site(name_or_path: str, out: str | None = None, irm: bool = True, workdir: Path | None = None) -> dict:
    """Check the site (a path or a shipped site's name); ``out``: write the overview PNG
    there. Returns the summary (``ok`` False when a man-way has no base pose to work from).
    Raises :class:`twin.site.SiteError` (every problem of the file) when it is not valid."""
    from manway.planning.coverage import uncovered
    from manway.planning.irm import irm_search, target_in_compartment
    from manway.twin.errors import InvalidInputError, PlanningError
    from manway.twin.overview import render_twin_overview
    from manway.twin.plant import site_scene_path
    from manway.twin.site import load_site, reachable_base_poses
    from manway.twin.twin import Twin

    if out is not None and Path(out).suffix.lower() != ".png":
        raise InvalidInputError(f"--out is the overview image: a file name ending in .png, got {str(out)!r}")
    site = load_site(name_or_path)
    seg = site.segments
    diag = float(np.hypot(seg.size_m[0], seg.size_m[1]))
    rows, problems = [], []
    for m in site.manways:
        k = site.job.seat if m.id == site.job.manway else 0
        seat = m.nozzle.seats[k]
        sx, sy, sz = seat.face_center_m
        row = {"manway": m.id, "job": m.id == site.job.manway, "chamber": m.chamber,
               "diameter_m": m.diameter_m, "wall_thickness_m": m.wall_thickness_m,
               "centre_m": list(m.center_m),
               "segment_clearance_m": round(m.diameter_m - diag, 4),
               "seat": k, "seat_behind_wall_m": round(sx, 4),
               "seat_from_axis_m": {"along_wall": round(sy - m.center_m[0], 4), "below": round(m.center_m[1] - sz, 4)},
               "reachable_base_poses": reachable_base_poses(site.floor, seat, seg.size_m[2], m),
               "policy_covers": not uncovered(site, m.id), "policy_gaps": uncovered(site, m.id)}
        twin = Twin(site_scene_path(site, m.id, workdir=workdir), site=site)
        try:
            if irm:
                try:
                    res = irm_search(twin.checker, target_in_compartment(twin))
                    x, y, yaw = res.b_opt
                    row["irm"] = {"feasible_poses": res.stats.feasible_poses, "poses": res.stats.poses_evaluated,
                                  "best_count": res.stats.best_count, "seconds": res.stats.seconds,
                                  "b_opt_c": [round(float(x), 4), round(float(y), 4),
                                              round(float(np.rad2deg(yaw)), 2)]}
                except PlanningError as e:
                    row["irm"] = {"feasible_poses": 0, "error": str(e)}
                    problems.append(f"man-way {m.id!r}: {e}")
            if out and m.id == site.job.manway:
                render_twin_overview(twin, Path(out))
        finally:
            twin.close()
        rows.append(row)
    return {"ok": not problems, "site": site.name, "file": site.path, "sha256": site.sha256,
            "job": {"manway": site.job.manway, "seat": site.job.seat}, "divider": site.divider is not None,
            "manways": rows, "problems": problems, "overview": out}


def print_summary(summary: dict, stream=None) -> None:
    """The summary in lines, one block per man-way, on ``stream`` (None: standard output at
    the time of the call, not the one at import)."""
    w = (sys.stdout if stream is None else stream).write
    w(f"site {summary['site']} ({summary['file']}, sha256 {summary['sha256'][:12]}): "
      f"{len(summary['manways'])} man-way(s), divider {'yes' if summary['divider'] else 'no'}, "
      f"job at {summary['job']['manway']!r}\n")
    for r in summary["manways"]:
        irm = r.get("irm", {})
        w(f"  {r['manway']}{' (job)' if r['job'] else ''}: Ø{r['diameter_m']:.3f} m in a {r['wall_thickness_m']:.3f} m "
          f"wall, the segment clears by {r['segment_clearance_m'] * 1000:.0f} mm; seat {r['seat']} "
          f"{r['seat_behind_wall_m']:.3f} m behind the wall, {r['seat_from_axis_m']['along_wall']:+.3f} m along and "
          f"{r['seat_from_axis_m']['below']:.3f} m below the opening's centre\n")
        line = f"      base poses reaching the seat: {r['reachable_base_poses']} (closed form, on the floor)"
        if "feasible_poses" in irm and "error" not in irm:
            b = irm["b_opt_c"]
            line += (f"; collision-free (IRM): {irm['feasible_poses']} of {irm['poses']}, b_opt ({b[0]:.3f} m, "
                     f"{b[1]:.3f} m, {b[2]:.1f} deg) in C, {irm['seconds']:.2f} s")
        elif "error" in irm:
            line += f"; IRM: {irm['error']}"
        w(line + "\n")
        w("      committed policy: " + ("covers it" if r["policy_covers"] else "does not cover it: "
                                           + "; ".join(r["policy_gaps"])) + "\n")
    for p in summary["problems"]:
        w(f"  problem: {p}\n")
    if summary.get("overview"):
        w(f"  overview: {summary['overview']}\n")
    w("ok\n" if summary["ok"] else "FAILED\n")
