"""Legs of followed paths: where the arm is on them, the rest of them, the way back."""

import numpy as np
import pytest

from manway.server.task.paths import Leg, back_along, cut_loops, locate, remaining
from manway.twin.errors import InvalidInputError, StateError


def line(a, b, n=11):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a + np.linspace(0, 1, n)[:, None] * (b - a)


A, B, C = np.zeros(6), np.r_[0.5, np.zeros(5)], np.r_[0.5, 0.5, np.zeros(4)]


def test_the_rest_of_a_plan_starts_where_the_arm_stands():
    legs = [Leg(line(A, B), 0.01, 0.5, label="one"), Leg(line(B, C), 0.0, 0.2, True, "two")]
    q = line(A, B)[4] + 0.002
    rest = remaining(legs, q)
    assert len(rest) == 2 and np.allclose(rest[0].qs[0], q) and np.allclose(rest[0].qs[1], line(A, B)[5])
    assert rest[1] is legs[1] and rest[0].margin_m == 0.01 and rest[1].ignore_free_dam


def test_the_way_back_reverses_every_leg_under_its_own_conditions():
    legs = [Leg(line(A, B), 0.01, 0.5, label="one"), Leg(line(B, C), 0.0, 0.2, True, "two")]
    q = line(B, C)[6]
    back = back_along(legs, q)
    assert [leg.label for leg in back] == ["back along two", "back along one"]
    assert np.allclose(back[0].qs[0], q) and np.allclose(back[0].qs[-1], B) and back[0].ignore_free_dam
    assert np.allclose(back[1].qs[0], B) and np.allclose(back[1].qs[-1], A) and back[1].margin_m == 0.01


def test_a_descent_and_its_lift_cancel_on_the_way_back():
    down, up = line(B, C), line(C, B)  # a lift retraces the descent
    legs = [Leg(line(A, B), 0.01, 0.5, label="approach"), Leg(down, 0.0, 0.1, True, "descent"),
            Leg(up, 0.0, 0.3, label="lift")]
    q = up[3]  # stopped part-way up
    back = back_along(legs, q)
    pts = np.vstack([leg.qs for leg in back])
    assert np.max(pts[:, 1]) <= q[1] + 1e-9  # never down to the bottom again
    assert np.allclose(pts[-1], A)


def test_cut_loops_keeps_a_path_without_loops():
    p = line(A, B)
    assert (cut_loops(p) == np.arange(len(p))).all()
    loop = np.vstack([line(A, B), line(B, A)[1:], line(A, C)[1:]])
    kept = loop[cut_loops(loop)]
    assert np.allclose(kept, line(A, C))


def test_an_arm_away_from_the_path_cannot_rejoin_it():
    legs = [Leg(line(A, B), 0.01, 0.5)]
    with pytest.raises(StateError, match="from the nearest point of the path it followed"):
        locate(legs, C)
    with pytest.raises(StateError, match="no path has been followed"):
        locate([], A)
    with pytest.raises(InvalidInputError, match=r"shape \(K, 6\)"):
        Leg(np.zeros((3, 5)), 0.01, 0.5)
