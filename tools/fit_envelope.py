"""Fit enclosing capsules to the reference M1013 link meshes (development tool).

Reads the arm maker's reference model from ``../shared/assets/doosan-m1013`` (never
committed here) and prints, per mesh, the smallest capsule found that encloses every
vertex plus a margin, in the link's modified-DH frame (which coincides with the
reference body frame). The numbers printed are pasted into ``twin/assets/robot.xml``;
``tests/twin/test_envelope.py`` checks that the committed capsules still enclose the
reference surfaces.

Usage: python tools/fit_envelope.py [--margin 0.004]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import mujoco
import numpy as np

REF = Path(__file__).resolve().parents[2] / "shared/assets/doosan-m1013/m1013.xml"


def mesh_points(model: mujoco.MjModel) -> dict[str, tuple[str, np.ndarray]]:
    """Vertices of every mesh geom in its body frame, keyed by mesh name."""
    out = {}
    for g in range(model.ngeom):
        mid = model.geom_dataid[g]
        adr, num = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        v = model.mesh_vert[adr : adr + num].astype(float)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        pts = v @ rot.reshape(3, 3).T + model.geom_pos[g]
        out[model.mesh(mid).name] = (model.body(model.geom_bodyid[g]).name, pts)
    return out


def fit_capsule(pts: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Smallest-volume capsule over a few candidate axes: (p0, p1, radius, volume) [m]."""
    centred = pts - pts.mean(0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    axes = list(vt) + list(np.eye(3))
    best = None
    for axis in axes:
        axis = axis / np.linalg.norm(axis)
        basis = np.linalg.svd(np.eye(3) - np.outer(axis, axis))[0][:, :2]
        proj = pts @ basis
        # centre of the perpendicular cross-section: iterate towards the min enclosing circle
        c = (proj.min(0) + proj.max(0)) / 2
        for _ in range(200):
            d = np.linalg.norm(proj - c, axis=1)
            far = proj[np.argmax(d)]
            c = c + 0.02 * (far - c)
        rho = np.linalg.norm(proj - c, axis=1)
        t = pts @ axis
        origin = basis @ c
        for r in np.linspace(rho.max(), rho.max() + 0.15, 151):
            s = np.sqrt(np.maximum(r * r - rho * rho, 0.0))
            # a point is covered when the segment reaches within s of its axial coordinate
            t0, t1 = (t + s).min(), (t - s).max()
            if t0 > t1:  # a sphere suffices
                t0 = t1 = (t0 + t1) / 2
            rr = r + margin
            vol = np.pi * rr * rr * (t1 - t0) + 4 / 3 * np.pi * rr**3
            if best is None or vol < best[3]:
                best = (origin + t0 * axis, origin + t1 * axis, rr, vol)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--margin", type=float, default=0.004, help="added radius [m]")
    args = ap.parse_args()
    model = mujoco.MjModel.from_xml_path(str(REF))
    for name, (body, pts) in mesh_points(model).items():
        p0, p1, r, vol = fit_capsule(pts, args.margin)
        f = " ".join(f"{x:.4f}" for x in (*p0, *p1))
        print(f'{body:7s} {name}: <geom class="collision" fromto="{f}" size="{r:.4f}"/>'
              f"  <!-- volume {vol * 1e3:.2f} L -->")


if __name__ == "__main__":
    main()
