"""Load the scene and look names up once: ids of joints, actuators, sites, bodies, geoms."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from manway.twin import constants as c
from manway.twin.errors import UnknownNameError


def load_model(path: Path | str = c.SCENE_XML) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(path))


@functools.lru_cache(maxsize=1)
def _scene() -> mujoco.MjModel:
    return load_model()


def keyframe_arm_q(name: str, model: mujoco.MjModel | None = None) -> np.ndarray:
    """The arm's joint positions (6,) [rad], joint_1..joint_6, of the MJCF keyframe
    ``name`` (``home``, ``stow``, ``perceive``; UnknownNameError lists them) in ``model``
    (default: the scene, loaded once per process)."""
    m = _scene() if model is None else model
    k = lookup(m, mujoco.mjtObj.mjOBJ_KEY, name)
    adr = [m.jnt_qposadr[lookup(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in c.ARM_JOINTS]
    return m.key_qpos[k][adr].copy()


def lookup(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    """Id of a named element, or UnknownNameError listing the names that exist."""
    i = mujoco.mj_name2id(model, kind, name)
    if i < 0:
        count = {mujoco.mjtObj.mjOBJ_BODY: model.nbody, mujoco.mjtObj.mjOBJ_JOINT: model.njnt,
                 mujoco.mjtObj.mjOBJ_SITE: model.nsite, mujoco.mjtObj.mjOBJ_CAMERA: model.ncam,
                 mujoco.mjtObj.mjOBJ_GEOM: model.ngeom, mujoco.mjtObj.mjOBJ_KEY: model.nkey,
                 mujoco.mjtObj.mjOBJ_ACTUATOR: model.nu, mujoco.mjtObj.mjOBJ_EQUALITY: model.neq}
        names = [mujoco.mj_id2name(model, kind, j) for j in range(count.get(kind, 0))]
        raise UnknownNameError(f"no {kind.name[6:].lower()} named {name!r}; "
                               f"valid: {[n for n in names if n]}")
    return i


@dataclass(frozen=True)
class Ids:
    """Indices into qpos/qvel/ctrl and ids of the named elements the twin uses."""

    arm_qpos: np.ndarray
    arm_dof: np.ndarray
    arm_ctrl: np.ndarray
    base_qpos: np.ndarray
    base_dof: np.ndarray
    base_ctrl: np.ndarray
    dam_qpos: int
    dam_dof: int
    tcp: int
    waypoint: int
    target: int
    seat: int
    dam_grip: int
    stand_top: int
    arm_base_body: int
    gripper_body: int
    compartment_body: int
    dam_body: int
    seat_body: int
    eq_suction: int
    eq_seat_lock: int
    robot_bodies: np.ndarray
    robot_geoms: np.ndarray
    env_geoms: np.ndarray
    key_light: int
    wall_matid: int
    floor_matid: int

    @classmethod
    def of(cls, m: mujoco.MjModel) -> Ids:
        obj = mujoco.mjtObj
        j = [lookup(m, obj.mjOBJ_JOINT, n) for n in c.ARM_JOINTS]
        bj = [lookup(m, obj.mjOBJ_JOINT, n) for n in c.BASE_JOINTS]
        dam_j = lookup(m, obj.mjOBJ_JOINT, c.JOINT_DAM)
        base = lookup(m, obj.mjOBJ_BODY, c.BODY_BASE)
        comp = lookup(m, obj.mjOBJ_BODY, c.BODY_COMPARTMENT)
        robot_bodies = np.array([b for b in range(m.nbody) if m.body_rootid[b] == base])
        # collision geoms; group 5 holds query-only geoms (the held dam), never physical
        coll = [g for g in range(m.ngeom) if (m.geom_contype[g] or m.geom_conaffinity[g]) and m.geom_group[g] != 5]
        robot_geoms = np.array([g for g in coll if m.geom_bodyid[g] in set(robot_bodies)])
        env_geoms = np.array([g for g in coll if m.body_rootid[m.geom_bodyid[g]] == comp])
        return cls(
            arm_qpos=np.array([m.jnt_qposadr[i] for i in j]),
            arm_dof=np.array([m.jnt_dofadr[i] for i in j]),
            arm_ctrl=np.array([lookup(m, obj.mjOBJ_ACTUATOR, n) for n in c.ARM_ACTUATORS]),
            base_qpos=np.array([m.jnt_qposadr[i] for i in bj]),
            base_dof=np.array([m.jnt_dofadr[i] for i in bj]),
            base_ctrl=np.array([lookup(m, obj.mjOBJ_ACTUATOR, n) for n in c.BASE_ACTUATORS]),
            dam_qpos=int(m.jnt_qposadr[dam_j]),
            dam_dof=int(m.jnt_dofadr[dam_j]),
            tcp=lookup(m, obj.mjOBJ_SITE, c.SITE_TCP),
            waypoint=lookup(m, obj.mjOBJ_SITE, c.SITE_WAYPOINT),
            target=lookup(m, obj.mjOBJ_SITE, c.SITE_TARGET),
            seat=lookup(m, obj.mjOBJ_SITE, c.SITE_SEAT),
            dam_grip=lookup(m, obj.mjOBJ_SITE, c.SITE_DAM_GRIP),
            stand_top=lookup(m, obj.mjOBJ_SITE, "stand_top"),
            arm_base_body=lookup(m, obj.mjOBJ_BODY, "arm_base"),
            gripper_body=lookup(m, obj.mjOBJ_BODY, c.BODY_GRIPPER),
            compartment_body=comp,
            dam_body=lookup(m, obj.mjOBJ_BODY, c.BODY_DAM),
            seat_body=lookup(m, obj.mjOBJ_BODY, c.BODY_SEAT),
            eq_suction=lookup(m, obj.mjOBJ_EQUALITY, c.EQ_SUCTION),
            eq_seat_lock=lookup(m, obj.mjOBJ_EQUALITY, c.EQ_SEAT_LOCK),
            robot_bodies=robot_bodies,
            robot_geoms=robot_geoms,
            env_geoms=env_geoms,
            key_light=mujoco.mj_name2id(m, obj.mjOBJ_LIGHT, "key_light"),
            wall_matid=mujoco.mj_name2id(m, obj.mjOBJ_MATERIAL, "sg_steel"),
            floor_matid=mujoco.mj_name2id(m, obj.mjOBJ_MATERIAL, "floor_mat"),
        )
