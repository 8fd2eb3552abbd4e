"""The twin built from a site: the testbed's is today's compartment; two man-ways, a
divider and a seat per nozzle load and stand where the file says; the plant model's prior
is the site's."""

import numpy as np
import pytest

from manway.planning.irm import target_in_compartment
from manway.twin import constants as c
from manway.twin.assets_gen import compartment_xml, site_compartment_xml
from manway.twin.plant import site_scene_path
from manway.twin.plant_model import PlantModel
from manway.twin.site import attach_target, load_site
from manway.twin.twin import Twin


def test_the_testbed_site_writes_the_committed_compartment_line_for_line():
    committed = c.COMPARTMENT_XML.read_text()
    assert compartment_xml() == committed  # today's call path
    assert site_compartment_xml(load_site("testbed")).split("\n", 1)[1] == committed.split("\n", 1)[1]


def test_the_testbed_twin_from_its_site_has_the_committed_geoms(twin, tmp_path):
    s = load_site("testbed")
    t = Twin(site_scene_path(s, workdir=tmp_path), site=s)
    try:
        assert t.model.ngeom == twin.model.ngeom
        for g in range(twin.model.ngeom):
            a, b = twin.model.geom(g), t.model.geom(g)
            assert a.name == b.name and np.array_equal(a.size, b.size) and np.array_equal(a.pos, b.pos)
        assert str(site_scene_path(s, workdir=tmp_path)).startswith(str(tmp_path))  # never the source tree
    finally:
        t.close()


@pytest.mark.parametrize("name", ["two_16in_mirror", "two_50cm_deep"])
def test_two_manways_a_divider_and_each_seat_where_the_file_says(name, tmp_path):
    s = load_site(name)
    for m in s.manways:
        t = Twin(site_scene_path(s, m.id, workdir=tmp_path), site=s)
        try:
            mdl = t.model
            oy = m.center_m[0]
            # the job's man-way: its top rim segment's inner face at the radius, C at its centre
            rim = mdl.geom("rim_00")
            assert rim.pos[2] - rim.size[2] - m.center_m[1] == pytest.approx(m.diameter_m / 2, abs=1e-4)
            assert rim.pos[1] == pytest.approx(0.0, abs=1e-9) and rim.pos[0] == pytest.approx(m.wall_thickness_m / 2)
            other = next(o for o in s.manways if o.id != m.id)
            orim = mdl.geom(f"rim_{other.id}_00")
            assert orim.pos[1] == pytest.approx(other.center_m[0] - oy, abs=1e-6)
            assert orim.pos[2] - orim.size[2] - other.center_m[1] == pytest.approx(other.diameter_m / 2, abs=1e-4)
            div = mdl.geom("divider")
            assert div.pos[1] == pytest.approx(s.divider.y_m - oy) and 2 * div.size[1] == pytest.approx(0.05)
            # the attach target is the site's seat of this man-way; the other nozzle has its own
            want = attach_target(m.nozzle.seats[0], s.segments.size_m[2])
            want[1, 3] -= oy
            assert np.allclose(target_in_compartment(t), want, atol=2e-5)
            assert mdl.site(f"target_{other.id}") is not None
            # the wall between the openings is wall, not a hole: a point mid-way is inside a box
            mid_y = (other.center_m[0] - oy) / 2
            assert any(abs(mdl.geom(g).pos[1] - mid_y) <= mdl.geom(g).size[1]
                       and mdl.geom(g).name.startswith("wall_front") for g in range(mdl.ngeom))
        finally:
            t.close()


def test_the_plant_models_prior_is_the_sites():
    s = load_site("two_50cm_deep")
    p = PlantModel.design_prior(site=s)
    m = s.manway()
    assert p.manway_diameter_m.value == m.diameter_m and p.wall_thickness_m.value == m.wall_thickness_m
    assert p.manway_z_m.value == m.center_m[1] and p.wall_thickness_m.sigma == s.uncertainty.wall_thickness_m
    assert p.site == s.name and p.describe().startswith("design Ø0.50 m")
    # the wall beside the opening ends at the other man-way's surround (1.4 m off: 1.1 m)
    assert p.wall_span_y_m[1] == pytest.approx(1.1) and p.wall_span_y_m[0] == pytest.approx(-0.7)
    assert p.differs_from_design() == {"manway_diameter_m": 0.0, "manway_z_m": 0.0, "wall_thickness_m": 0.0}
    # the testbed's site gives the testbed's collision model
    tb = PlantModel.design_prior(site=load_site("testbed"))
    assert tb.geometry_id == PlantModel.design_prior().geometry_id


def test_the_plant_model_applies_to_a_two_manway_twins_checker(tmp_path):
    s = load_site("two_42cm_thin")
    t = Twin(site_scene_path(s, workdir=tmp_path), site=s)
    try:
        p = PlantModel.design_prior(site=s)
        t.checker.apply_plant(p)
        right = t.model.geom("wall_front_right")
        # the strip right of the job's opening reaches the cold man-way's surround, not past it
        assert right.pos[1] + right.size[1] == pytest.approx(0.8 - 0.3, abs=1e-6)
    finally:
        t.close()
