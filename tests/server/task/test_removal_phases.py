"""The removal's phases refuse in words where the segment is not as they need it, and
nothing moves or lets go: REACH without a segment locked on its seat, DETACH where the cups
cannot seal on the installed face (the seat lock stays on, the vacuum off), EXTRACT without
the segment held; TaskMachine.remove only from DONE. A real console; the whole removal
runs in tests/server/api/test_job.py."""

import threading

import numpy as np
import pytest

from manway.server.task.context import PhaseContext
from manway.server.task.phases.removal import detach, extract, reach
from manway.twin.errors import StateError, VerificationError
from tests.twin.test_segments import lock_on_seat


def test_the_removal_phases_refuse_in_words_and_nothing_moves_or_lets_go(console):
    twin = console.sim.twin
    home = twin.keyframe_arm_q("home")
    way = {"slot": 0, "insert_q": np.array([home, home + 0.01]), "lock_q": home + 0.01, "pick": None}
    ctx = PhaseContext(console.sim, console.motion, {}, threading.Event(), lambda *a, **k: None,
                       {"components": console.components}, scratch={"way_in": way})
    with pytest.raises(StateError, match="no way in of a segment"):
        detach(PhaseContext(console.sim, console.motion, {}, threading.Event(), lambda *a, **k: None, {}))
    with pytest.raises(VerificationError, match="REACH needs the segment locked on its seat; the dam is on_stand"):
        reach(ctx)
    with pytest.raises(VerificationError, match="EXTRACT needs the segment held by the gripper; it is on_stand"):
        extract(ctx)
    with console.sim.access() as t:
        lock_on_seat(t)
        q0 = t.state().q.copy()
    # the arm at home, far from the installed face: the cups cannot seal, the lock stays on
    with pytest.raises(VerificationError, match=r"the cups did not seal on the segment's installed face "
                                                r"\(the cups are off its face\); the seat lock stays on"):
        detach(ctx)
    with console.sim.access() as t:
        assert t.dam_state() == "attached" and not t.vacuum_on and not t.state().sealed
        assert np.max(np.abs(t.state().q - q0)) < 0.01  # held where it stood (the servo settles)
    with pytest.raises(StateError, match="cannot remove a segment in state IDLE: expected DONE"):
        console.machine.remove()
