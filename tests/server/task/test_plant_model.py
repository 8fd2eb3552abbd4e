"""The run's plant model on a real console: manual commands are verified on it, PERCEIVE
measures it from the twin's depth (not from the twin's truth), and the phases say which
model and margin they were verified on."""

import numpy as np
import pytest

from manway.planning.passage import BASE_POSE_C
from manway.server.task.components import load_components
from manway.server.task.console import Console
from manway.server.task.models import Phase
from manway.twin.errors import VerificationError
from manway.twin.plant_model import PlantModel
from tests.server.conftest import settings
from tests.server.task.conftest import at_base
from tests.twin.test_plant_model import measured, nominal_passage


def test_a_manual_arm_move_is_verified_on_the_runs_plant_model(console):
    """An arm move into the man-way, clear of the design's 0.45 m opening by 39 mm, is
    refused once the run's PERCEIVE measured the opening 0.36 m across (the twin itself is
    the design: only the model says so), and names the model it was verified on."""
    per = at_base(console, BASE_POSE_C)[Phase.PERCEIVE]
    q = nominal_passage()[210]  # the passage's arm at the rim, without the dam
    small = measured(0.36).model_copy(update={"compartment_w": tuple(per.compartment_w.array())})
    console.machine.results = {Phase.PERCEIVE: per.model_copy(update={"plant_model": small})}
    with pytest.raises(VerificationError, match="the joint path collides"):
        console.move_joints(q.tolist(), 0.5)
    with console.sim.access() as twin:
        assert not twin.arm_moving  # nothing moved
    console.machine.results = {Phase.PERCEIVE: per}  # no plant model: the design at the perceived pose
    res = console.move_joints(q.tolist(), 0.5)
    prior = PlantModel.design_prior(per.compartment_w.array())
    ver = res.verification
    assert ver.collision_free and ver.plant_model_id == prior.id and ver.plant_model_source == "design"
    assert ver.margin_m == pytest.approx(console.motion.margin_m)


@pytest.mark.slow
def test_perceive_measures_a_040_m_man_way_from_the_depth_and_the_run_uses_it(tmp_path):
    """A real PERCEIVE (hybrid: network, ICP, the as-built fit) on a twin built with a 0.40 m
    man-way: the plant model's diameter is the fit's (measured in this run, not the twin's
    0.40), the opening shrunk by its uncertainty; the next phase is verified on it."""
    con = Console(settings(tmp_path, plant_manway_diameter_m=0.40), load_components())
    con.start()
    try:
        with con.sim.access() as twin:
            assert twin.model.geom("rim_00").pos[2] - twin.model.geom("rim_00").size[2] == pytest.approx(
                1.15 + 0.20, abs=1e-4)  # the twin is built as asked
        m = con.machine
        m.step()
        assert m.wait(600.0) and m.state.value == "PERCEIVE", m.fault_reason  # PERCEIVE done, waiting for the next
        per = m.results[Phase.PERCEIVE]
        pm = per.plant_model
        fit = per.checks.as_built
        assert fit.model == "as_built"
        assert pm.manway_diameter_m.value == pytest.approx(fit.manway_diameter_m, abs=1e-5)  # the fit's, not the truth
        assert pm.manway_diameter_m.value == pytest.approx(0.40, abs=0.012)
        assert pm.manway_diameter_m.source == f"measured in run {m.run_id}" and pm.run_id == m.run_id
        assert pm.compartment_w == pytest.approx(tuple(per.compartment_w.array()))
        # the opening shrunk by 2 sigma of the radius and the centre, the height's the fit's own
        # (pooled over the agreeing frames: perception.wallfit.centre_z_sigma), not the fixed prior
        # (its size is a measurement: 4.6 mm in one suite run under load; the bench reports it)
        assert pm.manway_z_m.sigma == pytest.approx(fit.manway_z_sigma_m, abs=1e-5) and 0 < pm.manway_z_m.sigma < 0.02
        sig = np.sqrt((pm.manway_diameter_m.sigma / 2) ** 2 + pm.manway_y_m.sigma ** 2 + pm.manway_z_m.sigma ** 2)
        assert pm.opening_diameter_m <= pm.manway_diameter_m.value - 2 * pm.k_sigma * sig + 1e-9
        assert pm.opening_diameter_m < pm.manway_diameter_m.value - 0.003
        assert per.plant_model_id == PlantModel.design_prior().id  # PERCEIVE itself moved on the prior
        assert m.plant_model() is pm and con.motion.plant_model() is pm
        m.step()  # PLAN_BASE: its search on the plant model
        assert m.wait(600.0), m.fault_reason
        plan = m.results[Phase.PLAN_BASE]
        assert plan.plant_model_id == pm.id and plan.plant_model_source == pm.source
        con.log.flush()  # the rows are queued, written in order: read them once on disk
        logged = {r.name: r.payload for r in con.log.rows(run_id=m.log_run_id, kind="result", limit=10)}
        assert logged["PERCEIVE"]["plant_model"]["id"] == pm.id and logged["PLAN_BASE"]["plant_model_id"] == pm.id
    finally:
        con.close()
