"""Synthetic, domain-randomised training frames for the DOPE-style network, from the twin,
and the placement of the robot for a view (training, benchmarks, tests).

Views: :func:`place_camera` puts the base so that the colour camera itself stands at the
requested floor position and heading, from the camera's offset in the base frame for the
arm's pose (read after MuJoCo has updated the camera: reading it before, as an earlier
version did, put the camera ~0.26 m farther from the wall than asked).

Training frames (:func:`generate`) cover what a plant shows: each frame a fresh scenario
(:meth:`twin.twin.Twin.reset` with its own seed: compartment pose, lighting, wall and
floor colours) in the distractor scene (``twin/assets/scene_distractors.xml``: tools,
cables, a second structure in 70 % of frames), with the colours of every compartment
material, the dam, the floor, the key light's colour, position and the head light
randomised, the wall textured (one of the training textures of
:data:`twin.distractors.WALL_TEXTURES_TRAIN`) in 40 % of frames and dark (5-20 %
reflectance) in 12 %, an occluder (a cabinet or a column) in front of the wall hiding
5-45 % of its width in 25 %; the camera 0.8-4 m from the man-way wall, within +-60 deg of
its axis, heading at it within +-20 deg, with the arm's pan and tilt joints jittered. A
share of frames look away from the compartment (no keypoints), so that the network learns
to report nothing. The held-out wall textures
(:data:`twin.distractors.WALL_TEXTURES_HELD_OUT`) never appear in training.

Frames are 1280 x 720 renders averaged down to the network's 256 x 144 input, stored with
their projected cuboid keypoints (full-frame pixels), the ground-truth pose and the camera.
Training seeds start at :data:`TRAIN_SEED0`; benchmarks and tests use seeds below it.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from manway.perception.dope import downsample
from manway.perception.pnp import compartment_keypoints_px
from manway.twin import constants as c
from manway.twin import distractors as dis
from manway.twin.camera import camera_pose_cv, intrinsics, resolution
from manway.twin.errors import InvalidInputError
from manway.twin.model import Ids
from manway.twin.twin import Twin

TRAIN_SEED0 = 1_000_000
MATERIALS = ("sg_steel", "sg_rim", "sg_seat", "stand_blue", "dam_orange", "floor_mat", "nozzle_dark")
ARM_PAN, ARM_TILT = 0, 4  # joint indices jittered for the view
VIEW_KEY = "perceive"  # the arm's pose for perceiving


@dataclass(frozen=True)
class TrainingMix:
    """Shares of the training frames with each kind of plant condition."""

    dist_m: tuple[float, float] = (0.8, 4.0)
    bearing_deg: float = 60.0
    heading_deg: float = 20.0
    negatives: float = 0.06
    distractors: float = 0.7
    textured_wall: float = 0.4
    dark_wall: float = 0.12
    occluder: float = 0.25


class Renderer:
    """Colour renders of the twin's D435i at the size the MJCF gives it (1280 x 720, the
    settings of the twin's camera)."""

    def __init__(self, model: mujoco.MjModel):
        w, h = resolution(model, c.CAMERA_COLOR)
        self.r = mujoco.Renderer(model, height=h, width=w, max_geom=1000)
        self.r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        self.r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self.k = intrinsics(model, c.CAMERA_COLOR, w, h)

    def color(self, data: mujoco.MjData) -> np.ndarray:
        self.r.update_scene(data, camera=c.CAMERA_COLOR)
        return self.r.render()

    def close(self) -> None:
        self.r.close()


def view_arm_q(twin: Twin, pan_rad: float = 0.0, tilt_rad: float = 0.0) -> np.ndarray:
    """The arm's perceiving pose (the ``perceive`` keyframe) with its pan (joint 1) and
    tilt (joint 5, + looks further down) joints turned by the given angles [rad]."""
    k = mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_KEY, VIEW_KEY)
    q = twin.model.key_qpos[k][twin.ids.arm_qpos].copy()
    q[ARM_PAN] += pan_rad
    q[ARM_TILT] += tilt_rad
    return q


def camera_in_base(model: mujoco.MjModel, q_arm: np.ndarray) -> np.ndarray:
    """The colour camera's pose (4 x 4, OpenCV) in the base frame for the arm at ``q_arm``
    [rad], from the model's kinematics (a scratch state: nothing live changes)."""
    d = mujoco.MjData(model)
    ids = Ids.of(model)
    d.qpos[ids.arm_qpos] = q_arm
    mujoco.mj_kinematics(model, d)
    mujoco.mj_camlight(model, d)  # camera poses are computed here, not in mj_kinematics
    return camera_pose_cv(d, c.CAMERA_COLOR)


