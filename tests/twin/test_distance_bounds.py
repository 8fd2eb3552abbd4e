"""The bounds of twin/distance_bounds.py are never above MuJoCo's own distance, and tight where
they claim to be."""

import mujoco
import numpy as np
import pytest

from manway.twin import distance_bounds as db
from manway.twin.path_geometry import _box_cover

XML = """<mujoco><worldbody>
  <geom name="floor" type="plane" size="5 5 0.1"/>
  <body name="a" mocap="true"><geom name="box_a" type="box" size="0.1 0.1 0.1"/></body>
  <body name="b" mocap="true"><geom name="box_b" type="box" size="0.1 0.1 0.1"/></body>
  <body name="c" mocap="true"><geom name="capsule" type="capsule" size="0.05 0.1"/></body>
  <body name="d" mocap="true"><geom name="cylinder" type="cylinder" size="0.05 0.1"/></body>
  <body name="e" mocap="true"><geom name="capsule_b" type="capsule" size="0.05 0.1"/></body>
  <body name="f" mocap="true"><geom name="sphere" type="sphere" size="0.05"/></body>
</worldbody></mujoco>"""


@pytest.fixture(scope="module")
def scene():
    m = mujoco.MjModel.from_xml_string(XML)
    m.geom_rbound[:] = 10.0  # sizes are set below; no early out by a stale bounding sphere
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)  # the floor's frame
    return m, d


def _place(m, d, name, rng, size, spread=0.3):
    g = m.geom(name).id
    m.geom_size[g] = size
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    d.geom_xpos[g] = rng.uniform(-spread, spread, 3) + [0, 0, 1.0]
    d.geom_xmat[g] = mat
    return g, d.geom_xpos[g].copy(), mat.reshape(3, 3)


def _exact(m, d, a, b):
    return mujoco.mj_geomDistance(m, d, a, b, 5.0, None)


def test_box_bounds_are_never_above_the_distance(scene):
    m, d = scene
    rng = np.random.default_rng(0)
    rows = []
    for _ in range(400):
        a, pa, ra = _place(m, d, "box_a", rng, rng.uniform(0.01, 0.2, 3))
        b, pb, rb = _place(m, d, "box_b", rng, rng.uniform(0.01, 0.2, 3))
        c, pc, rc = _place(m, d, "capsule", rng, [rng.uniform(0.01, 0.1), rng.uniform(0.0, 0.2), 0])
        rows.append((_exact(m, d, a, b), pa, ra, m.geom_size[a].copy(), pb, rb, m.geom_size[b].copy(),
                     _exact(m, d, c, b), pc, rc, m.geom_size[c].copy()))
    true_bb = np.array([r[0] for r in rows])
    gap = db.box_box(*(np.array([r[k] for r in rows]) for k in range(1, 7)))
    assert np.all(gap <= true_bb + 1e-7)
    assert np.mean(true_bb - gap < 1e-4) > 0.3  # exact where a face or two edges are nearest
    assert (true_bb < 0).mean() > 0.1  # overlaps were drawn too
    # the point-box distance against MuJoCo's sphere-box distance: exact
    true_cb = np.array([r[7] for r in rows])
    for r, t in zip(rows, true_cb, strict=True):
        centres, rho = db.cover(db.CAPSULE, r[10])
        pts = r[8] + centres @ r[9].T
        bound = db.point_box(pts, np.repeat(r[4][None], len(pts), 0), np.repeat(r[5][None], len(pts), 0),
                             np.repeat(r[6][None], len(pts), 0)).min() - rho
        assert bound <= max(t, 0.0) + 1e-7
        assert t <= 0 or t - bound < rho - r[10][0] + 1e-7  # no looser than the cover's excess


def test_segment_distance_is_the_capsules_distance(scene):
    m, d = scene
    rng = np.random.default_rng(1)
    got, want = [], []
    for _ in range(300):
        a, pa, ra = _place(m, d, "capsule", rng, [rng.uniform(0.01, 0.06), rng.uniform(0.0, 0.2), 0])
        b, pb, rb = _place(m, d, "capsule_b", rng, [rng.uniform(0.01, 0.06), rng.uniform(0.0, 0.2), 0])
        t = _exact(m, d, a, b)
        if t < 0:
            continue
        seg = db.segment_segment(pa[None], ra[None, :, 2], m.geom_size[a, 1:2], pb[None], rb[None, :, 2],
                                 m.geom_size[b, 1:2])[0]
        got.append(seg - m.geom_size[a, 0] - m.geom_size[b, 0])
        want.append(t)
    np.testing.assert_allclose(got, want, atol=1e-6)
    assert len(got) > 100


