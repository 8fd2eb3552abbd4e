"""The stack's versions come from the installed distributions."""

from importlib import metadata

import mujoco

from manway.twin.stack import describe, versions


def test_versions_are_the_installed_ones():
    v = versions()
    assert v["mujoco"] == mujoco.__version__ == metadata.version("mujoco")
    assert v["torch"].startswith("2.") and v["ompl"] == metadata.version("ompl")
    assert f"mujoco {mujoco.__version__}" in describe()
