"""The plant model: what PERCEIVE measured, the uncertainty folded in, applied to a collision
checker exactly as a twin built to that geometry would collide."""

import functools

import mujoco
import numpy as np
import pytest

from manway.planning import passage as ps
from manway.twin import constants as c
from manway.twin.collision import CollisionChecker, refit_body_bvh
from manway.twin.errors import InvalidInputError, VerificationError
from manway.twin.model import load_model
from manway.twin.plant import scene_path
from manway.twin.plant_model import PlantModel


@functools.lru_cache(maxsize=1)
def nominal_passage() -> np.ndarray:
    """The passage policy's path (N, 6) [rad] to the attach target, verified on the design."""
    from manway.planning.passage_motion import plan_passage_motion
    from manway.planning.ppo_planner import PolicyPlanner
    from manway.planning.train_policy import load_policy

    policy, cfg = load_policy("passage_dagger")
    planner = PolicyPlanner(policy, cfg, stop_radius_m=0.003, stop_angle_deg=1.0)
    mo = plan_passage_motion(planner, ps.PassageScene.nominal().checker(0.01), ps.TARGET_SITE_C, q_start=ps.HOME_Q,
                             fallback_budget_s=0.0)
    assert mo.method_used == "policy"
    return mo.trajectory.qs


def measured(diameter_m: float, run_id: int = 3, **kw) -> PlantModel:
    """The model after a PERCEIVE whose as-built fit found a man-way ``diameter_m`` across."""
    ab = {"model": "as_built", "manway_diameter_m": diameter_m, "manway_z_m": 1.15, "seen": {"r": True, "zc": True},
          "y_spread_m": 0.001}
    return PlantModel.from_perception(c.COMPARTMENT_NOMINAL_W, ab, run_id).model_copy(update=kw)


def test_the_bounding_volumes_refitted_to_unchanged_geoms_are_the_compiled_ones():
    ck = CollisionChecker(load_model())
    m = ck.model
    for b in range(m.nbody):
        lo, n = m.body_bvhadr[b], m.body_bvhnum[b]
        if n:
            compiled = m.bvh_aabb[lo:lo + n].copy()
            refit_body_bvh(m, b)
            np.testing.assert_allclose(m.bvh_aabb[lo:lo + n], compiled, atol=1e-9, err_msg=m.body(b).name)


@pytest.mark.parametrize(("diameter", "thickness"), [(0.40, None), (0.36, None), (None, 0.12)])
def test_a_plant_model_applied_collides_as_the_twin_built_to_it(diameter, thickness):
    """The design's checker with the model applied (no uncertainty folded in) and a checker
    of a twin compiled as-built measure the same clearances along the passage and at the
    rim, so what is verified on a plant model is what that plant would do."""
    qs = nominal_passage()[::3]
    built = CollisionChecker(load_model(scene_path(1.0, diameter, front_wall_thickness_m=thickness)), 0.0)
    model = PlantModel.design_prior().model_copy(update={"k_sigma": 0.0})
    if diameter is not None:
        model = measured(diameter, k_sigma=0.0).model_copy(update={"compartment_w": None})
    if thickness is not None:
        model = model.model_copy(update={"wall_thickness_m": model.wall_thickness_m.model_copy(
            update={"value": thickness})})
    applied = CollisionChecker(load_model(), 0.0)
    applied.apply_plant(model)
    assert applied.plant is model
    for ck in (built, applied):
        ck.set_base_pose(*ps.PassageScene.nominal().base_pose_world())
        ck.set_holding(True)
    np.testing.assert_allclose(applied.clearance(qs), built.clearance(qs), atol=2e-5)  # the MJCF: 5 decimals
    g = [built.model.geom(f"rim_{k:02d}") for k in (0, 6, 12)]
    for a in g:
        b = applied.model.geom(a.name)
        np.testing.assert_allclose([*b.pos, *b.size], [*a.pos, *a.size], atol=1e-5)


def test_the_policys_nominal_passage_is_refused_on_a_036_m_plant_and_passes_on_the_design():
    from manway.planning.trajectory import verify

    qs = nominal_passage()
    scene = ps.PassageScene.nominal()
    design = scene.checker(0.01)
    design.apply_plant(PlantModel.design_prior(c.COMPARTMENT_NOMINAL_W))
    assert verify(qs, design).min_clearance_m >= 0.01
    small = scene.checker(0.01)
    small.apply_plant(measured(0.36))
    with pytest.raises(VerificationError):
        verify(qs, small)
    # a 0.40 m man-way, measured: the same path keeps the margin on the conservative model
    ok = scene.checker(0.01)
    ok.apply_plant(measured(0.40))
    assert verify(qs, ok).min_clearance_m >= 0.01