@pytest.mark.parametrize("name, size", [("box_a", [0.05, 0.1, 0.2]), ("capsule", [0.05, 0.15, 0]),
                                        ("cylinder", [0.05, 0.15, 0]), ("sphere", [0.07, 0, 0])])
def test_half_space_is_the_distance_to_the_floor(scene, name, size):
    m, d = scene
    rng = np.random.default_rng(2)
    floor = m.geom("floor").id
    for _ in range(50):
        g, p, r = _place(m, d, name, rng, size, spread=0.2)
        d.geom_xpos[g][2] = rng.uniform(-0.1, 0.4)
        t = _exact(m, d, g, floor)
        got = db.half_space(d.geom_xpos[g][None], r[None], np.array([m.geom_type[g]]), m.geom_size[g][None],
                            np.array([1.0]), np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]))[0]
        assert got == pytest.approx(t, abs=1e-6)


@pytest.mark.parametrize("gtype, size", [(db.CAPSULE, [0.07, 0.18, 0]), (db.CYLINDER, [0.012, 0.01, 0]),
                                         (db.BOX, [0.125, 0.09, 0.015]), (db.BOX, [0.05, 0.05, 0.045])])
def test_covers_hold_their_geom(gtype, size):
    rng = np.random.default_rng(3)
    size = np.array(size, float)
    centres, rho = _box_cover(size) if gtype == db.BOX else db.cover(gtype, size)
    pts = rng.uniform(-1, 1, (20000, 3))
    if gtype == db.BOX:
        pts *= size
    else:  # points of the solid: within r of the axis, and of the segment's ends on a capsule's caps
        r, h = size[0], size[1]
        pts *= [r, r, h + (r if gtype == db.CAPSULE else 0.0)]
        beyond = np.maximum(np.abs(pts[:, 2]) - h, 0.0)
        pts = pts[pts[:, 0] ** 2 + pts[:, 1] ** 2 + beyond ** 2 <= r * r]
    near = np.linalg.norm(pts[:, None, :] - centres[None], axis=2).min(axis=1)
    assert near.max() <= rho + 1e-12
    assert len(pts) > 5000


def test_bounding_radius_follows_the_size():
    t = np.array([db.SPHERE, db.CAPSULE, db.CYLINDER, db.BOX, db.PLANE])
    s = np.array([[0.1, 0, 0], [0.1, 0.2, 0], [0.3, 0.4, 0], [1.0, 2.0, 2.0], [1, 1, 1]])
    np.testing.assert_allclose(db.bounding_radius(t, s, np.zeros(5)), [0.1, 0.3, 0.5, 3.0, np.inf])


def test_segment_box_is_the_distance():
    """Exact: against a fine sampling of the segment (from above, by at most the grid's step)
    and against MuJoCo's distance from a capsule of radius r (its value plus r)."""
    rng = np.random.default_rng(4)
    m = 300
    centre = rng.uniform(-0.5, 0.5, (m, 3))
    axis = rng.normal(size=(m, 3))
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    axis[:20] = np.eye(3)[rng.integers(0, 3, 20)]  # along a box axis: coordinates that never cross a face
    h = rng.uniform(0.0, 0.3, m)
    rot = np.linalg.qr(rng.normal(size=(m, 3, 3)))[0]
    rot[:40] = np.eye(3)
    half = rng.uniform(0.01, 0.2, (m, 3))
    pos = np.zeros((m, 3))
    got = db.segment_box(centre, axis, h, pos, rot, half)
    t = np.linspace(-1.0, 1.0, 4001)
    brute = np.array([db.point_box(centre[i] + (t * h[i])[:, None] * axis[i], np.zeros((len(t), 3)),
                                   np.repeat(rot[i][None], len(t), 0), np.repeat(half[i][None], len(t), 0)).min()
                      for i in range(m)])
    assert np.all(got <= brute + 1e-12)
    assert np.all(brute - got <= h / 2000 + 1e-12)  # within the sampling's half step
    assert (got == 0).mean() > 0.01  # some meet their box


def test_segment_box_plus_the_radius_is_mujocos_capsule_box_distance(scene):
    m, d = scene
    rng = np.random.default_rng(6)
    for _ in range(200):
        c, pc, rc = _place(m, d, "capsule", rng, [rng.uniform(0.01, 0.06), rng.uniform(0.0, 0.2), 0])
        b, pb, rb = _place(m, d, "box_b", rng, rng.uniform(0.01, 0.2, 3))
        t = _exact(m, d, c, b)
        seg = db.segment_box(pc[None], rc[None, :, 2], m.geom_size[c, 1:2], pb[None], rb[None], m.geom_size[b][None])
        if t > 0:
            assert seg[0] - m.geom_size[c, 0] == pytest.approx(t, abs=1e-6)
        else:
            assert seg[0] - m.geom_size[c, 0] <= 1e-9
