"""The distractor-rich scene: tools, cables, a second structure and occluders, laid out
around the compartment, and the wall textures the compartment can be given.

``scene_distractors.xml`` is the testbed of ``scene.xml`` plus the mocap bodies of
``distractors.xml``, all parked under the floor until :meth:`Distractors.lay_out` places
them. A layout keeps the robot's working area clear (the strip in front of the man-way
wall and the dam stand, C x in [-1.7, 0.3] m within 1.35 m of the man-way axis) and any
circle it is told to (the robot's base), so that a task run in this scene meets the
distractors in its views, not in its path. Occluders stay parked unless placed with
:meth:`Distractors.place_occluder` on the line of sight to the wall.

Poses are planar (x [m], y [m], yaw [rad]) in the world, as the scenario's.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from manway.twin import constants as c
from manway.twin.errors import InvalidInputError, UnknownNameError
from manway.twin.transforms import yaw_quat

SCENE_DISTRACTORS_XML = c.ASSETS_DIR / "scene_distractors.xml"
TOOLS = ("toolbox", "bucket", "pipe", "drill_case", "wrench")
CABLES = ("cable_a", "cable_b")
STRUCTURES = ("panel", "scaffold")
OCCLUDERS = ("cabinet", "column")
OBJECTS = TOOLS + CABLES + STRUCTURES + OCCLUDERS
# footprint radius [m] of each object, for keeping them apart and out of the clear zones
RADIUS_M = {"toolbox": 0.26, "bucket": 0.16, "pipe": 0.62, "drill_case": 0.25, "wrench": 0.17,
            "cable_a": 0.0, "cable_b": 0.0, "panel": 0.72, "scaffold": 0.62, "cabinet": 0.38,
            "column": 0.13}
OCCLUDER_HALF_WIDTH_M = {"cabinet": 0.30, "column": 0.12}  # across the line of sight
PARK_Z_M = -5.0
CLEAR_C = ((-1.7, 0.3), (-1.35, 1.35))  # the robot's working area in C: x range, y range [m]
# wall textures (distractors.xml): (texture, repeats per metre). The training data use the
# first group; the second is held out for the benchmark's "unseen texture" conditions.
WALL_TEXTURES_TRAIN = {"wall_plates": 1.0, "wall_rust": 2.0, "wall_brushed": 3.0, "wall_tiles": 2.5}
WALL_TEXTURES_HELD_OUT = {"wall_checker": 4.0, "wall_gradient": 0.6, "wall_hazard": 2.0}


@dataclass(frozen=True)
class WallLook:
    """How the compartment's steel looks: a texture of distractors.xml (None: the design's
    own) and the material colour ``rgb`` that multiplies it."""

    texture: str | None
    rgb: tuple[float, float, float]


def set_wall_look(model: mujoco.MjModel, look: WallLook, steel_texture: str = "steel_tex") -> None:
    """Give the wall material ``sg_steel`` a texture and colour (``look.texture`` None: the
    design's ``steel_tex``). Raises UnknownNameError for a texture the model lacks."""
    mat = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL, "sg_steel")
    name = steel_texture if look.texture is None else look.texture
    tex = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXTURE, name)
    if tex < 0:
        known = [model.texture(i).name for i in range(model.ntex)]
        raise UnknownNameError(f"no texture named {name!r}; valid: {known}")
    repeat = {**WALL_TEXTURES_TRAIN, **WALL_TEXTURES_HELD_OUT}.get(name)
    model.mat_texid[mat, mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex
    model.mat_texuniform[mat] = repeat is not None
    model.mat_texrepeat[mat] = (repeat, repeat) if repeat is not None else (1.0, 1.0)
    model.mat_rgba[mat, :3] = np.clip(np.asarray(look.rgb, float), 0.0, 1.0)


class Distractors:
    """The distractor bodies of a model (``Distractors.of`` gives None for a model without)."""

    def __init__(self, model: mujoco.MjModel, mocap: dict[str, int]):
        self.model, self.mocap = model, mocap

    @classmethod
    def of(cls, model: mujoco.MjModel) -> Distractors | None:
        ids = {}
        for name in OBJECTS:
            b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            if b < 0:
                return None
            ids[name] = int(model.body_mocapid[b])
        return cls(model, ids)

    def park(self, data: mujoco.MjData, names=OBJECTS) -> None:
        for n in names:
            self._check(n)
            data.mocap_pos[self.mocap[n]] = [0.0, 0.0, PARK_Z_M]
            data.mocap_quat[self.mocap[n]] = [1.0, 0.0, 0.0, 0.0]

    def place(self, data: mujoco.MjData, name: str, pose_w) -> None:
        """Put object ``name`` at the planar world pose ``pose_w`` (x [m], y [m], yaw [rad])."""
        self._check(name)
        x, y, yaw = (float(v) for v in pose_w)
        if not np.all(np.isfinite([x, y, yaw])):
            raise InvalidInputError(f"pose_w must be finite, got {pose_w}")
        data.mocap_pos[self.mocap[name]] = [x, y, 0.0]
        data.mocap_quat[self.mocap[name]] = yaw_quat(yaw)

    def touches(self, data: mujoco.MjData, name: str) -> list[str]:
        """The bodies (other than the world, whose floor it stands on) that object ``name``
        overlaps where it stands now: a placement that would knock the dam off its stand
        or push into the robot. Recomputes ``data``'s contacts (the next step does anyway)."""
        self._check(name)
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_collision(self.model, data)
        body = int(self.model.body_mocapid.tolist().index(self.mocap[name]))
        hit = set()
        for con in data.contact[: data.ncon]:
            b1, b2 = (int(self.model.geom_bodyid[g]) for g in (con.geom1, con.geom2))
            if body in (b1, b2) and con.dist < 0.0:
                other = b2 if b1 == body else b1
                if other != 0:
                    hit.add(self.model.body(other).name)
        return sorted(hit)

    def _check(self, name: str) -> None:
        if name not in self.mocap:
            raise UnknownNameError(f"no distractor named {name!r}; valid: {list(OBJECTS)}")

    def lay_out(self, data: mujoco.MjData, rng: np.random.Generator, t_world_c: np.ndarray,
                keep_clear=(), tools: int = 4, structures: int = 2, cables: int = 2) -> dict:
        """Park everything, then place ``tools`` tools, ``cables`` cables and ``structures``
        second structures around the compartment at world pose ``t_world_c`` (4 x 4), clear
        of its working area, of each other and of every ``keep_clear`` circle
        ``(x [m], y [m], r [m])`` (world). Returns {name: (x, y, yaw)} of what was placed."""
        self.park(data)
        placed: dict[str, tuple[float, float, float]] = {}
        circles = [tuple(map(float, k)) for k in keep_clear]
        cyaw = float(np.arctan2(t_world_c[1, 0], t_world_c[0, 0]))

        def to_world(xc, yc, yaw_c):
            p = t_world_c[:3, :3] @ np.array([xc, yc, 0.0]) + t_world_c[:3, 3]
            return float(p[0]), float(p[1]), float(yaw_c + cyaw)

        def free(name, xc, yc, pw) -> bool:
            r = RADIUS_M[name]
            (x0, x1), (y0, y1) = CLEAR_C
            if x0 - r < xc < x1 + r and y0 - r < yc < y1 + r:
                return False
            if xc > 0.0 and abs(yc) < 1.05 + r:  # the compartment itself
                return False
            for x, y, rc in circles:
                if np.hypot(pw[0] - x, pw[1] - y) < rc + r:
                    return False
            return all(np.hypot(pw[0] - q[0], pw[1] - q[1]) >= r + RADIUS_M[n] + 0.1
                       for n, q in placed.items() if RADIUS_M[n] > 0)

        def put(name, sample) -> None:
            for _ in range(60):
                xc, yc, yaw_c = sample()
                pw = to_world(xc, yc, yaw_c)
                if RADIUS_M[name] == 0 or free(name, xc, yc, pw):
                    self.place(data, name, pw)
                    placed[name] = pw
                    return

        sides = rng.permutation([-1.0, 1.0])
        for k, name in enumerate(rng.permutation(STRUCTURES)[:structures]):
            s = sides[k % 2]
            put(str(name), lambda s=s: (rng.uniform(-1.2, 0.4), s * rng.uniform(1.8, 2.8),
                                        rng.uniform(-0.5, 0.5)))
        for name in rng.permutation(TOOLS)[:tools]:
            put(str(name), lambda: (rng.uniform(-4.0, -0.3), rng.choice([-1, 1]) * rng.uniform(0.9, 2.6),
                                    rng.uniform(-np.pi, np.pi)))
        for name in rng.permutation(CABLES)[:cables]:
            put(str(name), lambda: (rng.uniform(-3.5, -0.8), rng.uniform(-1.8, 1.8), rng.uniform(-np.pi, np.pi)))
        mujoco.mj_kinematics(self.model, data)
        return placed

    def place_occluder(self, data: mujoco.MjData, name: str, t_world_cam: np.ndarray, t_world_c: np.ndarray,
                       share: float, side: float, gap_m: float = 0.6) -> tuple[float, float, float]:
        """Stand occluder ``name`` on the line of sight from the camera at ``t_world_cam``
        (4 x 4) to the man-way wall, ``gap_m`` [m] in front of the wall (at least 0.4 m from
        the camera), shifted across the line of sight so that it hides about ``share`` of the
        wall's width as the camera sees it, on the ``side`` (-1 right, +1 left of the
        man-way as seen from the camera). Returns the world pose it was put at."""
        if name not in OCCLUDERS:
            raise UnknownNameError(f"no occluder named {name!r}; valid: {list(OCCLUDERS)}")
        if not (0.0 < share < 1.0):
            raise InvalidInputError(f"share must be in (0, 1), got {share}")
        cam = t_world_cam[:3, 3]
        centre = t_world_c[:3, :3] @ np.array([0.0, 0.0, 0.0]) + t_world_c[:3, 3]
        sight = centre[:2] - cam[:2]
        dist = float(np.linalg.norm(sight))
        u = sight / dist
        across = np.array([-u[1], u[0]])  # left of the line of sight
        along = max(dist - gap_m, 0.4)
        scale = along / dist  # what the wall's width looks like at the occluder's distance
        half_wall = c.FRONT_WALL_HALF_WIDTH_M * scale
        hw = OCCLUDER_HALF_WIDTH_M[name]
        # the occluder's near edge covers ``share`` of the wall's projected width from its side
        offset = side * (half_wall - 2 * share * half_wall + hw)
        xy = cam[:2] + along * u + offset * across
        yaw = float(np.arctan2(u[1], u[0]))
        self.place(data, name, (xy[0], xy[1], yaw))
        mujoco.mj_kinematics(self.model, data)
        return float(xy[0]), float(xy[1]), yaw
