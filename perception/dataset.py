"""Synthetic, domain-randomised training frames for the DOPE-style network, from the twin.

Each frame is a fresh scenario (:meth:`twin.twin.Twin.reset` with its own seed: compartment
pose, lighting, wall and floor colours) with more randomisation at render time: the colours
of every compartment material, the dam and the floor, the key light's colour, position and
the head light; and the viewpoint: the base is placed so that the colour camera stands
1-3.2 m from the man-way wall, within +-40 deg of its axis, heading at it within +-20 deg,
with the arm's pan and tilt joints jittered. A share of frames look away from the
compartment (no keypoints), so that the network learns to report nothing. The twin's
model holds no distractor objects, so there are none beyond the dam and its stand.

Frames are 1280 x 720 renders averaged down to the network's 256 x 144 input, stored with
their projected cuboid keypoints (full-frame pixels), the ground-truth pose and the camera.
Training seeds start at :data:`TRAIN_SEED0`; benchmarks and tests use seeds below it.
"""

from __future__ import annotations

import sys
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from perception.dope import downsample
from perception.pnp import compartment_keypoints_px
from twin import constants as c
from twin.camera import camera_pose_cv, intrinsics
from twin.errors import InvalidInputError
from twin.twin import Twin

TRAIN_SEED0 = 1_000_000
MATERIALS = ("sg_steel", "sg_rim", "sg_seat", "stand_blue", "dam_orange", "floor_mat", "nozzle_dark")
ARM_PAN, ARM_TILT = 0, 4  # joint indices jittered for the view


class Renderer:
    """Colour renders of the twin's D435i at 1280 x 720 (the settings of the twin's camera)."""

    def __init__(self, model: mujoco.MjModel):
        self.r = mujoco.Renderer(model, height=720, width=1280)
        self.r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        self.r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self.k = intrinsics(model, c.CAMERA_COLOR, 1280, 720)

    def color(self, data: mujoco.MjData) -> np.ndarray:
        self.r.update_scene(data, camera=c.CAMERA_COLOR)
        return self.r.render()

    def close(self) -> None:
        self.r.close()


def _randomise_appearance(twin: Twin, rng: np.random.Generator, base: dict) -> None:
    m = twin.model
    for name, rgba in base["mat"].items():
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MATERIAL, name)
        if name in ("sg_steel", "floor_mat"):  # the scenario already drew these; vary more
            rgb = np.clip(m.mat_rgba[i, :3] * rng.uniform(0.6, 1.4, 3), 0.03, 1.0)
        else:
            rgb = np.clip(rgba[:3] * rng.uniform(0.4, 1.5, 3) + rng.uniform(-0.15, 0.15, 3), 0.02, 1.0)
        m.mat_rgba[i, :3] = rgb
        m.mat_specular[i] = rng.uniform(0.0, 0.6)
    k = twin.ids.key_light
    m.light_diffuse[k] = np.clip(m.light_diffuse[k] * rng.uniform(0.7, 1.3, 3), 0.05, 1.5)
    m.light_pos[k] = m.light_pos[k] + rng.uniform(-1.5, 1.5, 3) * [1, 1, 0.3]
    m.vis.headlight.diffuse[:] = rng.uniform(0.0, 0.5) * np.ones(3)
    m.vis.headlight.ambient[:] = rng.uniform(0.0, 0.35) * np.ones(3)


def _place_view(twin: Twin, rng: np.random.Generator, negative: bool,
                dist_m: tuple[float, float] = (1.0, 3.2), bearing_deg: float = 40.0,
                heading_deg: float = 20.0) -> None:
    """Put the base and the arm where the camera sees the compartment (or looks away):
    ``dist_m`` from the wall, within ``bearing_deg`` of its axis, heading at it within
    ``heading_deg``."""
    m, d, ids = twin.model, twin.data, twin.ids
    tc = twin.compartment_transform()
    cyaw = np.arctan2(tc[1, 0], tc[0, 0])
    q_home = d.qpos[ids.arm_qpos].copy()
    for _ in range(200):
        dist = rng.uniform(*dist_m)
        bearing = rng.uniform(-np.radians(bearing_deg), np.radians(bearing_deg))
        aim = tc[:3, 3] + tc[:3, :3] @ np.array([0.0, rng.uniform(-0.5, 0.5), 0.0])
        cam_xy = aim[:2] + dist * np.array([-np.cos(cyaw + bearing), -np.sin(cyaw + bearing)])
        heading = np.arctan2(*(aim[:2] - cam_xy)[::-1]) + rng.uniform(-1, 1) * np.radians(heading_deg)
        if negative:
            heading += rng.choice([-1, 1]) * rng.uniform(np.radians(70), np.radians(180))
        q = q_home.copy()
        q[ARM_PAN] += rng.uniform(-1, 1) * np.radians(8)
        q[ARM_TILT] += rng.uniform(-1, 1) * np.radians(10)
        d.qpos[ids.arm_qpos] = q
        # the camera sits ~0.93 m ahead of the base in the home pose: put the base behind it
        d.qpos[ids.base_qpos] = [cam_xy[0] - 0.93 * np.cos(heading), cam_xy[1] - 0.93 * np.sin(heading), heading]
        mujoco.mj_kinematics(m, d)
        cam = camera_pose_cv(d, c.CAMERA_COLOR)[:3, 3]
        local = tc[:3, :3].T @ (cam - tc[:3, 3])
        if local[0] < -0.6 and np.hypot(*(cam[:2] - aim[:2])) <= 3.3:  # in front, in range
            break
    mujoco.mj_forward(m, d)


