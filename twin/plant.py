"""Scenes off the design, for testing perception against the plant rather than the drawing:
an as-built compartment (scaled, another man-way diameter) and, optionally, the distractor
set. The MJCF files go to a temporary directory (never into the source tree), one per
variant and process, and are loaded like the committed scene.
"""

from __future__ import annotations

import atexit
import functools
import shutil
import tempfile
from pathlib import Path

from manway.twin import constants as c
from manway.twin.assets_gen import compartment_xml
from manway.twin.errors import InvalidInputError

_FILES = ("scene.xml", "robot.xml", "distractors.xml", "scene_distractors.xml")


@functools.lru_cache(maxsize=1)
def _workdir() -> Path:
    d = Path(tempfile.mkdtemp(prefix="manway-plant-"))
    atexit.register(shutil.rmtree, d, True)
    return d


@functools.lru_cache(maxsize=32)
def scene_path(scale: float = 1.0, manway_diameter_m: float | None = None, distractors: bool = False,
               front_wall_thickness_m: float | None = None) -> Path:
    """The path of a scene MJCF whose compartment is built at ``scale`` with a man-way
    ``manway_diameter_m`` [m] across and a front wall ``front_wall_thickness_m`` [m] thick
    (see :func:`twin.assets_gen.compartment_xml`), with the distractor set if
    ``distractors``. The design is the committed ``scene.xml`` itself."""
    if scale == 1.0 and manway_diameter_m is None and front_wall_thickness_m is None:
        return c.ASSETS_DIR / ("scene_distractors.xml" if distractors else "scene.xml")
    if not isinstance(distractors, bool):
        raise InvalidInputError(f"distractors must be a bool, got {distractors!r}")
    d = _workdir() / f"s{scale:.4f}_d{manway_diameter_m or 0:.4f}_t{front_wall_thickness_m or 0:.4f}"
    d.mkdir(exist_ok=True)
    for name in _FILES:
        shutil.copy(c.ASSETS_DIR / name, d / name)
    (d / "compartment.xml").write_text(compartment_xml(scale, manway_diameter_m, front_wall_thickness_m))
    return d / ("scene_distractors.xml" if distractors else "scene.xml")
