"""Table 4's figures: the paper's error rates and the run-history summary."""

import numpy as np
import pytest

from manway.server.task.table4 import error_rates, history, rate_record


def test_error_rate_is_relative_to_the_distance_and_yaw_travelled():
    start, truth = [0.0, 0.0, 0.0], [2.0, 0.0, np.deg2rad(10)]
    t, y = error_rates(start, truth, [2.02, 0.0, np.deg2rad(10.5)])
    assert t == pytest.approx(1.0) and y == pytest.approx(5.0)
    assert rate_record(start, [2.0, 0.0, 0.001], [2.0, 0.0, 0.0]).orientation_pct is None  # no yaw to compare


def test_history_averages_successful_phases_and_counts_outcomes():
    rows = [(1, "PERCEIVE", {"ok": True, "error_rate_pct": {"translation_pct": 1.0, "orientation_pct": 2.0}}),
            (1, "NAVIGATE", {"ok": True, "error_rate_pct": {"translation_pct": 0.5, "orientation_pct": None}}),
            (1, "INSERT", {"ok": True}),
            (2, "PERCEIVE", {"ok": True, "error_rate_pct": {"translation_pct": 3.0, "orientation_pct": 4.0}}),
            (2, "INSERT", {"ok": False, "error": "refused"}),
            (3, "PERCEIVE", {"ok": False, "error": "no pose"})]
    h = history(rows, {1: "DONE", 2: "FAULT", 3: "FAULT", 4: "INSERT"})  # run 4 is still going
    assert h["perception_translation_pct"] == 2.0 and h["perception_orientation_pct"] == 3.0
    assert h["navigation_translation_pct"] == 0.5 and h["navigation_orientation_pct"] is None
    assert h["trajectory_success"] == [1, 2] and h["task_success"] == [1, 3]


def test_history_of_nothing_is_empty_not_zero():
    h = history([], {})
    assert h["perception_translation_pct"] is None and h["task_success"] == [0, 0]