def base_pose_for_camera(model: mujoco.MjModel, q_arm: np.ndarray, cam_xy, heading_rad: float) -> np.ndarray:
    """The planar base pose (x [m], y [m], yaw [rad]) that puts the colour camera at
    ``cam_xy`` (2,) [m] (world) with its optical axis heading ``heading_rad`` [rad] (the
    axis projected on the floor), the arm at ``q_arm``."""
    cam = camera_in_base(model, q_arm)
    off, fwd = cam[:2, 3], cam[:2, 2]
    yaw = heading_rad - float(np.arctan2(fwd[1], fwd[0]))
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    base = np.asarray(cam_xy, float) - rot @ off
    return np.array([base[0], base[1], yaw])


def place_camera(twin: Twin, cam_xy, heading_rad: float, q_arm: np.ndarray) -> np.ndarray:
    """Put the arm at ``q_arm`` [rad] and the base where the colour camera stands at
    ``cam_xy`` (2,) [m] (world) with its optical axis heading ``heading_rad`` [rad]
    (:func:`base_pose_for_camera`). Updates the state (``mj_forward``); returns the
    camera's world pose (4 x 4, OpenCV)."""
    m, d, ids = twin.model, twin.data, twin.ids
    d.qpos[ids.arm_qpos] = q_arm
    d.qpos[ids.base_qpos] = base_pose_for_camera(m, q_arm, cam_xy, heading_rad)
    mujoco.mj_forward(m, d)
    return camera_pose_cv(d, c.CAMERA_COLOR)


def place_view(twin: Twin, dist_m: float, bearing_rad: float, heading_off_rad: float = 0.0,
               aim_lateral_m: float = 0.0, pan_rad: float = 0.0, tilt_rad: float = 0.0) -> np.ndarray:
    """Stand the colour camera ``dist_m`` [m] (on the floor) from a point of the man-way
    wall's face (``aim_lateral_m`` along it from the man-way's foot), ``bearing_rad`` off the
    wall's normal, heading at that point turned by ``heading_off_rad``; arm at
    :func:`view_arm_q`. Returns the camera's world pose (4 x 4)."""
    tc = twin.compartment_transform()
    cyaw = float(np.arctan2(tc[1, 0], tc[0, 0]))
    aim = tc[:3, 3] + tc[:3, :3] @ np.array([0.0, aim_lateral_m, 0.0])
    cam_xy = aim[:2] - dist_m * np.array([np.cos(cyaw + bearing_rad), np.sin(cyaw + bearing_rad)])
    heading = float(np.arctan2(*(aim[:2] - cam_xy)[::-1])) + heading_off_rad
    return place_camera(twin, cam_xy, heading, view_arm_q(twin, pan_rad, tilt_rad))


def _random_view(twin: Twin, rng: np.random.Generator, dist_m, bearing_deg: float, heading_deg: float,
                 negative: bool = False) -> np.ndarray:
    dist = rng.uniform(*dist_m)
    bearing = rng.uniform(-1, 1) * np.radians(bearing_deg)
    heading = rng.uniform(-1, 1) * np.radians(heading_deg)
    if negative:
        heading += rng.choice([-1, 1]) * rng.uniform(np.radians(70), np.radians(180))
    return place_view(twin, dist, bearing, heading, rng.uniform(-0.5, 0.5),
                      rng.uniform(-1, 1) * np.radians(8), rng.uniform(-20, 10) * np.pi / 180)


def perception_view(twin: Twin, seed: int, dist_m: tuple[float, float] = (1.3, 2.6)) -> None:
    """A benchmark/test scene: the scenario of ``seed`` (keep it below :data:`TRAIN_SEED0`)
    with the robot where it would stop to perceive, the colour camera 1.3-2.6 m from the
    man-way wall (inside the depth camera's 3 m range over the whole wall), within +-30 deg
    of its axis, heading at it within +-10 deg."""
    twin.reset(int(seed))
    _random_view(twin, np.random.default_rng([int(seed), 17]), dist_m, 30.0, 10.0)


