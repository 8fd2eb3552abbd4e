"""Pose helpers: the planar error wraps headings, yaw and planar poses read 4 x 4 poses."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from manway.twin.transforms import planar, planar_error, planar_of, yaw_of

angles = st.floats(-4 * np.pi, 4 * np.pi, allow_nan=False)
coords = st.floats(-10, 10, allow_nan=False)


def test_planar_error_known_answers():
    assert planar_error((0, 0, 0), (3, 4, 0)) == pytest.approx((5.0, 0.0))
    assert planar_error((1, 1, np.radians(10)), (1, 1, np.radians(-20))) == pytest.approx((0.0, 30.0))


def test_headings_on_either_side_of_180_deg_are_close():
    a, b = (0, 0, np.radians(179.6)), (0, 0, np.radians(-179.8))
    assert planar_error(a, b).yaw_deg == pytest.approx(0.6)  # not 359.4
    assert planar_error(b, a).yaw_deg == pytest.approx(0.6)


@given(coords, coords, angles, coords, coords, angles)
def test_planar_error_is_symmetric_and_bounded(x1, y1, t1, x2, y2, t2):
    e, f = planar_error((x1, y1, t1), (x2, y2, t2)), planar_error((x2, y2, t2), (x1, y1, t1))
    assert e.translation_m == pytest.approx(f.translation_m) and e.yaw_deg == pytest.approx(f.yaw_deg, abs=1e-9)
    assert e.translation_m >= 0 and 0 <= e.yaw_deg <= 180


@given(angles)
def test_a_full_turn_is_no_error(t):
    assert planar_error((0, 0, t), (0, 0, t + 2 * np.pi)).yaw_deg == pytest.approx(0.0, abs=1e-6)


@given(coords, coords, st.floats(-np.pi + 1e-6, np.pi - 1e-6))
def test_planar_of_inverts_planar(x, y, t):
    assert planar_of(planar(x, y, t)) == pytest.approx([x, y, t], abs=1e-9)
    assert yaw_of(planar(x, y, t)[:3, :3]) == pytest.approx(t, abs=1e-9)


def test_planar_error_refuses_a_wrong_shape():
    with pytest.raises(ValueError):
        planar_error((0, 0), (0, 0, 0))
