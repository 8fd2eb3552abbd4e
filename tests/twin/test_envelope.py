"""The arm's collision capsules enclose the maker's link surfaces (reference meshes)."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from manway.twin.model import load_model

REF = Path(__file__).resolve().parents[3] / "shared/assets/doosan-m1013/m1013.xml"
REF_TO_PROJECT = {"world": "arm_base"}


def sample_surface(model, geom, n, rng):
    mid = model.geom_dataid[geom]
    v = model.mesh_vert[model.mesh_vertadr[mid] : model.mesh_vertadr[mid] + model.mesh_vertnum[mid]]
    f = model.mesh_face[model.mesh_faceadr[mid] : model.mesh_faceadr[mid] + model.mesh_facenum[mid]]
    tri = v[f].astype(float)
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1) / 2
    idx = rng.choice(len(tri), n, p=area / area.sum())
    a, b = rng.random((2, n, 1))
    flip = (a + b) > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    t = tri[idx]
    pts = t[:, 0] + a * (t[:, 1] - t[:, 0]) + b * (t[:, 2] - t[:, 0])
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[geom])
    pts = np.concatenate([pts, v.astype(float)])  # every vertex too
    return pts @ rot.reshape(3, 3).T + model.geom_pos[geom]


def depth_inside(model, geoms, pts):
    """Largest inward depth [m] of each point over the given capsules/boxes (negative: outside)."""
    best = np.full(len(pts), -np.inf)
    for g in geoms:
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        local = (pts - model.geom_pos[g]) @ rot.reshape(3, 3)
        size = model.geom_size[g]
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            z = np.clip(local[:, 2], -size[1], size[1])
            d = size[0] - np.linalg.norm(local - np.stack([0 * z, 0 * z, z], 1), axis=1)
        elif model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            d = np.min(size[:3] - np.abs(local), axis=1)
        else:
            continue
        best = np.maximum(best, d)
    return best


@pytest.mark.skipif(not REF.exists(), reason="reference meshes not beside the project")
def test_collision_capsules_enclose_every_reference_surface_point():
    ref = mujoco.MjModel.from_xml_path(str(REF))
    ours = load_model()
    rng = np.random.default_rng(0)
    report = []
    for g in range(ref.ngeom):
        body = ref.body(ref.geom_bodyid[g]).name
        body = REF_TO_PROJECT.get(body, body)
        pts = sample_surface(ref, g, 20000, rng)
        b = ours.body(body).id
        geoms = [k for k in range(ours.ngeom) if ours.geom_bodyid[k] == b and ours.geom_contype[k]]
        depth = depth_inside(ours, geoms, pts)
        report.append((ref.mesh(ref.geom_dataid[g]).name, float(depth.min()), float(depth.max())))
        assert depth.min() > 0, f"{body}: a surface point lies {-depth.min() * 1000:.2f} mm outside"
    print("\nmesh: smallest / largest margin to the capsule surface [mm]")
    for name, lo, hi in report:
        print(f"  {name}: {lo * 1000:.2f} / {hi * 1000:.2f}")
