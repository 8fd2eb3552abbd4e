"""The MuJoCo digital twin of the nozzle-dam testbed."""

import os

# Headless rendering through EGL unless the caller chose another backend first.
os.environ.setdefault("MUJOCO_GL", "egl")

from manway.twin.errors import ManwayError  # noqa: E402

__all__ = ["ManwayError"]
