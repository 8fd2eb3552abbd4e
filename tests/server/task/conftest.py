"""A real console per test, and the robot stood at a base pose with PERCEIVE's result
stood in for by the twin's own compartment pose (perception is tested in tests/perception)."""

import numpy as np
import pytest

from manway.server.task.components import load_components
from manway.server.task.console import Console
from manway.server.task.models import Phase
from manway.twin import constants as c
from manway.twin.scenario import Scenario
from manway.twin.transforms import planar
from tests.server.conftest import settings
from tests.server.sweep import perceived_as_truth


@pytest.fixture
def console(tmp_path):
    con = Console(settings(tmp_path), load_components())
    con.start()
    yield con
    con.close()


def at_base(con, base_c):
    """The nominal layout with the base at ``base_c`` (x, y, yaw in C); the results so far."""
    comp = c.COMPARTMENT_NOMINAL_W
    t = planar(*comp) @ planar(*base_c)
    with con.sim.access() as twin:
        twin.reset(scenario=Scenario(seed=None, compartment_pose=comp,
                                     robot_start=(t[0, 3], t[1, 3], float(np.arctan2(t[1, 0], t[0, 0])))))
    with con.sim.access() as twin:
        return {Phase.PERCEIVE: perceived_as_truth(twin)}
