"""The as-built wall fit: the envelope lies on every variant's wall; the man-way's centre and
radius come from the depth, the design is kept where it fits."""

import numpy as np
import pytest

from manway.perception import wallfit as wf
from manway.perception.dataset import perception_view
from manway.twin.plant import scene_path
from manway.twin.transforms import planar
from manway.twin.twin import Twin


def test_the_envelope_is_wall_on_every_variant_within_tolerance():
    env = wf.envelope_points(0.01)
    for scale in (0.95, 1.0, 1.05):
        for d in (0.40, 0.45 * scale, 0.50):
            zc, r = 1.15 * scale, d / 2
            assert np.all(np.hypot(env[:, 1], env[:, 2] - zc) > r)  # never in the opening
            assert np.all(np.abs(env[:, 1]) < 0.9 * scale - 0.005) and np.all(env[:, 2] < 1.9 * scale - 0.005)


@pytest.mark.parametrize(("scale", "diameter"), [(1.0, None), (1.05, None), (0.95, None), (1.0, 0.40)])
def test_the_pose_and_the_man_way_are_fitted_as_built(scale, diameter):
    twin = Twin(scene_path(scale, diameter))
    try:
        perception_view(twin, 3005)
        frame, gt = twin.render_rgbd(), twin.compartment_transform()
        start = gt @ planar(0.01, 0.35, np.radians(0.8))  # 35 cm along the wall: the envelope finds it
        fit = wf.as_built_fit(frame.depth, frame.k_depth, frame.t_world_depth, frame.point_cloud("world", 3), start)
    finally:
        twin.close()
    err = np.linalg.inv(gt) @ fit.t_world_c
    assert np.hypot(err[0, 3], err[1, 3]) < 0.006 and abs(np.degrees(np.arctan2(err[1, 0], err[0, 0]))) < 0.2
    assert fit.determined, fit.reason
    want = 0.45 * scale if diameter is None else diameter
    assert fit.taken.model == fit.model  # the record says which fit it is
    if fit.model == "as_built":
        assert fit.taken.manway_diameter_m == pytest.approx(want, abs=0.012)
        assert fit.taken.manway_z_m == pytest.approx(1.15 * scale, abs=0.012)
    else:  # the design kept: it must be the design that was built
        assert scale == 1.0 and diameter is None


def test_occluded_points_count_neither_way(scene_twin):
    perception_view(scene_twin, 3006)
    frame, gt = scene_twin.render_rgbd(), scene_twin.compartment_transform()
    judge = wf.DepthJudge(frame.depth, frame.k_depth, frame.t_world_depth)
    cam_c = (np.linalg.inv(gt) @ np.append(judge.cam_w, 1.0))[:3]
    front = wf.model_points(wf.design(), cam_c)
    near = front + [-0.4, 0.0, 0.0]  # 40 cm in front of the wall: the wall is behind them
    a, cn, o, inside = judge.classify(near @ gt[:3, :3].T + gt[:3, 3])
    assert inside.sum() > 100 and a[inside].mean() < 0.05 and cn[inside].mean() > 0.9  # the depth sees past them
    a, cn, o, inside = judge.classify(front @ gt[:3, :3].T + gt[:3, 3])
    assert a[inside].mean() > 0.9


def _view_of(diameter, bearing_deg, dist_m=2.1):
    from manway.perception.dataset import place_view

    twin = Twin(scene_path(1.0, diameter))
    try:
        twin.reset(3007)
        place_view(twin, dist_m, np.radians(bearing_deg), 0.0, 0.0, 0.0, np.radians(-5.0))
        return twin.render_rgbd(), twin.compartment_transform()
    finally:
        twin.close()


def test_opening_probes_find_the_wall_inside_a_model_opening_too_large():
    """The design's 0.45 m opening over a 0.40 m man-way: its probes land on the wall and
    contradict; the true opening's probes see past the wall. Without probes the design's
    surface points alone cannot tell (the wall inside its opening is nowhere in the model)."""
    frame, gt = _view_of(0.40, 0.0)
    judge = wf.DepthJudge(frame.depth, frame.k_depth, frame.t_world_depth)
    cam_c = (np.linalg.inv(gt) @ np.append(judge.cam_w, 1.0))[:3]
    to_w = gt[:3, :3].T, gt[:3, 3]
    design, true = wf.design(), {**wf.design(), "r": 0.20}
    pa, pc, _, pin = judge.classify_through(wf.opening_probes(design, cam_c) @ to_w[0] + to_w[1])
    assert pin.sum() > 100 and pc.sum() > 0.3 * pin.sum()
    pa, pc, _, pin = judge.classify_through(wf.opening_probes(true, cam_c) @ to_w[0] + to_w[1])
    assert pin.sum() > 100 and pc.sum() < 0.05 * pin.sum()
    assert wf.score_params(judge, gt, true, cam_c).value > wf.score_params(judge, gt, design, cam_c).value


