"""As-built variants of the compartment load like the design, off it by what was asked."""

import pytest

from manway.twin import constants as c
from manway.twin.assets_gen import compartment_xml
from manway.twin.errors import InvalidInputError
from manway.twin.plant import scene_path
from manway.twin.twin import Twin


def test_an_as_built_scene_scales_the_compartment_and_keeps_the_design_untouched():
    assert scene_path() == c.SCENE_XML and compartment_xml() == c.COMPARTMENT_XML.read_text()
    t = Twin(scene_path(1.05, 0.40))
    try:
        wp, _ = t.site_pose(c.SITE_WAYPOINT)
        tc = t.compartment_transform()
        assert (wp - tc[:3, 3])[2] == pytest.approx(1.15 * 1.05, abs=1e-6)
        rim = t.model.geom("rim_00")  # the top segment: its inner face at the man-way's radius
        top = rim.pos[2] - rim.size[2]
        assert top - 1.15 * 1.05 == pytest.approx(0.20, abs=1e-4)
    finally:
        t.close()


def test_variants_out_of_range_raise():
    with pytest.raises(InvalidInputError, match="scale"):
        compartment_xml(1.5)
    with pytest.raises(InvalidInputError, match="manway_diameter_m"):
        compartment_xml(1.0, 0.9)

