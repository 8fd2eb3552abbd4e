"""Scenes off the design, for testing perception against the plant rather than the drawing:
an as-built compartment (scaled, another man-way diameter) and, optionally, the distractor
set; and the scene of a site file (:func:`site_scene_path`, :mod:`twin.site`). The MJCF
files go to a temporary directory (never into the source tree), one per variant and
process, and are loaded like the committed scene.
"""

from __future__ import annotations

import atexit
import functools
import shutil
import tempfile
from pathlib import Path

from manway.twin import constants as c
from manway.twin.assets_gen import compartment_xml, site_compartment_xml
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


def site_scene_path(site, manway_id: str | None = None, distractors: bool = False,
                    workdir: Path | None = None) -> Path:
    """The path of the scene MJCF of ``site`` (:class:`twin.site.Site`) for the job at the
    man-way ``manway_id`` (None: the job's), written into ``workdir`` (default: this
    process's temporary folder; never the source tree): the compartment from the site
    (:func:`twin.assets_gen.site_compartment_xml`), the robot and the rest of the scene the
    committed files', the segment's mass the site's."""
    if not isinstance(distractors, bool):
        raise InvalidInputError(f"distractors must be a bool, got {distractors!r}")
    mid = site.manway(manway_id).id
    key = (site.sha256 or site.name)[:16]
    d = Path(workdir) if workdir is not None else _workdir()
    d = d / f"site_{site.name}_{key}_{mid}"
    d.mkdir(parents=True, exist_ok=True)
    for name in _FILES:
        text = (c.ASSETS_DIR / name).read_text()
        if name.startswith("scene") and site.segments.mass_kg != c.DAM_MASS_KG:
            old = f'mass="{c.DAM_MASS_KG:g}"'
            if text.count(old) != 1:
                raise InvalidInputError(f"{name}: the dam's mass attribute {old} is not found once")
            text = text.replace(old, f'mass="{site.segments.mass_kg:g}"')
        (d / name).write_text(text)
    (d / "compartment.xml").write_text(site_compartment_xml(site, mid))
    return d / ("scene_distractors.xml" if distractors else "scene.xml")
