"""The site file: the shipped sites load; a bad file gets every problem at once, each with
its field, its value and the rule."""

from pathlib import Path

import numpy as np
import pytest

from manway.twin import constants as c
from manway.twin.errors import NotFoundError
from manway.twin.site import SITES_DIR, SiteError, attach_target, load_site, parse_site, reachable_base_poses

SHIPPED = sorted(p.stem for p in SITES_DIR.glob("*.toml"))
TESTBED = (SITES_DIR / "testbed.toml").read_text()


def test_four_sites_are_shipped_and_load():
    assert len(SHIPPED) >= 4 and "testbed" in SHIPPED
    sizes, walls, spacings = set(), set(), []
    for name in SHIPPED:
        s = load_site(name)
        assert len(s.sha256) == 64 and Path(s.path).is_file()
        for m in s.manways:
            sizes.add(m.diameter_m)
            walls.add(m.wall_thickness_m)
        if len(s.manways) == 2:
            assert s.divider is not None
            spacings.append(abs(s.manways[0].center_m[0] - s.manways[1].center_m[0]))
    assert {0.40, 0.42, 0.45, 0.50} <= sizes and min(walls) <= 0.08 and max(walls) >= 0.15
    assert min(spacings) == pytest.approx(0.8) and max(spacings) == pytest.approx(1.4)


def test_the_testbed_is_the_constants():
    s = load_site("testbed")
    m = s.manway()
    assert m.diameter_m == c.MANWAY_DIAMETER_M and m.wall_thickness_m == c.WALL_THICKNESS_M
    assert m.center_m == (0.0, c.MANWAY_CENTER_C[2])
    assert np.allclose(s.job_seat().face_center_m, c.SEAT_FACE_CENTER_C)
    assert s.job_seat().tilt_deg == c.SEAT_TILT_DEG
    assert tuple(s.segments.size_m) == c.DAM_SIZE_M and s.segments.mass_kg == c.DAM_MASS_KG
    assert s.stands[0].center_m == tuple(c.STAND_CENTER_C)
    assert (s.floor.x_m, s.floor.y_m) == c.SITE_FLOOR_C_M


def test_the_mirror_site_is_a_mirror_image():
    s = load_site("two_16in_mirror")
    hot, cold = s.manway("hot"), s.manway("cold")
    y0 = s.divider.y_m
    assert hot.center_m[0] - y0 == pytest.approx(-(cold.center_m[0] - y0)) and hot.center_m[1] == cold.center_m[1]
    a, b = hot.nozzle.seats[0].face_center_m, cold.nozzle.seats[0].face_center_m
    assert (a[0], a[2]) == (b[0], b[2]) and a[1] - y0 == pytest.approx(-(b[1] - y0))


