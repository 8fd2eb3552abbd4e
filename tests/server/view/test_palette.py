"""The one state-to-colour table (static/palette.json): every task state has its level,
normal operation is grey, and the 3D view's paths are calm (no red in normal operation)."""

from __future__ import annotations

import pytest

from manway.server.task.models import TaskState
from manway.server.view.palette import palette, view_rgb


def test_every_state_has_a_level_and_only_the_abnormal_ones_are_coloured():
    p = palette()
    assert set(p["states"]) == {s.value for s in TaskState}
    assert {p["states"][s] for s in ("ESTOP", "FAULT")} == {"alarm"}
    assert {p["states"][s] for s in ("HOLD", "STOPPED")} == {"attention"}
    for level in ("normal", "active"):  # greys: the channels within 0x20 of each other
        for colour in p["levels"][level].values():
            rgb = [int(colour[i:i + 2], 16) for i in (1, 3, 5)]
            assert max(rgb) - min(rgb) <= 0x20, (level, colour)


def test_the_executed_path_is_not_red_and_an_unknown_layer_is_named():
    r, g, b = view_rgb("executed path")
    assert r - max(g, b) < 40
    with pytest.raises(KeyError, match="planned path"):
        view_rgb("nope")