def perception_view(twin: Twin, seed: int, dist_m: tuple[float, float] = (1.3, 2.6)) -> None:
    """A benchmark/test scene: the scenario of ``seed`` (keep it below :data:`TRAIN_SEED0`)
    with the robot where it would stop to perceive, the camera 1.3-2.6 m from the man-way
    wall (inside the depth camera's 3 m range over the whole wall), within +-30 deg of
    its axis, heading at it within +-10 deg."""
    twin.reset(int(seed))
    _place_view(twin, np.random.default_rng([int(seed), 17]), False, dist_m, 30.0, 10.0)


def generate(out: Path | str, n_frames: int, seed0: int = TRAIN_SEED0, negatives: float = 0.06,
             progress: bool = True) -> Path:
    """Render ``n_frames`` randomised frames (seeds ``seed0`` ...) into ``out`` (.npz):
    ``images`` (N, 144, 256, 3) uint8, ``keypoints`` (N, 9, 2) full-frame pixels,
    ``visible`` (N, 9) bool, ``t_world_c`` and ``t_world_cam`` (N, 4, 4), ``seeds`` (N,)."""
    if n_frames <= 0:
        raise InvalidInputError(f"n_frames must be positive, got {n_frames}")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    twin = Twin()
    rend = Renderer(twin.model)
    base = {"mat": {n: twin.model.mat_rgba[mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_MATERIAL, n)].copy()
                    for n in MATERIALS}}
    light0 = (twin.model.vis.headlight.diffuse.copy(), twin.model.vis.headlight.ambient.copy())
    imgs = np.zeros((n_frames, 144, 256, 3), np.uint8)
    kps = np.zeros((n_frames, 9, 2), np.float32)
    vis = np.zeros((n_frames, 9), bool)
    t_wc = np.zeros((n_frames, 4, 4))
    t_wcam = np.zeros((n_frames, 4, 4))
    seeds = np.arange(seed0, seed0 + n_frames)
    for i in tqdm(range(n_frames), desc="pose dataset", file=sys.stderr, disable=not progress):
        rng = np.random.default_rng(seeds[i])
        for name, rgba in base["mat"].items():  # undo the last frame's extra randomisation
            twin.model.mat_rgba[mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_MATERIAL, name)] = rgba
        twin.model.vis.headlight.diffuse[:], twin.model.vis.headlight.ambient[:] = light0
        twin.reset(int(seeds[i]))
        _randomise_appearance(twin, rng, base)
        negative = rng.random() < negatives
        _place_view(twin, rng, negative)
        imgs[i] = downsample(rend.color(twin.data))
        t_wcam[i] = camera_pose_cv(twin.data, c.CAMERA_COLOR)
        t_wc[i] = twin.compartment_transform()
        uv, z = compartment_keypoints_px(rend.k, t_wcam[i], t_wc[i])
        kps[i] = np.where(np.isfinite(uv), uv, 0.0)
        inside = (uv[:, 0] > -40) & (uv[:, 0] < 1320) & (uv[:, 1] > -40) & (uv[:, 1] < 760)
        vis[i] = (z > 0.1) & inside & (not negative or z[8] > 0.1 and inside[8])
    rend.close()
    twin.close()
    np.savez(out, images=imgs, keypoints=kps, visible=vis, t_world_c=t_wc, t_world_cam=t_wcam,
             seeds=seeds, k_color=np.array([rend.k.fx, rend.k.fy, rend.k.cx, rend.k.cy]))
    return out
