"""The shift suite's two-man-way conditions: the plant each session is drawn (a second
opening beside the testbed's, or the mirrored site with the job at either man-way) is
fixed by its seed and stays within the stated offsets, and the second-opening site
validates and builds a twin with both openings where it says. No sessions here (those are
``manway bench perception --shift --conditions two_manways,mirror_16in``)."""

import numpy as np
import pytest

from manway.bench.perception_shift import (
    CONDITIONS,
    SECOND_OFFSETS_M,
    second_opening_site,
    site_geometry,
    site_twin,
)
from manway.twin import site as sites
from manway.twin.errors import InvalidInputError
from manway.twin.plant import site_scene_path
from manway.twin.twin import Twin


def _cond(name):
    return next(cd for cd in CONDITIONS if cd.name == name)


@pytest.mark.parametrize("offset_m", [0.8, -1.4])
def test_the_second_opening_site_validates_and_builds_both_openings(offset_m, tmp_path):
    s = second_opening_site(offset_m)
    tb = sites.testbed()  # (imported by module: pytest would collect a bare testbed)
    hot, cold = s.manway("hot"), s.manway("cold")
    assert cold.center_m == pytest.approx((offset_m, hot.center_m[1]))
    assert cold.diameter_m == hot.diameter_m == tb.manway().diameter_m
    # its seat placed as the job's is relative to it
    for a, b in zip(hot.nozzle.seats, cold.nozzle.seats, strict=True):
        assert np.subtract(b.face_center_m, a.face_center_m) == pytest.approx((0.0, offset_m, 0.0))
    # 0.9 m of wall beyond each opening, as the testbed has
    w = s.wall
    assert w.center_y_m - w.half_width_m == pytest.approx(min(0.0, offset_m) - 0.9)
    assert w.center_y_m + w.half_width_m == pytest.approx(max(0.0, offset_m) + 0.9)
    assert s.c_offset_y_m("cold") - s.c_offset_y_m() == pytest.approx(offset_m)
    t = Twin(site_scene_path(s, "hot", workdir=tmp_path), site=s)
    try:
        orim = t.model.geom("rim_cold_00")  # the other opening's rim, in the job's C
        assert orim.pos[1] == pytest.approx(offset_m, abs=1e-6)
        assert t.model.site("target_cold") is not None
    finally:
        t.close()


def test_a_second_opening_whose_surround_overlaps_the_jobs_is_refused():
    with pytest.raises(InvalidInputError, match="offset_m must be at least 0.65 m"):
        second_opening_site(0.5)


def test_each_sessions_plant_is_fixed_by_its_seed_and_within_the_offsets():
    two, mirror = _cond("two_manways"), _cond("mirror_16in")
    k2, km = CONDITIONS.index(two), CONDITIONS.index(mirror)
    g2 = [site_geometry(two, 25100 + i, k2) for i in range(24)]
    assert g2 == [site_geometry(two, 25100 + i, k2) for i in range(24)]
    assert all(name == "second_opening" and asked == "hot" for name, asked, _ in g2)
    offs = [off for _, _, off in g2]
    assert all(round(abs(o), 3) in SECOND_OFFSETS_M for o in offs)
    assert min(offs) < 0 < max(offs)  # both sides drawn
    site = sites.load_site("two_16in_mirror")
    gap = abs(site.c_offset_y_m("cold") - site.c_offset_y_m("hot"))
    gm = [site_geometry(mirror, 25100 + i, km) for i in range(24)]
    assert gm == [site_geometry(mirror, 25100 + i, km) for i in range(24)]
    assert {asked for _, asked, _ in gm} == {"hot", "cold"}  # the job at either
    for name, asked, off in gm:
        other = "cold" if asked == "hot" else "hot"
        assert name == "two_16in_mirror" and abs(off) == pytest.approx(gap)
        assert off == pytest.approx(site.c_offset_y_m(other) - site.c_offset_y_m(asked))
    assert site_geometry(_cond("nominal"), 25100, 0) is None


def test_a_mirror_sessions_twin_is_the_asked_man_ways():
    t, s = site_twin(("two_16in_mirror", "cold", -1.0))
    try:
        assert s.name == "two_16in_mirror" and t.site is s
        orim = t.model.geom("rim_hot_00")  # the other opening, as seen from the asked one's C
        assert orim.pos[1] == pytest.approx(s.c_offset_y_m("hot") - s.c_offset_y_m("cold"), abs=1e-6)
    finally:
        t.close()


def test_the_boxes_identification_predicts_depth_from_build_from_the_sites_mjcf():
    # the compartment MJCF names a default class for each segment slot ("seated", #26):
    # site_boxes declares every class it uses, or no two-man-way session could identify
    from manway.perception.openings import site_boxes

    site = sites.load_site("two_16in_mirror")
    hot, cold = site_boxes(site, "hot"), site_boxes(site, "cold")
    assert hot.shape[1] == 15 and len(hot) == len(cold) > 20
    assert not np.allclose(hot[:, :3], cold[:, :3])  # each man-way's C frame: the layouts mirrored
