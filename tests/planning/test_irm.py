"""Inverse-reachability base placement against the real collision checker and the twin."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from manway.planning.ik import solve_ik
from manway.planning.irm import (
    BaseGrid,
    base_in_compartment,
    exhaustive_masks,
    irm_search,
    reachable_poses,
    save_heatmap_png,
    score_pose,
    target_in_compartment,
    world_base_pose,
)
from manway.twin.errors import InvalidInputError, PlanningError
from manway.twin.transforms import planar


@pytest.fixture
def target_c(twin):
    return target_in_compartment(twin)


def test_unreachable_pose_scores_zero(twin, target_c):
    # 1.6 m before the wall the seat is beyond the arm's reach
    n, q = score_pose(twin.checker, target_c, [-1.6, 0.0, 0.0])
    assert n == 0 and len(q) == 0
    # in reach, but the base stands inside the front wall: every branch collides
    n, q = score_pose(twin.checker, target_c, [-0.2, 0.0, 0.0])
    assert n == 0
    # a good pose has collision-free solutions
    n, q = score_pose(twin.checker, target_c, [-0.93, 0.0, 0.0])
    assert n > 0 and not twin.checker.in_collision(q).any()


def test_reachability_matches_ik(twin, target_c, rng):
    grid = BaseGrid(x_m=(-1.3, -0.6), y_m=(-0.3, 0.3), nx=12, ny=12, yaw_deg=(-90, 90), yaw_step_deg=15)
    reach = reachable_poses(grid, target_c)
    assert reach.any() and not reach.all()
    mount = np.eye(4)
    mount[:3, 3] = (0.2, 0.0, 0.75)
    idx = np.argwhere(np.ones(grid.shape, bool))
    pick = idx[rng.choice(len(idx), 300, replace=False)]
    poses = np.array([np.linalg.inv(planar(*grid.pose(p)) @ mount) @ target_c for p in pick])
    counts = solve_ik(poses, variants=False).counts()
    assert np.array_equal(counts > 0, reach[pick[:, 0], pick[:, 1], pick[:, 2]])
    assert set(np.unique(counts)) <= {0, 8}


@pytest.mark.parametrize("grid", [
    # across the reach limit
    BaseGrid(x_m=(-1.16, -1.04), y_m=(-0.06, 0.06), nx=12, ny=6, yaw_deg=(-20, 20), yaw_step_deg=1.0),
    # across the yaw limits where the arm meets the man-way rim
    BaseGrid(x_m=(-0.86, -0.74), y_m=(-0.10, 0.10), nx=6, ny=8, yaw_deg=(-90, 90), yaw_step_deg=3.0),
], ids=["reach-limit", "yaw-limits"])
def test_search_matches_exhaustive_checks(twin, target_c, grid):
    res = irm_search(twin.checker, target_c, grid, block_cells=(3, 3), block_yaw_deg=4 * grid.yaw_step_deg)
    ref = exhaustive_masks(twin.checker, target_c, grid)
    assert len(np.unique(ref)) > 1  # the grid does cross a boundary
    assert res.stats.inferred_poses > 0
    assert np.array_equal(res.free_mask, ref)
    assert res.stats.poses_evaluated == int(np.prod(grid.shape))
    # the unrolled checks agree with the checker's public query (score_pose)
    pick = np.random.default_rng(1).choice(ref.size, 40, replace=False)
    for lin in pick:
        idx = np.unravel_index(lin, grid.shape)
        n, _ = score_pose(twin.checker, target_c, grid.pose(idx))
        assert n == bin(int(ref[idx])).count("1")


def test_the_threaded_checks_label_as_one_thread_does(twin, target_c, monkeypatch):
    import manway.planning.irm as irm

    grid = BaseGrid(x_m=(-1.10, -0.80), y_m=(-0.06, 0.06), nx=15, ny=6, yaw_deg=(-60, 60), yaw_step_deg=2.0)
    one = irm_search(twin.checker, target_c, grid, threads=1)
    monkeypatch.setattr(irm, "SPLIT_MIN_PAIRS", 2)  # every level split between the threads
    two = irm_search(twin.checker, target_c, grid, threads=2)
    assert one.stats.collision_checks == two.stats.collision_checks > 100
    assert np.array_equal(one.free_mask, two.free_mask) and np.array_equal(one.b_opt, two.b_opt)
    assert len(np.unique(one.free_mask)) > 1


def test_b_opt_is_collision_free_in_the_twin(twin, target_c, tmp_path):
    twin.reset(seed=3)
    grid = BaseGrid(x_m=(-1.0, -0.88), y_m=(-0.04, 0.04), nx=12, ny=8, yaw_deg=(-8, 8), yaw_step_deg=1.0)
    res = irm_search(twin.checker, target_c, grid)
    d = res.feasibility
    assert d.max() == 1.0 and np.all((d >= 0) & (d <= 1))
    assert res.counts[res.b_opt_index] == res.stats.best_count
    assert res.robust[res.b_opt_index] == res.robust.max()
    # Eq. 11 from the compartment's pose, then the twin's own physics at p*
    t_wc = twin.compartment_transform()
    comp = np.array([t_wc[0, 3], t_wc[1, 3], np.arctan2(t_wc[1, 0], t_wc[0, 0])])
    p_star = world_base_pose(comp, res.b_opt)
    assert np.allclose(base_in_compartment(comp, p_star), res.b_opt)
    m, dd, ids = twin.model, twin.data, twin.ids
    dd.qpos[ids.base_qpos] = p_star
    dd.qpos[ids.arm_qpos] = res.q_opt[0]
    mujoco.mj_forward(m, dd)
    env = {m.geom(g).name for g in ids.env_geoms}
    assert not [ct for ct in twin.robot_contacts() if ct[1] in env]
    tcp, _ = twin.tcp_pose()
    tgt, _ = twin.site_pose("target")
    assert np.linalg.norm(tcp - tgt) < 1e-6
    cells = res.heatmap_cells(comp)
    assert len(cells) == grid.nx * grid.ny
    assert {"x", "y", "wx", "wy", "score", "mean", "cell_score", "robust", "yaw_deg"} <= set(cells[0])
    cs = res.cell_scores()
    assert cs.max() == 1.0 and np.all(cs >= 0)
    pc = res.paper_cell()
    i, j = np.unravel_index(int(np.argmax(cs)), cs.shape)
    assert np.isclose(pc[0], grid.xs()[i]) and np.isclose(pc[1], grid.ys()[j])
    png = save_heatmap_png(res, tmp_path / "irm.png")
    assert (tmp_path / "irm.png").stat().st_size > 10_000 and png.endswith("irm.png")


def test_no_feasible_pose_and_bad_grid(twin, target_c):
    far = BaseGrid(x_m=(-2.0, -1.8), y_m=(-0.1, 0.1), nx=4, ny=4, yaw_deg=(-10, 10), yaw_step_deg=5)
    with pytest.raises(PlanningError, match="no base pose"):
        irm_search(twin.checker, target_c, far)
    with pytest.raises(InvalidInputError, match="x_m"):
        BaseGrid(x_m=(0.0, -1.0))


def test_checker_state_is_given_back(twin, target_c):
    chk = twin.checker
    chk.set_holding(True)  # carrying the dam: the IRM scores the attach pose without it
    qpos = chk.data.qpos.copy()
    n, _ = score_pose(chk, target_c, [-0.93, 0.0, 0.0])
    assert n > 0
    assert chk.holding and np.array_equal(chk.data.qpos, qpos)


def test_place_base_is_eq_11_and_cached(twin, target_c):
    from manway.planning.irm import place_base
    from manway.twin.transforms import planar_of

    grid = BaseGrid(x_m=(-1.0, -0.88), y_m=(-0.04, 0.04), nx=12, ny=8, yaw_deg=(-8, 8), yaw_step_deg=1.0)
    comp = planar_of(twin.compartment_transform())
    p1, r1 = place_base(twin.checker, target_c, comp, grid)
    p2, r2 = place_base(twin.checker, target_c, comp + [0.1, -0.2, 0.05], grid)
    assert r1 is r2  # one search in C serves every compartment pose
    assert np.allclose(p1, world_base_pose(comp, r1.b_opt))
    assert np.allclose(base_in_compartment(comp + [0.1, -0.2, 0.05], p2), r1.b_opt)


def test_cached_search_keeps_one_result_per_target_across_scenes_and_a_bounded_few(twin):
    """The target in C comes through each scene's compartment pose: its zeros come out 0.0
    or -0.0, and keyed by their bytes every scene of a shift kept its own ~30 MB result."""
    from manway.planning import irm

    grid = BaseGrid(x_m=(-1.0, -0.88), y_m=(-0.04, 0.04), nx=4, ny=4, yaw_deg=(-4, 4), yaw_step_deg=4.0)
    irm._CACHE.clear()
    targets = []
    for seed in (11, 12, 13):
        twin.reset(seed=seed)
        targets.append(target_in_compartment(twin))
    first = irm.cached_search(twin.checker, targets[0], grid)
    assert all(irm.cached_search(twin.checker, t, grid) is first for t in targets[1:])
    assert len(irm._CACHE) == 1
    for k in range(irm.CACHE_SIZE + 2):  # other targets: the oldest results leave
        moved = targets[0].copy()
        moved[0, 3] += 0.001 * (k + 1)
        irm.cached_search(twin.checker, moved, grid)
    assert len(irm._CACHE) == irm.CACHE_SIZE
    twin.reset()


def test_the_disk_cache_gives_the_search_back_and_keys_the_geometry(twin, target_c, tmp_path):
    """A prepared site's IRM cache (``cached_search(disk_dir=...)``, ``MANWAY_IRM_CACHE``):
    the second process reads the file and gets the same masks, b_opt and solutions; another
    margin is another file."""
    from manway.planning import irm

    grid = BaseGrid(x_m=(-1.0, -0.88), y_m=(-0.04, 0.04), nx=6, ny=4, yaw_deg=(-8, 8), yaw_step_deg=2.0)
    irm._CACHE.clear()
    first = irm.cached_search(twin.checker, target_c, grid, disk_dir=tmp_path)
    files = list(tmp_path.glob("irm-*.npz"))
    assert len(files) == 1
    irm._CACHE.clear()  # as a fresh process
    again = irm.cached_search(twin.checker, target_c, grid, disk_dir=tmp_path)
    assert again is not first
    assert np.array_equal(again.free_mask, first.free_mask) and np.array_equal(again.b_opt, first.b_opt)
    assert np.array_equal(again.robust, first.robust) and np.array_equal(again.q_opt, first.q_opt)
    assert again.stats == first.stats
    margin = twin.checker.margin_m
    try:
        twin.checker.set_margin(margin + 0.005)
        irm._CACHE.clear()
        irm.cached_search(twin.checker, target_c, grid, disk_dir=tmp_path)
        assert len(list(tmp_path.glob("irm-*.npz"))) == 2
    finally:
        twin.checker.set_margin(margin)
        irm._CACHE.clear()


@pytest.mark.parametrize("site", [None, "two_42cm_thin"], ids=["testbed", "two_42cm_thin-cold"])
def test_the_full_search_gives_the_every_pair_paths_answer(twin, target_c, site, tmp_path):
    """The default 50 x 50 x 361 grid, the pairs that are the same everywhere checked once
    (split_fixed, the default) and every pair at every node (as before): the same labels,
    the same b_opt and |b| (the testbed, and two_42cm_thin's cold seat turned 10 deg)."""
    if site is None:
        checker, target = twin.checker, target_c
    else:
        from manway.site_prepare import _site_for, _twin
        from manway.twin.site import load_site

        tw = _twin(_site_for(load_site(site), "cold"), tmp_path)
        checker, target = tw.checker, target_in_compartment(tw)
    new = irm_search(checker, target)
    old = irm_search(checker, target, split_fixed=False)
    assert new.stats.collision_checks == old.stats.collision_checks > 10_000
    assert np.array_equal(new.free_mask, old.free_mask)
    assert new.b_opt_index == old.b_opt_index and np.array_equal(new.b_opt, old.b_opt)
    assert new.stats.best_count == old.stats.best_count and np.array_equal(new.robust, old.robust)
    if site is not None:
        tw.close()


def test_a_pair_the_same_everywhere_still_blocks_every_pose(twin, target_c):
    """An obstacle where the gripper stands at the attach pose (the intruder box moved
    there): its pair with the tool is one of those checked once, and it makes every label
    colliding as the every-pair path does."""
    chk = twin.checker
    mocap = int(chk.model.body_mocapid[chk.model.body("intruder").id])
    saved = chk.data.mocap_pos[mocap].copy()
    t_w = twin.compartment_transform() @ target_c
    grid = BaseGrid(x_m=(-1.0, -0.9), y_m=(-0.04, 0.04), nx=4, ny=4, yaw_deg=(-10, 10), yaw_step_deg=5)
    try:
        assert irm_search(chk, target_c, grid).stats.feasible_poses > 0
        chk.data.mocap_pos[mocap] = t_w[:3, 3] - 0.03 * t_w[:3, 2]  # about the cups, behind the TCP
        for split in (True, False):
            with pytest.raises(PlanningError, match="no base pose"):
                irm_search(chk, target_c, grid, split_fixed=split)
    finally:
        chk.data.mocap_pos[mocap] = saved