@pytest.mark.parametrize(("bearing_deg", "pinned"), [(0.0, True), (28.0, False)])
def test_an_as_built_man_way_is_pinned_from_near_its_axis_only(bearing_deg, pinned):
    """Seen 28 deg off its axis, the far edge of a 0.40 m man-way is barely told from its
    inner face: the fit says so instead of reporting a centre that one view's frames spread
    over 12 mm; on the axis it is pinned and right."""
    frame, gt = _view_of(0.40, bearing_deg)
    start = gt @ planar(0.01, 0.05, np.radians(0.5))
    fit = wf.as_built_fit(frame.depth, frame.k_depth, frame.t_world_depth, frame.point_cloud("world", 3), start)
    assert fit.model == "as_built"
    assert fit.determined == pinned, fit.reason
    if pinned:
        err = np.linalg.inv(gt) @ fit.t_world_c
        assert np.hypot(err[0, 3], err[1, 3]) < 0.006
        assert fit.taken.manway_diameter_m == pytest.approx(0.40, abs=0.012)
    else:
        assert "off its axis" in fit.reason


def test_the_plateau_centre_is_the_middle_of_the_tied_values():
    """A model edge inside the depth-edge band scores alike over the band: the estimate is
    the band's middle, not its first value; a lone peak is itself."""
    xs = np.arange(0.190, 0.2101, 0.001)
    band = np.where(np.abs(xs - 0.203) <= 0.003 + 1e-9, 500.0, 500.0 - 40 * (np.abs(xs - 0.203) - 0.003) / 0.001)
    centre, half = wf.plateau_centre(xs, band)
    assert centre == pytest.approx(0.203, abs=1e-9)
    assert 0.002 - 1e-9 <= half <= 0.003  # the 3-step smoothing trims the band's ends
    peak = 500.0 - 40 * np.abs(xs - 0.197) / 0.001
    assert wf.plateau_centre(xs, peak)[0] == pytest.approx(0.197, abs=1e-9)


@pytest.mark.parametrize("diameter", [0.40, 0.50])
def test_an_as_built_man_way_is_fitted_without_a_diameter_bias(diameter):
    """Near its axis (0-12 deg, 1.4-2.5 m) the fitted diameter lies within 3 mm of the truth
    in every view and within 2 mm on average. The smallest of the tied radii, taken before,
    fitted a 0.40 m man-way 3.7 mm narrow on average over fresh views (up to 16 mm), and the
    plant model's 2-sigma-narrower opening then refused passable trials."""
    views = [(1.45, 0.0, 0.0), (1.9, 6.0, 0.1), (2.45, -4.0, -0.2), (2.1, 11.0, 0.0)]
    twin = Twin(scene_path(1.0, diameter))
    errs = []
    try:
        for i, (dist, bearing, lateral) in enumerate(views):
            from manway.perception.dataset import place_view

            twin.reset(3100 + i)
            place_view(twin, dist, np.radians(bearing), 0.0, lateral, 0.0, np.radians(-5.0))
            frame, gt = twin.render_rgbd(), twin.compartment_transform()
            start = gt @ planar(0.008, -0.03, np.radians(0.4))
            fit = wf.as_built_fit(frame.depth, frame.k_depth, frame.t_world_depth, frame.point_cloud("world", 3),
                                  start)
            assert fit.model == "as_built" and fit.determined, fit.reason
            errs.append(fit.taken.manway_diameter_m - diameter)
            assert fit.taken.manway_z_m == pytest.approx(1.15, abs=0.004)
    finally:
        twin.close()
    errs = np.array(errs)
    assert np.all(np.abs(errs) <= 0.003), errs
    assert abs(errs.mean()) <= 0.002, errs