def _randomise_appearance(twin: Twin, rng: np.random.Generator, base: dict, mix: TrainingMix) -> None:
    m = twin.model
    for name, rgba in base["mat"].items():
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MATERIAL, name)
        if name in ("sg_steel", "floor_mat"):  # the scenario already drew these; vary more
            rgb = np.clip(m.mat_rgba[i, :3] * rng.uniform(0.6, 1.4, 3), 0.03, 1.0)
        else:
            rgb = np.clip(rgba[:3] * rng.uniform(0.4, 1.5, 3) + rng.uniform(-0.15, 0.15, 3), 0.02, 1.0)
        m.mat_rgba[i, :3] = rgb
        m.mat_specular[i] = rng.uniform(0.0, 0.6)
    steel = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MATERIAL, "sg_steel")
    u = rng.random()
    if u < mix.textured_wall:
        tex = str(rng.choice(list(dis.WALL_TEXTURES_TRAIN)))
        dis.set_wall_look(m, dis.WallLook(tex, tuple(rng.uniform(0.6, 1.0, 3))))
    elif u < mix.textured_wall + mix.dark_wall:
        dis.set_wall_look(m, dis.WallLook(None, tuple(rng.uniform(0.05, 0.2) * rng.uniform(0.8, 1.2, 3))))
    else:
        dis.set_wall_look(m, dis.WallLook(None, tuple(m.mat_rgba[steel, :3])))
    k = twin.ids.key_light
    m.light_diffuse[k] = np.clip(m.light_diffuse[k] * rng.uniform(0.7, 1.3, 3), 0.05, 1.5)
    m.light_pos[k] = m.light_pos[k] + rng.uniform(-1.5, 1.5, 3) * [1, 1, 0.3]
    m.vis.headlight.diffuse[:] = rng.uniform(0.0, 0.5) * np.ones(3)
    m.vis.headlight.ambient[:] = rng.uniform(0.0, 0.35) * np.ones(3)


def generate(out: Path | str, n_frames: int, seed0: int = TRAIN_SEED0, mix: TrainingMix | None = None,
             progress: bool = True) -> Path:
    """Render ``n_frames`` randomised frames (seeds ``seed0`` ...) into ``out`` (.npz):
    ``images`` (N, 144, 256, 3) uint8, ``keypoints`` (N, 9, 2) full-frame pixels,
    ``visible`` (N, 9) bool, ``t_world_c`` and ``t_world_cam`` (N, 4, 4), ``seeds`` (N,)."""
    if n_frames <= 0:
        raise InvalidInputError(f"n_frames must be positive, got {n_frames}")
    mix = TrainingMix() if mix is None else mix
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    twin = Twin(dis.SCENE_DISTRACTORS_XML)
    rend = Renderer(twin.model)
    m = twin.model
    base = {"mat": {n: m.mat_rgba[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MATERIAL, n)].copy()
                    for n in MATERIALS}}
    light0 = (m.vis.headlight.diffuse.copy(), m.vis.headlight.ambient.copy())
    imgs = np.zeros((n_frames, 144, 256, 3), np.uint8)
    kps = np.zeros((n_frames, 9, 2), np.float32)
    vis = np.zeros((n_frames, 9), bool)
    t_wc = np.zeros((n_frames, 4, 4))
    t_wcam = np.zeros((n_frames, 4, 4))
    seeds = np.arange(seed0, seed0 + n_frames)
    for i in tqdm(range(n_frames), desc="pose dataset", file=sys.stderr, disable=not progress):
        rng = np.random.default_rng(seeds[i])
        for name, rgba in base["mat"].items():  # undo the last frame's extra randomisation
            m.mat_rgba[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MATERIAL, name)] = rgba
        m.vis.headlight.diffuse[:], m.vis.headlight.ambient[:] = light0
        twin.reset(int(seeds[i]))
        _randomise_appearance(twin, rng, base, mix)
        negative = rng.random() < mix.negatives
        cam = _random_view(twin, rng, mix.dist_m, mix.bearing_deg, mix.heading_deg, negative)
        if rng.random() >= mix.distractors:
            twin.distractors.park(twin.data, dis.TOOLS + dis.CABLES + dis.STRUCTURES)
        else:  # re-lay them clear of where the robot now stands
            twin.distractors.lay_out(twin.data, rng, twin.compartment_transform(),
                                     keep_clear=[(*twin.base_pose()[:2], 0.9)])
        if not negative and rng.random() < mix.occluder:
            twin.distractors.place_occluder(twin.data, str(rng.choice(dis.OCCLUDERS)), cam,
                                            twin.compartment_transform(), rng.uniform(0.05, 0.45),
                                            float(rng.choice([-1.0, 1.0])), rng.uniform(0.3, 1.2))
        mujoco.mj_forward(m, twin.data)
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
