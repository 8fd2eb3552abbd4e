"""The job's procedure: its steps from a site, their order, and the progress record."""

import pytest

from manway.server.task.procedure import (
    INSTALL_SEGMENT,
    REMOVE_SEGMENT,
    Action,
    JobKind,
    JobProgress,
    StepState,
    build_procedure,
)
from manway.twin.errors import InvalidInputError, StateError, UnknownNameError
from manway.twin.site import Site, load_site

PAPER = ("PERCEIVE", "PLAN_BASE", "NAVIGATE", "PICK", "INSERT", "ATTACH", "RETRACT")


def _three_segments(name: str = "two_16in_mirror") -> Site:
    """A shipped two-man-way site with a three-segment dam: every nozzle given three seats,
    0.2 m apart across the man-way's axis (the site refuses seats whose segments overlap)."""
    raw = load_site(name).model_dump(exclude={"sha256", "path"})
    raw["segments"]["count"] = 3
    for m in raw["manways"]:
        s0 = m["nozzle"]["seats"][0]
        x, y, z = s0["face_center_m"]
        m["nozzle"]["seats"] = [dict(s0, face_center_m=[x, y + dy, z]) for dy in (0.0, 0.2, -0.2)]
    return Site.model_validate(raw)


def test_the_papers_task_is_the_install_job_of_the_testbeds_one_segment():
    p = build_procedure(load_site("testbed"))
    assert p.kind == JobKind.INSTALL and p.segments == 1 and p.manways == ("hot",)
    assert tuple(s.action.value for s in p.steps) == PAPER
    assert [s.index for s in p.steps] == list(range(7))
    assert not any(s.removal for s in p.steps)


def test_a_full_job_installs_in_order_and_removes_the_last_one_in_first():
    site = _three_segments()
    p = build_procedure(site, "full", ["hot", "cold"])
    inst = [s for s in p.steps if not s.removal]
    rem = [s for s in p.steps if s.removal]
    assert len(inst) == len(rem) == 2 * (3 + 3 * 4)
    # the installation: hot then cold, segments 0, 1, 2 on each, four steps a segment
    assert [s.manway for s in inst[:15]] == ["hot"] * 15 and inst[15].manway == "cold"
    assert [s.segment for s in inst[3:15:4]] == [0, 1, 2]
    assert tuple(s.action for s in inst[3:7]) == INSTALL_SEGMENT
    # the removal: cold first (where the base is), segments 2, 1, 0
    assert rem[0].manway == "cold" and rem[-1].manway == "hot"
    assert [s.segment for s in rem[3:15:4]] == [2, 1, 0]
    assert tuple(s.action for s in rem[3:7]) == REMOVE_SEGMENT
    assert len(p.of_segment("hot", 1)) == 8
    assert "segment 2 of 3" in p.steps[7].text and "hot" in p.steps[8].text


@pytest.mark.parametrize("kind, manways, error, words", [
    ("repair", None, UnknownNameError, "valid: ['install', 'remove', 'full']"),
    ("install", ["hot", "warm"], UnknownNameError, "no man-way ['warm']; it has ['hot', 'cold']"),
    ("install", [], InvalidInputError, "expected at least one"),
    ("remove", ["cold", "cold"], InvalidInputError, "['cold'] more than once"),
])
def test_a_bad_job_is_refused_naming_what_was_expected(kind, manways, error, words):
    with pytest.raises(error) as e:
        build_procedure(load_site("two_16in_mirror"), kind, manways)
    assert words in str(e.value)


def test_a_dam_with_more_segments_than_seats_is_refused_naming_the_field():
    raw = load_site("two_42cm_thin").model_dump(exclude={"sha256", "path"})
    raw["segments"]["count"] = 2
    with pytest.raises(ValueError) as e:  # the site file itself refuses it (twin/site.py), before any job
        Site.model_validate(raw)
    assert "segments.count = 2" in str(e.value) and "man-way 'cold''s nozzle has 1 seat(s)" in str(e.value)


def test_progress_runs_steps_in_order_and_goes_on_from_a_stopped_step():
    p = build_procedure(_three_segments(), "install", ["hot"])
    g = JobProgress.start(p)
    assert g.current == 0
    for i in range(5):
        g = g.mark(i, "running", 10.0 + i).mark(i, "done", 10.5 + i)
    assert g.current == 5 and p.steps[5].action == Action.ATTACH
    g = g.mark(5, StepState.RUNNING, 20.0).mark(5, StepState.STOPPED, 21.0, "operator stop")
    assert g.current == 5 and g.steps[5].reason == "operator stop"
    with pytest.raises(StateError, match="step 5"):  # a later step cannot start before it
        g.mark(6, "running", 22.0)
    with pytest.raises(StateError, match="can become \\['running'\\]"):
        g.mark(5, "done", 22.0)
    g = g.mark(5, "running", 23.0).mark(5, "done", 24.0)
    assert g.steps[5].attempts == 2 and g.seated() == {"hot": [0]}
    # the record survives a restart (it is what the run log keeps)
    again = JobProgress.model_validate_json(g.model_dump_json())
    assert again == g and again.current == 6


def test_a_removal_starts_with_the_dam_seated_and_empties_the_seats():
    p = build_procedure(_three_segments(), "remove", ["hot"])
    g = JobProgress.start(p)
    assert g.seated() == {"hot": [0, 1, 2]}
    for i in range(len(p.steps)):
        g = g.mark(i, "running", float(i)).mark(i, "done", i + 0.5)
    assert g.done and g.seated() == {"hot": []}
    with pytest.raises(StateError, match="done"):
        g.mark(0, "running", 99.0)