@pytest.mark.parametrize(("asked", "ends", "other_y"), [("hot", (-0.8, 1.8), 1.0), ("cold", (-1.8, 0.8), -1.0)])
def test_the_wall_model_of_a_mirror_site_man_way_has_the_sites_wall_ends(asked, ends, other_y):
    # issue #25: the wall runs 0.8 m past the asked opening on one side and past the other
    # opening on the other; the testbed's model (as much wall each side) is wrong on both
    from manway.twin.assets_gen import job_wall_span, site_layout
    from manway.twin.site import load_site

    site = load_site("two_16in_mirror")
    lay = wf.WallLayout.of_site(site, asked)
    assert lay.ends_y_m == pytest.approx(ends) and len(lay.others) == 1
    assert lay.others[0] == pytest.approx((other_y, 1.15, 0.20))
    near = 0 if ends[0] > -1 else 1  # the plant model's wall (to the other's surround) ends there too
    assert lay.ends_y_m[near] == pytest.approx(job_wall_span(site_layout(site, asked))[near])
    p = {**wf.design(), "y": 0.004, "r": 0.20}
    for cam in ([-1.5, ends[0] - 1.2, 1.2], [-1.5, ends[1] + 1.2, 1.2], [-2.0, 0.1, 1.2]):
        pts = wf.model_points(p, np.array(cam), 0.02, lay)
        front = pts[np.abs(pts[:, 0]) < 1e-9]
        # the front face reaches the wall's ends (moving with the man-way's centre) ...
        assert front[:, 1].min() == pytest.approx(p["y"] + ends[0], abs=0.011)
        assert front[:, 1].max() == pytest.approx(p["y"] + ends[1], abs=0.011)
        # ... and has the other man-way's opening in it, not wall
        assert not np.any(np.hypot(front[:, 1] - (p["y"] + other_y), front[:, 2] - 1.15) < 0.20)
        assert np.any(np.hypot(front[:, 1] - (p["y"] + other_y), front[:, 2] - 1.15) < 0.25)
        # a side face only at a real end of the wall, on the camera's side
        behind = pts[pts[:, 0] > 0.05]
        at_end = [int(np.sum(np.abs(behind[:, 1] - (p["y"] + e)) < 1e-9)) for e in ends]
        want = [cam[1] < p["y"] + ends[0], cam[1] > p["y"] + ends[1]]
        assert [n > 0 for n in at_end] == want
    env = wf.envelope_points(0.01, lay)  # the coarse envelope too: wall only
    assert np.all(env[:, 1] > ends[0]) and np.all(env[:, 1] < ends[1])
    assert np.all(np.hypot(env[:, 1] - other_y, env[:, 2] - 1.15) > 0.20)
    # the testbed's model is unchanged without a layout
    tb = wf.model_points(wf.design(), np.array([-2.0, 0.3, 1.2]), 0.02)
    assert np.abs(tb[:, 1]).max() == pytest.approx(wf.design()["w"], abs=0.011)


def test_a_wall_layout_names_what_it_expects():
    from manway.twin.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="ends_y_m"):
        wf.WallLayout((0.3, 1.0))
    with pytest.raises(InvalidInputError, match="radius"):
        wf.WallLayout((-0.8, 1.8), ((1.0, 1.15, -0.2),))


