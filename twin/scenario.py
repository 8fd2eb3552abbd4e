"""Scenario randomisation from a seed: the same seed gives the same scene."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from manway.twin import constants as c


@dataclass(frozen=True)
class Scenario:
    """One randomised testbed layout. Planar poses are (x [m], y [m], yaw [rad]) in W."""

    seed: int | None
    compartment_pose: tuple[float, float, float]
    robot_start: tuple[float, float, float]
    light_intensity: float = 1.0  # scale of the key light's diffuse colour
    light_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wall_rgb: tuple[float, float, float] = (0.75, 0.78, 0.82)
    floor_rgb: tuple[float, float, float] = (0.42, 0.44, 0.46)
    dam_offset_m: tuple[float, float] = (0.0, 0.0)  # placement of the dam on its stand
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


def nominal() -> Scenario:
    """The layout of the MJCF as written: no randomisation."""
    return Scenario(seed=None, compartment_pose=c.COMPARTMENT_NOMINAL_W,
                    robot_start=c.ROBOT_START_NOMINAL_W)


def sample(seed: int, appearance: bool = True) -> Scenario:
    """Draw a layout (and, if ``appearance``, lighting and colours) from ``seed``."""
    rng = np.random.default_rng(seed)
    jc, jr = np.array(c.COMPARTMENT_JITTER), np.array(c.ROBOT_START_JITTER)
    comp = np.array(c.COMPARTMENT_NOMINAL_W) + rng.uniform(-1, 1, 3) * jc
    start = np.array(c.ROBOT_START_NOMINAL_W) + rng.uniform(-1, 1, 3) * jr
    kw: dict = {}
    if appearance:
        kw = dict(
            light_intensity=float(rng.uniform(0.55, 1.3)),
            light_offset_m=tuple(float(v) for v in rng.uniform(-1.0, 1.0, 3)),
            wall_rgb=tuple(float(v) for v in rng.uniform(0.45, 0.9, 3)),
            floor_rgb=tuple(float(v) for v in rng.uniform(0.2, 0.6, 3)),
        )
    dam = tuple(float(v) for v in rng.uniform(-0.01, 0.01, 2))
    return Scenario(seed=seed, compartment_pose=tuple(float(v) for v in comp),
                    robot_start=tuple(float(v) for v in start), dam_offset_m=dam, **kw)
