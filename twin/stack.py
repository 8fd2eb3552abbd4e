"""The software stack a figure was measured on: versions of the components every result
depends on, so a benchmark's JSON, a campaign report or the served console can be traced to
the MuJoCo, numpy, torch, Open3D and OMPL that produced it."""

from __future__ import annotations

import functools
import platform
from importlib import metadata

# distribution name on PyPI -> the key in the record
COMPONENTS = {
    "manway": "manway",
    "mujoco": "mujoco",
    "numpy": "numpy",
    "torch": "torch",
    "open3d": "open3d",
    "ompl": "ompl",
    "scipy": "scipy",
    "stable-baselines3": "stable_baselines3",
    "fastapi": "fastapi",
    "viser": "viser",
}


@functools.cache
def versions() -> dict[str, str]:
    """``{"python": ..., "mujoco": ..., ...}``: each component's installed version, or
    ``"not installed"``. Read from the installed distributions' metadata (no imports)."""
    out = {"python": platform.python_version()}
    for dist, key in COMPONENTS.items():
        try:
            out[key] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[key] = "not installed"
    return out


def describe() -> str:
    """One line for reports: ``mujoco 4.2.0, numpy 2.4.6, ...``."""
    return ", ".join(f"{k} {v}" for k, v in versions().items())
