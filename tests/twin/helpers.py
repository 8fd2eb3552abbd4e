"""Test helpers that drive the real twin (no stand-ins)."""

from __future__ import annotations

import numpy as np

from manway.planning.ik_numeric import solve_ik_numeric
from manway.twin.twin import Twin


def tool_down_pose(p_base: np.ndarray, yaw: float = 0.0) -> np.ndarray:
    """TCP pose (arm base frame) at ``p_base`` with the tool axis pointing down."""
    t = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    t[:3, :3] = np.array([[c, s, 0], [s, -c, 0], [0, 0, -1.0]])
    t[:3, 3] = p_base
    return t


def world_to_arm(twin: Twin, target_world: np.ndarray) -> np.ndarray:
    return np.linalg.inv(twin.arm_base_transform()) @ target_world


def move_and_settle(twin: Twin, q: np.ndarray, speed: float = 0.5, settle_s: float = 0.3) -> None:
    dur = twin.move_joints(q, speed)
    twin.step(int((dur + settle_s) / 0.002))


def ik_world(twin: Twin, target_world: np.ndarray, q0: np.ndarray) -> np.ndarray:
    q = solve_ik_numeric(world_to_arm(twin, target_world), q0)
    assert q is not None, "test set-up: IK found no solution"
    return q
