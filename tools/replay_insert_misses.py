"""Replay seed 74800's two insert-bench misses (``docs/insert_bench_seed74800.json``, the
bench as it was then: one generator for the whole table, scored at INSERT's end) with that
run's own draws, and seat every target of the two cells with ATTACH as the task runs it
(:class:`manway.bench.insert_bench.Seater`).

That run drew its targets, then 3 normals per target for its localisation, cell after cell
(design, Ø0.40, Ø0.50, Ø0.36); none was refused and only Ø0.40's 20 mm-left cell re-placed
4 targets for clearance, once each (2 x 3 normals more). So Ø0.40 +20 mm along (cell 14)
starts after 14 x 8 draws, Ø0.50 +10 mm left (cell 27) after 27 x 8 + 8.

    MUJOCO_GL=egl python tools/replay_insert_misses.py --out docs/insert_bench_seed74800_misses.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

CELLS = (("manway_0.40", 0.40, (0.02, 0.0, 0.0), 14 * 8), ("manway_0.50", 0.50, (0.0, 0.01, 0.0), 27 * 8 + 8))


def replay() -> list[dict]:
    from manway.bench import insert_bench as ib
    from manway.planning import passage as ps
    from manway.planning.passage_motion import PLAN_TOL_DEG, PLAN_TOL_M, plan_passage_motion
    from manway.server.task.localise import FIXES
    from manway.server.task.phases.insert import Policy
    from manway.twin import constants as c
    from manway.twin.plant import scene_path
    from manway.twin.transforms import planar, planar_of

    planner = Policy().planner
    sigma = np.array([0.005, 0.005, np.radians(0.2)]) / np.sqrt(FIXES)
    out = []
    for geom, d, off, skip in CELLS:
        rng = np.random.default_rng(74800)
        targets = ps.sample_targets(rng, 8)
        rng.normal(0.0, 1.0, (skip, 3))
        plant = ib.plant_for(d)
        seater = ib.Seater(scene_path(manway_diameter_m=d), plant)
        true_c = planar_of(planar(*ps.BASE_POSE_C) @ planar(off[0], off[1], np.radians(off[2])))
        try:
            for k, t in enumerate(targets):
                est = true_c + rng.normal(0.0, 1.0, 3) * sigma
                ck = ib._checker(c.SCENE_XML, ib._world(est), 0.01)
                ck.apply_plant(plant)
                planner.set_base(est)
                planner.set_plant(plant)
                try:
                    mo = plan_passage_motion(planner, ck, t, accept_m=PLAN_TOL_M, accept_deg=PLAN_TOL_DEG)
                finally:
                    planner.set_base(ps.BASE_POSE_C)
                    planner.set_plant(None)
                q = mo.trajectory.qs[-1]
                planned = np.linalg.norm(ps.PassageScene.nominal(tuple(est)).points_and_tool_c(q[None])[0][0, 2] - t)
                end = np.linalg.norm(ps.PassageScene.nominal(tuple(true_c)).points_and_tool_c(q[None])[0][0, 2] - t)
                loc = est - true_c
                r = seater.seat(q, true_c, t, 1000 + k)
                out.append({"cell": geom, "off": list(off), "k": k, "method": mo.method_used,
                            "plan_err_mm": round(planned * 1000, 2),
                            "loc_err_mm_deg": [round(loc[0] * 1000, 2), round(loc[1] * 1000, 2),
                                               round(float(np.degrees(loc[2])), 3)],
                            "insert_end_true_mm": round(end * 1000, 2),
                            "twin_insert_end_mm": round(r["insert_end_m"] * 1000, 2), "seated": r["seated"],
                            "seated_mm": None if r["error_m"] is None else round(r["error_m"] * 1000, 2),
                            "seated_deg": None if r["error_deg"] is None else round(r["error_deg"], 3),
                            "refused": r["refused"]})
                print(json.dumps(out[-1]), flush=True)
        finally:
            seater.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path)
    a = ap.parse_args()
    cells = replay()
    misses = [r for r in cells if r["insert_end_true_mm"] > 3.0]
    a.out.write_text(json.dumps({
        "what": "seed 74800's two INSERT-end misses replayed with that run's own draws "
                "(tools/replay_insert_misses.py), every target of the two cells then seated by ATTACH as the task "
                "runs it "
                "(manway.bench.insert_bench.Seater, ATTACH's own 40 fixes alone)",
        "seed": 74800, "misses": misses, "cells": cells,
        "seated_mm_max": max(r["seated_mm"] for r in cells if r["seated_mm"] is not None),
        "seated": sum(r["seated"] for r in cells), "targets": len(cells)}, indent=1))


if __name__ == "__main__":
    main()
