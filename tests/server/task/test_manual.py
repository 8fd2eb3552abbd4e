"""A manual command's check and its start are one: no run can begin between them."""

import pytest

from manway.twin.errors import StateError
from tests.server.conftest import client_for, settings


def test_no_run_starts_while_a_manual_command_is_verified_and_started(tmp_path):
    from manway.server.api.main import create_app

    with client_for(create_app(settings(tmp_path))) as c:
        machine = c.app.state.console.machine
        with machine.manual("move the arm"):
            with pytest.raises(StateError, match=r"a manual command \(move the arm\) is being verified"):
                machine.step()
            with pytest.raises(StateError, match="move the arm"):
                with machine.manual("switch the gripper"):
                    pass
        assert machine.step().state.value == "PERCEIVE"  # free again once the command has started