def test_the_uncertainty_shrinks_the_opening_and_grows_the_wall():
    m = measured(0.40)
    s = np.sqrt((m.manway_diameter_m.sigma / 2) ** 2 + m.manway_y_m.sigma ** 2 + m.manway_z_m.sigma ** 2)
    assert m.opening_diameter_m <= 0.40 - 2 * m.k_sigma * s + 1e-9
    assert m.opening_diameter_m > 0.40 - 2 * m.k_sigma * s - 0.001  # rounded down to the millimetre only
    x0, x1 = m.wall_faces_x_m
    assert x0 < 0.0 and x1 >= c.WALL_THICKNESS_M + m.k_sigma * m.wall_thickness_m.sigma
    assert m.manway_diameter_m.source == "measured in run 3" and m.wall_thickness_m.source == "design"
    assert "man-way diameter" in m.source and "run 3" in m.source
    assert PlantModel.design_prior().source == "design"
    # the id names the values: another measurement, another id; the same values, the same id
    assert measured(0.40).id == m.id != measured(0.41).id
    assert PlantModel.model_validate(m.model_dump()) == m


def test_a_design_fit_or_an_unseen_radius_keeps_the_design_diameter():
    ab = {"model": "design", "manway_diameter_m": 0.45, "manway_z_m": 1.15, "seen": {"r": False}, "y_spread_m": 0.003}
    m = PlantModel.from_perception((2.6, 0.0, 0.1), ab, 5)
    assert m.manway_diameter_m.source == "design" and m.pose_source == "measured in run 5"
    assert m.manway_y_m.sigma == pytest.approx(0.003)
    unseen = {**ab, "model": "as_built", "manway_diameter_m": 0.40}
    assert PlantModel.from_perception((2.6, 0.0, 0.1), unseen, 5).manway_diameter_m.value == c.MANWAY_DIAMETER_M
    with pytest.raises(InvalidInputError, match="outside what a compartment may be"):
        PlantModel.from_perception((2.6, 0.0, 0.1), {**unseen, "manway_diameter_m": 0.9, "seen": {}}, 5)


def test_set_boxes_refuses_a_geom_that_is_not_a_box_of_the_body_and_changes_nothing():
    ck = CollisionChecker(load_model())
    before = ck.model.geom_size.copy()
    boxes = PlantModel.design_prior().boxes()
    with pytest.raises(InvalidInputError, match="floor"):
        ck.set_boxes([*boxes[:3], ("floor", (0, 0, 0), (1, 1, 1), (1, 0, 0, 0))], c.BODY_COMPARTMENT)
    with pytest.raises(InvalidInputError, match="positive"):
        ck.set_boxes([(boxes[0][0], boxes[0][1], (0.1, -0.1, 0.1), (1, 0, 0, 0))], c.BODY_COMPARTMENT)
    np.testing.assert_array_equal(ck.model.geom_size, before)
    assert mujoco.mj_name2id(ck.model, mujoco.mjtObj.mjOBJ_GEOM, "rim_23") >= 0


def test_a_measured_centre_height_carries_its_own_sigma_into_the_opening():
    """The fit's own height sigma (perception.wallfit.centre_z_sigma, pooled) replaces the
    fixed 3 mm prior where the record has one, and the opening shrinks by it; a record
    without one keeps the prior; a sigma that is no sigma is refused by name."""
    from manway.twin.plant_model import SIGMA_Z_M

    ab = {"model": "as_built", "manway_diameter_m": 0.40, "manway_diameter_sigma_m": 0.0017, "manway_z_m": 1.152,
          "seen": {"r": True, "zc": True}, "y_spread_m": 0.001}
    prior = PlantModel.from_perception(c.COMPARTMENT_NOMINAL_W, ab, 3)
    fitted = PlantModel.from_perception(c.COMPARTMENT_NOMINAL_W, {**ab, "manway_z_sigma_m": 0.0012}, 3)
    assert prior.manway_z_m.sigma == SIGMA_Z_M
    assert fitted.manway_z_m.sigma == pytest.approx(0.0012) and fitted.manway_z_m.value == pytest.approx(1.152)
    assert fitted.manway_z_m.source == "measured in run 3"
    s = np.sqrt((0.0017 / 2) ** 2 + 0.001 ** 2 + 0.0012 ** 2)
    assert fitted.opening_diameter_m == pytest.approx(np.floor((0.40 - 4 * s) * 1000 + 1e-9) / 1000)
    assert fitted.opening_diameter_m > prior.opening_diameter_m
    # a much looser height (a far, partial view) shrinks the opening below the prior's
    loose = PlantModel.from_perception(c.COMPARTMENT_NOMINAL_W, {**ab, "manway_z_sigma_m": 0.006}, 3)
    assert loose.opening_diameter_m < prior.opening_diameter_m
    for bad in (0.0, -0.001, float("nan"), 0.2):
        with pytest.raises(InvalidInputError, match="centre height's sigma"):
            PlantModel.from_perception(c.COMPARTMENT_NOMINAL_W, {**ab, "manway_z_sigma_m": bad}, 3)