@pytest.mark.slow
def test_a_close_frame_tightens_the_pooled_diameter_and_a_far_view_stays_passable():
    """A true 0.40 m man-way seen from 3 m: each frame's diameter sigma is what it measured
    (the depth noise there, the rim in view), over 4 mm; a frame from 1.5 m on the axis (the
    closer look) pins it to about a millimetre, leads the pool and shrinks its sigma, and the
    truth stays within 2 sigma of it. The plant model's 2-sigma opening of the pool is passable:
    INSERT's planner finds a verified path through it that seats the dam within the
    tolerance and touches nothing of the real compartment (the fixed 4 mm sigma left
    Ø0.380 on seed 71701 and INSERT found no passage)."""

    from manway.bench import insert_bench as ib
    from manway.perception.active import pool_diameter
    from manway.perception.dataset import place_view
    from manway.perception.estimator import PoseEstimate
    from manway.planning import passage as ps
    from manway.server.task.phases.insert import Policy
    from manway.twin import constants as c
    from manway.twin.plant_model import PlantModel

    twin = Twin(scene_path(1.0, 0.40))
    recs = {}
    try:
        for label, dist, seed in (("far1", 3.0, 74401), ("far2", 3.0, 74402), ("near", 1.5, 74403)):
            twin.reset(seed)
            place_view(twin, dist, 0.0, 0.0, 0.0, 0.0, np.radians(-5.0))
            frame, gt = twin.render_rgbd(), twin.compartment_transform()
            fit = wf.as_built_fit(frame.depth, frame.k_depth, frame.t_world_depth, frame.point_cloud("world", 3),
                                  gt @ planar(0.004, -0.01, np.radians(0.2)))
            assert fit.model == "as_built", fit.reason
            recs[label] = fit.as_built.model_dump()
    finally:
        twin.close()
    assert abs(recs["near"]["manway_diameter_m"] - 0.40) <= 2 * recs["near"]["manway_diameter_sigma_m"]
    assert min(recs["far1"]["manway_diameter_sigma_m"], recs["far2"]["manway_diameter_sigma_m"]) > 2.5 * recs[
        "near"]["manway_diameter_sigma_m"]
    # the centre's height likewise: the truth within 2 of the frame's own sigma, a far frame looser
    for rec in recs.values():
        assert abs(rec["manway_z_m"] - c.MANWAY_CENTER_C[2]) <= 2 * rec["manway_z_sigma_m"], rec
    assert min(recs["far1"]["manway_z_sigma_m"], recs["far2"]["manway_z_sigma_m"]) > 2.5 * recs["near"][
        "manway_z_sigma_m"]

    def est(rec) -> PoseEstimate:
        return PoseEstimate(True, "ok", "hybrid", np.array([1.0, 0.5, 0.0]), np.array([1.0, 0, 0, 0]), 0.9, 0.002,
                            {}, checks={"as_built": dict(rec)})

    far = [est(recs["far1"]), est(recs["far2"])]
    pool_diameter(far[0], far)
    with_near = [est(recs["far1"]), est(recs["far2"]), est(recs["near"])]
    pool_diameter(with_near[0], with_near)
    s_far = far[0].checks["as_built"]["manway_diameter_sigma_m"]
    got = with_near[0].checks["as_built"]
    assert got["manway_diameter_sigma_m"] < 0.5 * s_far
    assert abs(got["manway_diameter_m"] - recs["near"]["manway_diameter_m"]) < abs(
        got["manway_diameter_m"] - recs["far1"]["manway_diameter_m"]) + 1e-9  # the close frame leads
    assert abs(got["manway_diameter_m"] - 0.40) <= 2 * got["manway_diameter_sigma_m"]
    # the plant model's 2-sigma opening of the pool (PERCEIVE's closer look added the close
    # frame) is wider than the far frames' alone, and passable
    plant = PlantModel.from_perception(c.COMPARTMENT_NOMINAL_W, got)
    assert plant.manway_diameter_m.sigma == pytest.approx(got["manway_diameter_sigma_m"], abs=1e-5)
    assert got["manway_z_sigma_m"] < 0.5 * far[0].checks["as_built"]["manway_z_sigma_m"]
    assert plant.manway_z_m.sigma == pytest.approx(got["manway_z_sigma_m"], abs=1e-5)
    assert plant.opening_diameter_m > PlantModel.from_perception(c.COMPARTMENT_NOMINAL_W,
                                                                 far[0].checks["as_built"]).opening_diameter_m
    policy = Policy()
    # INSERT's target: the segment's attach pose on the seat (the bench's region targets off it,
    # up to 40 mm aside and back, are margin-bound on a 0.40 m man-way: docs/results/passage.md)
    targets = np.array([ps.TARGET_SITE_C])
    row = ib.run_cell(policy.planner, scene_path(manway_diameter_m=0.40), (0.0, 0.0, 0.0), targets,
                      np.random.default_rng(1), (policy.ENVELOPE_M, policy.ENVELOPE_DEG), plant)
    assert row["unsafe"] == 0 and row["miss"] == 0
    assert row["success"] == len(targets), (plant.opening_diameter_m, row["refusal_reasons"])


def test_a_frames_diameter_sigma_grows_with_the_range_and_the_noise_but_not_below_one_frames():
    """The depth noise grows with the square of the range: a view from 3 m pins the
    diameter several times looser than one from 1.5 m; a noisier sensor looser still, and a
    fused set (noise factor under 1) no tighter than one frame: fusing averages the random
    noise, not the rim's error at that range."""
    fx = 674.6
    s = [wf.diameter_sigma_at(r, 0.40, fx) for r in (1.2, 1.5, 2.0, 2.5, 3.0)]
    assert all(a < b for a, b in zip(s, s[1:], strict=False))
    assert s[-1] > 3.5 * s[1] and s[-1] > 0.004 and s[0] < 0.001
    assert wf.diameter_sigma_at(3.0, 0.40, fx, noise=0.4) == pytest.approx(s[-1])
    assert wf.diameter_sigma_at(3.0, 0.40, fx, noise=2.0) > 1.9 * s[-1]
    from manway.twin.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="range_m"):
        wf.diameter_sigma_at(-1.0, 0.40, fx)
    # the centre's height: pinned by the same rim, by 1/sqrt(2) of the diameter's edge term
    z = [wf.centre_z_sigma_at(r, 0.40, fx) for r in (1.2, 1.5, 2.0, 2.5, 3.0)]
    assert all(a < b for a, b in zip(z, z[1:], strict=False))
    assert all(h < d for h, d in zip(z, s, strict=True))
    assert all(0.65 * d < h < 0.72 * d for h, d in zip(z[-2:], s[-2:], strict=True))  # the edge term leads far out
    assert wf.centre_z_sigma_at(3.0, 0.40, fx, noise=2.0) > 1.9 * z[-1]
    with pytest.raises(InvalidInputError, match="centre_z_sigma_at: fx_px"):
        wf.centre_z_sigma_at(2.0, 0.40, 0.0)