def _with(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, old
    return text.replace(old, new)


def test_five_bad_fields_give_five_clear_errors_at_once():
    bad = TESTBED
    bad = _with(bad, "diameter_m = 0.45", "diameter_m = 0.32")  # too small for the segment
    bad = _with(bad, "face_center_m = [0.3975, 0.12, 0.7697]", "face_center_m = [0.3975, 0.78, 0.7697]")  # in the wall
    bad = _with(bad, "mass_kg = 2.5", "mass_kg = -1.0")  # a negative mass
    bad = _with(bad, 'grip_face = "+z"', 'grip_face = "top"')  # not a face
    bad = _with(bad, "manway_center_z_m = 0.003", "manway_center_z_m = 0.3")  # a 1-sigma of 0.3 m
    with pytest.raises(SiteError) as e:
        parse_site(bad, "bad.toml")
    fields = [p.field for p in e.value.problems]
    assert sorted(fields) == sorted(["manways[0].diameter_m", "manways[0].nozzle.seats[0].face_center_m",
                                     "segments.mass_kg", "segments.grip_face", "uncertainty.manway_center_z_m"])
    text = str(e.value)
    assert text.startswith("site bad.toml: 5 problems:")
    assert "0.32" in text and "too small for the segment" in text and "60 mm needed" in text
    assert "0.78" in text and "inside chamber 'hot' with 0.05 m to its walls" in text
    assert "-1.0" in text and "greater than 0" in text
    assert "'top'" in text and "'+z' or '-z'" in text
    assert "0.3" in text and "less than or equal to 0.05" in text


def test_layout_rules_name_field_value_and_rule():
    two = (SITES_DIR / "two_16in_mirror.toml").read_text()
    bad = _with(two, "center_m = [0.50, 1.15]", "center_m = [-0.20, 1.15]")  # onto the hot man-way
    bad = _with(bad, "[divider]\ny_m = 0.0", "[divider]\ny_m = -0.45")  # across the hot opening
    with pytest.raises(SiteError) as e:
        parse_site(bad)
    lines = [p.line() for p in e.value.problems]
    assert any(ln.startswith("manways[1].center_m = [-0.2, 1.15]: overlaps man-way 'hot'") for ln in lines), lines
    assert any(ln.startswith("divider.y_m = -0.45: the divider crosses the opening of man-way 'hot'")
               for ln in lines), lines


def test_a_seat_out_of_reach_of_every_base_pose_on_the_floor_is_refused():
    # the floor ends 1.6 m before the wall: the arm (1.3 m reach) cannot get to the seat
    bad = _with(TESTBED, "x_m = [-5.0, 1.5]", "x_m = [-5.0, -1.6]")
    with pytest.raises(SiteError) as e:
        parse_site(bad)
    by_field = {p.field: p for p in e.value.problems}
    p = by_field["manways[0].nozzle.seats[0].face_center_m"]
    assert "no base pose on the floor" in p.rule and p.value == [0.3975, 0.12, 0.7697]
    assert "stands[0].center_m" in by_field  # the stand is off that floor too
    # a keep-out zone over the whole working area does the same
    zone = '[[floor.keep_out]]\nname = "scaffold"\nx_m = [-2.0, -0.3]\ny_m = [-1.0, 1.0]\nreason = "x"\n'
    bad = _with(TESTBED, "keep_out = []\n", "") + zone
    with pytest.raises(SiteError, match="no base pose on the floor"):
        parse_site(bad)


def test_unknown_and_missing_sections_are_named():
    bad = _with(TESTBED, "[segments]", "[segmentz]")
    with pytest.raises(SiteError) as e:
        parse_site(bad)
    fields = {p.field for p in e.value.problems}
    assert fields == {"segmentz", "segments"}
    with pytest.raises(SiteError, match="not valid TOML"):
        parse_site("name = ")
    with pytest.raises(NotFoundError, match="shipped sites"):
        load_site("no_such_site")


def test_the_attach_target_and_the_reach_count():
    s = load_site("testbed")
    t = attach_target(s.job_seat(), s.segments.size_m[2])
    n = np.array([-np.sin(np.deg2rad(30)), 0, np.cos(np.deg2rad(30))])  # the seat's face normal
    assert np.allclose(t[:3, 3], c.SEAT_FACE_CENTER_C + n * (c.SEAT_STANDOFF_M + c.DAM_SIZE_M[2]))
    assert np.allclose(t[:3, 2], -n)  # the tool axis into the face
    assert reachable_base_poses(s.floor, s.job_seat(), 0.03, s.manway()) > 0


def test_the_two_segment_testbed_has_a_seat_a_segment_beside_the_testbeds():
    s = load_site("testbed_two")
    base = load_site("testbed")
    m = s.manway()
    assert s.segments.count == 2 == len(m.nozzle.seats)
    assert m.nozzle.seats[0] == base.job_seat() and m.model_dump() != base.manway().model_dump()
    a, b = (np.array(x.face_center_m) for x in m.nozzle.seats)
    assert (a[0], a[2]) == (b[0], b[2]) and np.linalg.norm(a - b) >= 2 * c.SEAT_PLATE_HALF_M[1]  # plates apart
    for k, seat in enumerate(m.nozzle.seats):
        assert reachable_base_poses(s.floor, seat, s.segments.size_m[2], m) > 0, k


def test_more_segments_than_seats_and_overlapping_seats_are_refused():
    two = (SITES_DIR / "testbed_two.toml").read_text()
    with pytest.raises(SiteError) as e:
        parse_site(_with(two, "count = 2", "count = 3"), "three.toml")
    assert [p.field for p in e.value.problems] == ["segments.count"]
    assert "a segment a seat: man-way 'hot''s nozzle has 2 seat(s)" in str(e.value)
    with pytest.raises(SiteError) as e:
        parse_site(_with(two, "[0.3975, -0.17, 0.7697]", "[0.3975, 0.0, 0.7697]"), "overlap.toml")
    assert [p.field for p in e.value.problems] == ["manways[0].nozzle.seats[1].face_center_m"]
    assert "0.120 m from seat 0's centre" in str(e.value) and "at least 0.18 m" in str(e.value)
