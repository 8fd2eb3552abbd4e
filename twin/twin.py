"""The twin: one small class that owns MjModel/MjData and checks every command at its boundary.

Control runs inside :meth:`Twin.step`: the arm's joint servo (MuJoCo position actuators
with gravity compensation through the actuators, plus an integral term for the payload)
tracks a reference that a minimum-jerk profile or a verified trajectory moves within the
M1013 velocity limits; the base follows twist commands as a differential drive with
speed and acceleration limits; the suction gripper seals only on a face of the dam.
Commands that are malformed or outside limits raise and change nothing.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import mujoco
import numpy as np

from manway.twin import constants as c
from manway.twin import scenario as scn
from manway.twin.assets_gen import segment_slot
from manway.twin.camera import RGBDCamera, RGBDFrame
from manway.twin.collision import CollisionChecker, refit_body_bvh
from manway.twin.distractors import Distractors
from manway.twin.errors import InvalidInputError, LimitError, StateError, check_finite
from manway.twin.model import Ids, keyframe_arm_q, load_model, lookup
from manway.twin.transforms import mat_to_quat, quat_to_mat, rotation_angle_deg, yaw_quat

DAM_STATES = ("on_stand", "held", "attached", "loose")
BRAKE_GAIN_1_S = 50.0  # standing base: velocity command per metre (radian) of creep
REST_QVEL = 1e-3  # at rest below this speed of every joint and free body [rad/s or m/s]


def check_speed(speed: float, name: str = "speed") -> float:
    """``speed``, a fraction of the velocity limits in [MIN_SPEED_FRACTION, 1], else
    InvalidInputError naming the range."""
    if not (np.isfinite(speed) and c.MIN_SPEED_FRACTION <= speed <= 1):
        raise InvalidInputError(f"{name} must be in [{c.MIN_SPEED_FRACTION:g}, 1] (a fraction of the velocity "
                                f"limits), got {speed}")
    return float(speed)


def check_joint_positions(name: str, q) -> np.ndarray:
    """``q`` as a (6,) array [rad] within the joint limits, else InvalidInputError (shape,
    non-finite) or LimitError naming the joint and its range; never clipped."""
    q = check_finite(name, q, (6,))
    lo, hi = c.JOINT_LIMITS_RAD[:, 0], c.JOINT_LIMITS_RAD[:, 1]
    bad = np.flatnonzero((q < lo) | (q > hi))
    if bad.size:
        i = int(bad[0])
        raise LimitError(f"{name}[{i}] ({c.ARM_JOINTS[i]}) = {q[i]:.6f} rad is outside "
                         f"[{lo[i]:.6f}, {hi[i]:.6f}] rad")
    return q


@dataclass(frozen=True)
class TwinState:
    """A snapshot of the twin. Poses are position [m] + quaternion wxyz in the world."""

    time_s: float
    q: np.ndarray
    qdot: np.ndarray
    q_ref: np.ndarray
    base_pose: np.ndarray  # x [m], y [m], yaw [rad]
    base_twist: np.ndarray  # v [m/s], omega [rad/s]
    tcp_pos: np.ndarray
    tcp_quat: np.ndarray
    vacuum_on: bool
    sealed: bool
    vacuum_kpa: float
    dam_state: str
    dam_pos: np.ndarray
    dam_quat: np.ndarray
    arm_moving: bool
    stopped: bool

    def to_dict(self) -> dict:
        out = {}
        for k, v in self.__dict__.items():
            out[k] = v.tolist() if isinstance(v, np.ndarray) else v
        return out


@dataclass(frozen=True)
class AttachResult:
    locked: bool
    position_error_m: float
    angle_error_deg: float


class Twin:
    """The stepping MuJoCo twin of the testbed."""

    def __init__(self, xml_path=c.SCENE_XML, margin_m: float = 0.01, site=None):
        # the site it was built from (twin.site.Site; twin.plant.site_scene_path); None: the
        # testbed's constants. The plant model's design prior comes from it (twin.plant_model)
        self.site = site
        self.model = load_model(xml_path)
        self.data = mujoco.MjData(self.model)
        self.ids = Ids.of(self.model)
        self._key = {k: lookup(self.model, mujoco.mjtObj.mjOBJ_KEY, k) for k in c.KEYFRAMES}
        self._light0 = (self.model.light_pos[self.ids.key_light].copy(),
                        self.model.light_diffuse[self.ids.key_light].copy())
        self._camera: RGBDCamera | None = None
        self._guard_camera = None
        self._close_camera = None
        self._intruder_mocap = int(self.model.body_mocapid[lookup(self.model, mujoco.mjtObj.mjOBJ_BODY, "intruder")])
        self._intruder_park = self.model.body_pos[lookup(self.model, mujoco.mjtObj.mjOBJ_BODY, "intruder")].copy()
        self._render_pool: ThreadPoolExecutor | None = None
        self.checker = CollisionChecker(self.model, margin_m)
        # the segments in place: each seat's slot geom of the compartment and where the MJCF
        # parks it (the checker's record of the compiled model), by the seat's index
        parked = {name: (pos, quat) for name, pos, _, quat, _ in self.checker.segment_slots()}
        self._slots = {k: (lookup(self.model, mujoco.mjtObj.mjOBJ_GEOM, segment_slot(k)), *parked[segment_slot(k)])
                       for k in range(len(parked))}
        # the job's nozzle's seat bodies by slot (the compartment writes the job's seats first,
        # in slot order: twin.assets_gen.site_layout); the seat lock engages at the first empty one
        n_job = 1 if site is None else len(site.manway().nozzle.seats)
        bodies = [b for b in range(self.model.nbody)
                  if (mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, b) or "") == c.BODY_SEAT
                  or (mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, b) or "").startswith(c.BODY_SEAT + "_")]
        ok = len(bodies) >= n_job and bodies[0] == self.ids.seat_body
        self._seat_bodies = bodies[:n_job] if ok else [self.ids.seat_body]
        self.distractors = Distractors.of(self.model)  # None unless the distractor scene
        self.rng = np.random.default_rng(0)
        self.slip = 0.0  # fraction of commanded wheel motion lost (fault injection)
        self.scenario = scn.nominal()
        self.reset()

    # --- scene --------------------------------------------------------------------------
    def reset(self, seed: int | None = None, scenario: scn.Scenario | None = None,
              appearance: bool = True) -> scn.Scenario:
        """Reset to the ``home`` keyframe in a scenario drawn from ``seed`` (nominal if None)."""
        if scenario is None:
            scenario = scn.nominal() if seed is None else scn.sample(int(seed), appearance)
        m, d, ids = self.model, self.data, self.ids
        mujoco.mj_resetDataKeyframe(m, d, self._key["home"])
        cx, cy, cyaw = scenario.compartment_pose
        m.body_pos[ids.compartment_body] = [cx, cy, 0.0]
        m.body_quat[ids.compartment_body] = yaw_quat(cyaw)
        d.qpos[ids.base_qpos] = scenario.robot_start
        pos0, dif0 = self._light0
        m.light_pos[ids.key_light] = pos0 + np.array(scenario.light_offset_m)
        m.light_diffuse[ids.key_light] = dif0 * scenario.light_intensity
        if ids.wall_matid >= 0:
            m.mat_rgba[ids.wall_matid, :3] = scenario.wall_rgb
        if ids.floor_matid >= 0:
            m.mat_rgba[ids.floor_matid, :3] = scenario.floor_rgb
        d.eq_active[ids.eq_suction] = 0
        d.eq_active[ids.eq_seat_lock] = 0
        d.mocap_pos[self._intruder_mocap] = self._intruder_park
        self._park_segments()
        mujoco.mj_kinematics(m, d)
        if self.distractors is not None:  # the distractor scene: a layout from the seed
            rng = np.random.default_rng([0 if scenario.seed is None else int(scenario.seed), 7717])
            self.distractors.lay_out(d, rng, self.compartment_transform(),
                                     keep_clear=[(*scenario.robot_start[:2], 1.0)])
        self._dam_on_stand(scenario)  # the dam lies on its stand, grip face up
        mujoco.mj_forward(m, d)
        self.scenario = scenario
        self.rng = np.random.default_rng(None if scenario.seed is None else scenario.seed + 7919)
        q = d.qpos[ids.arm_qpos].copy()
        self._q_ref = q.copy()
        self._qd_ref = np.zeros(6)
        self._profile: tuple[np.ndarray, np.ndarray] | None = None  # (times, q) of a motion
        self._profile_t0 = 0.0
        self._integral = np.zeros(6)
        self._twist_cmd = np.zeros(2)
        self._twist = np.zeros(2)
        self._brake_pose: np.ndarray | None = None
        self._odom = np.array(scenario.robot_start, float)
        self._vacuum_on = False
        self._leaking = False
        self._vacuum_kpa = 0.0
        self._stopped = False
        self.slip = 0.0
        d.ctrl[ids.arm_ctrl] = q
        d.ctrl[ids.base_ctrl] = 0.0
        self.checker.sync(m, d)
        return scenario

    # --- stepping ---------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.data.time)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps of ``TIMESTEP_S`` with the controllers in the loop."""
        if not isinstance(n, (int, np.integer)) or n < 0:
            raise InvalidInputError(f"n must be a non-negative integer, got {n!r}")
        for _ in range(n):
            self._control()
            mujoco.mj_step(self.model, self.data)
            self._gripper_update()

    def _control(self) -> None:
        d, ids, dt = self.data, self.ids, c.TIMESTEP_S
        if self._profile is not None:
            times, qs = self._profile
            t = d.time - self._profile_t0
            if t >= times[-1]:
                self._q_ref, self._qd_ref, self._profile = qs[-1].copy(), np.zeros(6), None
            else:
                k = int(np.searchsorted(times, t, side="right")) - 1
                h = times[k + 1] - times[k]
                self._qd_ref = (qs[k + 1] - qs[k]) / h
                self._q_ref = qs[k] + self._qd_ref * (t - times[k])
        q = d.qpos[ids.arm_qpos]
        err = self._q_ref - q
        self._integral = np.clip(self._integral + err * dt, -0.02, 0.02)
        # position actuators give kp (ctrl - q) - kv qdot: shifting ctrl by kv/kp qd_ref makes
        # it a PD on (q_ref, qd_ref), and ki/kp times the error integral carries the payload
        kp, kv, ki = c.SERVO_KP_NM_RAD, c.SERVO_KD_NMS_RAD, c.SERVO_KI_NM_RAD_S
        d.ctrl[ids.arm_ctrl] = self._q_ref + kv / kp * self._qd_ref + ki / kp * self._integral
        # base: ramp the twist within the acceleration limits, then drive as a diff drive
        lim = np.array([c.BASE_MAX_ACCEL_M_S2, c.BASE_MAX_YAW_ACCEL_RAD_S2]) * dt
        self._twist = self._twist + np.clip(self._twist_cmd - self._twist, -lim, lim)
        v, w = self._twist * (1.0 - self.slip)
        pose = d.qpos[ids.base_qpos]
        yaw = pose[2]
        if not self._twist_cmd.any() and not self._twist.any():
            # standing: the wheel brakes hold the pose where the base came to rest, against
            # the arm's reaction forces (a velocity servo alone lets it creep)
            if self._brake_pose is None:
                self._brake_pose = pose.copy()
            err = self._brake_pose - pose
            err[2] = (err[2] + np.pi) % (2 * np.pi) - np.pi
            d.ctrl[ids.base_ctrl] = BRAKE_GAIN_1_S * err
        else:
            self._brake_pose = None
            d.ctrl[ids.base_ctrl] = [v * np.cos(yaw), v * np.sin(yaw), w]
        # odometry integrates what the wheel encoders turn: the base's own motion, plus
        # the part that wheel slip lost
        qv = d.qvel[ids.base_dof]
        ov = (qv[0] * np.cos(yaw) + qv[1] * np.sin(yaw)) / (1.0 - self.slip)
        ow = qv[2] / (1.0 - self.slip)
        self._odom += dt * np.array([ov * np.cos(self._odom[2]), ov * np.sin(self._odom[2]), ow])

    # --- arm commands -------------------------------------------------------------------
    def _check_q(self, name: str, q) -> np.ndarray:
        return check_joint_positions(name, q)

    def _require_running(self) -> None:
        if self._stopped:
            raise StateError("the twin is stopped (e-stop); call release_stop() first")

    def move_joints(self, q_goal, speed: float = 1.0) -> float:
        """Move the arm to ``q_goal`` [rad] along a minimum-jerk profile whose peak joint
        speeds are ``speed`` (0, 1] times the velocity limits. Returns the duration [s]."""
        self._require_running()
        q_goal = self._check_q("q_goal", q_goal)
        check_speed(speed)
        q0 = self._q_ref.copy()
        dq = q_goal - q0
        # min-jerk peak velocity is 1.875 * dq / T; keep 5 % headroom for the servo
        vmax = c.VELOCITY_LIMITS_RAD_S * speed * 0.95
        dur = float(max(np.max(1.875 * np.abs(dq) / vmax), 0.05))
        if dur > c.MAX_JOINT_MOVE_S:
            raise LimitError(f"the move would take {dur:.0f} s at speed {speed:g}; at most {c.MAX_JOINT_MOVE_S:g} s "
                             "(a higher speed, or a nearer goal)")
        s = np.linspace(0, 1, max(int(dur / 0.01), 2) + 1)
        blend = 10 * s**3 - 15 * s**4 + 6 * s**5
        self._start_profile(s * dur, q0 + blend[:, None] * dq)
        return dur

    def follow_trajectory(self, times, qs) -> None:
        """Track a time-parameterised joint path: ``times`` (K,) [s] from 0, strictly
        increasing; ``qs`` (K, 6) [rad] starting within 0.01 rad of the current reference,
        every point within limits and every segment within the velocity limits."""
        self._require_running()
        times = np.asarray(times, float)
        qs = np.asarray(qs, float)
        if times.ndim != 1 or qs.shape != (len(times), 6) or len(times) < 2:
            raise InvalidInputError(f"times must be (K,) and qs (K, 6) with K >= 2, got "
                                    f"{times.shape} and {qs.shape}")
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(qs))):
            raise InvalidInputError("times and qs must be finite")
        if times[0] != 0 or np.any(np.diff(times) <= 0):
            raise InvalidInputError("times must start at 0 and increase strictly")
        for k, qk in enumerate(qs):
            self._check_q(f"qs[{k}]", qk)
        if np.max(np.abs(qs[0] - self._q_ref)) > 0.01:
            raise InvalidInputError("the trajectory must start within 0.01 rad of the arm")
        vel = np.abs(np.diff(qs, axis=0)) / np.diff(times)[:, None]
        over = vel > c.VELOCITY_LIMITS_RAD_S * (1 + 1e-9)
        if over.any():
            k, i = map(int, np.argwhere(over)[0])
            raise LimitError(f"segment {k} moves {c.ARM_JOINTS[i]} at {vel[k, i]:.4f} rad/s, "
                             f"above its limit {c.VELOCITY_LIMITS_RAD_S[i]:.4f} rad/s")
        self._start_profile(times, qs)

    def _start_profile(self, times: np.ndarray, qs: np.ndarray) -> None:
        self._profile = (times, qs)
        self._profile_t0 = float(self.data.time)

    @property
    def arm_moving(self) -> bool:
        return self._profile is not None

    @property
    def at_rest(self) -> bool:
        """Nothing commanded and nothing moving: no arm profile, no base twist (commanded
        or still ramping down), every joint and free body slower than ``REST_QVEL`` (rad/s or
        m/s). What the stepping loop of a console at "as fast as possible" uses to pace idle
        time in real time instead of burning a core."""
        return (self._profile is None and not self._twist_cmd.any() and not self._twist.any()
                and float(np.abs(self.data.qvel).max(initial=0.0)) < REST_QVEL)

    def hold(self) -> None:
        """Stop the arm reference where the arm is now (zero-velocity command)."""
        self._profile = None
        self._q_ref = self.data.qpos[self.ids.arm_qpos].copy()
        self._qd_ref = np.zeros(6)

    # --- base commands ------------------------------------------------------------------
    def command_twist(self, v: float, omega: float) -> None:
        """Base forward speed ``v`` [m/s] and yaw rate ``omega`` [rad/s]."""
        self._require_running()
        v, omega = check_finite("twist", [v, omega], (2,))
        if abs(v) > c.BASE_MAX_SPEED_M_S or abs(omega) > c.BASE_MAX_YAW_RATE_RAD_S:
            raise LimitError(f"twist ({v}, {omega}) exceeds |v| <= {c.BASE_MAX_SPEED_M_S} m/s, "
                             f"|omega| <= {c.BASE_MAX_YAW_RATE_RAD_S} rad/s")
        self._twist_cmd = np.array([v, omega])

    def base_pose(self) -> np.ndarray:
        """Ground-truth planar base pose (x [m], y [m], yaw [rad]) in the world."""
        return self.data.qpos[self.ids.base_qpos].copy()

    def slip_base(self, along_m: float, lateral_m: float, yaw_rad: float) -> np.ndarray:
        """Fault injection: the standing base slips by ``along_m`` [m] along its heading,
        ``lateral_m`` [m] to its left and ``yaw_rad`` [rad] (as wheels do while the arm
        swings), and the brakes hold it there: it moves to the new pose within ~0.1 s.
        Returns the new pose (x, y, yaw) in W; StateError unless the base stands still."""
        d = check_finite("slip", [along_m, lateral_m, yaw_rad], (3,))
        if self._twist_cmd.any() or self._twist.any():
            raise StateError("the base slips standing only; it is driving")
        pose = self.data.qpos[self.ids.base_qpos].copy()
        cy, sy = np.cos(pose[2]), np.sin(pose[2])
        self._brake_pose = pose + [cy * d[0] - sy * d[1], sy * d[0] + cy * d[1], d[2]]
        return self._brake_pose.copy()

    def odometry(self) -> np.ndarray:
        """The base pose as wheel odometry reports it (drifts under wheel slip)."""
        return self._odom.copy()

    # --- e-stop -------------------------------------------------------------------------
    def stop(self) -> None:
        """Protective stop: zero-velocity commands to every joint and the base, now; motion
        commands are refused until :meth:`release_stop`."""
        self.hold()
        self._twist_cmd = np.zeros(2)
        self._twist = np.zeros(2)
        self.data.ctrl[self.ids.base_ctrl] = 0.0
        self.data.ctrl[self.ids.arm_ctrl] = self._q_ref
        self._stopped = True

    def release_stop(self) -> None:
        """Allow motion commands again; nothing moves until a new command comes."""
        self.hold()
        self._stopped = False

    @property
    def stopped(self) -> bool:
        return self._stopped

    # --- gripper ------------------------------------------------------------------------
    def gripper_on(self) -> None:
        """Switch the vacuum on; the cups seal as soon as they sit on a face of the dam."""
        self._vacuum_on = True
        self._gripper_update()

    @property
    def vacuum_on(self) -> bool:
        return self._vacuum_on

    def gripper_off(self) -> None:
        """Switch the vacuum off and release the part."""
        self._vacuum_on = False
        self._leaking = False
        self.data.eq_active[self.ids.eq_suction] = 0
        self._vacuum_kpa = 0.0
        self.checker.set_holding(False)

    def hold_dam_at(self, q, tool_from_dam: np.ndarray) -> None:
        """Set-up (benches, tests): the arm at rest at ``q`` (6,) [rad] holding the dam sealed,
        the dam's pose in the tool frame ``tool_from_dam`` (4 x 4; its centre and axes as
        gripped), the vacuum on at full. What a passage that ended at ``q`` leaves, without
        running PICK and the passage first; the physics goes on from there as after any move."""
        q = self._check_q("q", q)
        t = np.asarray(tool_from_dam, float)
        if t.shape != (4, 4) or not np.all(np.isfinite(t)):
            raise InvalidInputError(f"tool_from_dam must be a finite 4 x 4 transform, got shape {t.shape}")
        m, d, ids = self.model, self.data, self.ids
        if d.eq_active[ids.eq_seat_lock]:
            raise StateError("the dam is locked on the seat; reset the twin before holding it elsewhere")
        d.qpos[ids.arm_qpos] = q
        d.qvel[ids.arm_dof] = 0.0
        mujoco.mj_kinematics(m, d)
        tool = np.eye(4)
        tool[:3, :3], tool[:3, 3] = d.site_xmat[ids.tcp].reshape(3, 3), d.site_xpos[ids.tcp]
        dam = tool @ t
        d.qpos[ids.dam_qpos : ids.dam_qpos + 3] = dam[:3, 3]
        d.qpos[ids.dam_qpos + 3 : ids.dam_qpos + 7] = mat_to_quat(dam[:3, :3])
        d.qvel[ids.dam_dof : ids.dam_dof + 6] = 0.0
        mujoco.mj_forward(m, d)
        self._weld(ids.eq_suction, ids.gripper_body)
        self._q_ref, self._qd_ref, self._profile, self._integral = q.copy(), np.zeros(6), None, np.zeros(6)
        d.ctrl[ids.arm_ctrl] = q
        self._vacuum_on, self._leaking, self._vacuum_kpa = True, False, c.VACUUM_MAX_KPA
        self.checker.sync(m, d)  # the held dam where it is now

    def break_seal(self) -> None:
        """Fault injection: the seal is lost and stays lost (a torn cup: the vacuum stays
        on but cannot seal again until it is switched off), so the part drops."""
        self.data.eq_active[self.ids.eq_suction] = 0
        self._leaking = True
        self.checker.set_holding(False)

    def seal_check(self) -> tuple[bool, float, float]:
        """Whether the cups sit on the dam's grip face: (ok, worst cup gap [m], tilt [deg])."""
        d, ids = self.data, self.ids
        rg = d.xmat[ids.gripper_body].reshape(3, 3)
        tool_z = rg[:, 2]
        face = d.site_xpos[ids.dam_grip]
        rf = d.site_xmat[ids.dam_grip].reshape(3, 3)
        normal = rf[:, 2]
        tilt = float(np.degrees(np.arccos(np.clip(-tool_z @ normal, -1, 1))))
        worst = 0.0
        half = np.array(c.DAM_SIZE_M[:2]) / 2
        for ox, oy in c.CUP_OFFSETS_M:
            cup = d.xpos[ids.gripper_body] + rg @ np.array([ox, oy, c.TCP_OFFSET_M])
            local = rf.T @ (cup - face)
            if np.any(np.abs(local[:2]) > half - c.CUP_RADIUS_M):
                return False, float("inf"), tilt
            worst = max(worst, abs(float(local[2])))
        return (worst <= c.SEAL_MAX_GAP_M and tilt <= c.SEAL_MAX_TILT_DEG), worst, tilt

    def _gripper_update(self) -> None:
        d, ids = self.data, self.ids
        sealed = bool(d.eq_active[ids.eq_suction])
        # the cups seal on a locked dam too (its installed face: a removal grips it there
        # before the seat lets go of it, unlock_seat)
        if self._vacuum_on and not sealed and not self._leaking:
            ok, _, _ = self.seal_check()
            if ok:
                self._weld(ids.eq_suction, ids.gripper_body)
                sealed = True
                self.checker.sync(self.model, d)
        target = c.VACUUM_MAX_KPA if sealed else (5.0 if self._vacuum_on else 0.0)
        self._vacuum_kpa += (target - self._vacuum_kpa) * min(1.0, c.TIMESTEP_S / 0.05)

    def _weld(self, eq: int, body1: int) -> None:
        """Activate a weld between ``body1`` and the dam at their current relative pose."""
        d, ids = self.data, self.ids
        r1 = d.xmat[body1].reshape(3, 3)
        rd = d.xmat[ids.dam_body].reshape(3, 3)
        rel_pos = r1.T @ (d.xpos[ids.dam_body] - d.xpos[body1])
        rel_quat = mat_to_quat(r1.T @ rd)
        # weld data: anchor (3), relpose pos (3), relpose quat (4), torquescale
        self.model.eq_data[eq, 0:3] = 0.0
        self.model.eq_data[eq, 3:6] = rel_pos
        self.model.eq_data[eq, 6:10] = rel_quat
        self.model.eq_data[eq, 10] = 1.0
        d.eq_active[eq] = 1

    # --- attach ---------------------------------------------------------------------------
    def current_seat(self) -> int:
        """The slot (of the job's nozzle's seats, :func:`twin.assets_gen.job_seats`) the
        segment now carried goes on: the first without a segment, else the job's seat (0)."""
        seated = set(self.seated_slots())
        return next((k for k in range(len(self._seat_bodies)) if k not in seated), 0)

    def attach_error(self) -> tuple[float, float]:
        """Dam pose error to its attach pose on the current seat (:meth:`current_seat`):
        (position [m], angle [deg])."""
        d, ids = self.data, self.ids
        seat = self._seat_bodies[self.current_seat()]
        rs = d.xmat[seat].reshape(3, 3)
        want = d.xpos[seat] + rs[:, 2] * (c.SEAT_STANDOFF_M + c.DAM_SIZE_M[2] / 2)
        pos_err = float(np.linalg.norm(d.xpos[ids.dam_body] - want))
        ang = rotation_angle_deg(rs, d.xmat[ids.dam_body].reshape(3, 3))
        ang = min(ang, rotation_angle_deg(rs @ np.diag([-1, -1, 1]), d.xmat[ids.dam_body].reshape(3, 3)))
        return pos_err, ang

    def try_attach(self) -> AttachResult:
        """Lock the dam to the seat if it is within tolerance of the attach pose."""
        pos_err, ang = self.attach_error()
        ok = pos_err <= c.ATTACH_TOL_M and ang <= c.ATTACH_TOL_DEG
        if ok:
            seat = self._seat_bodies[self.current_seat()]
            self.model.eq_obj1id[self.ids.eq_seat_lock] = seat  # the lock of that seat (all are fixed)
            self._weld(self.ids.eq_seat_lock, seat)
        return AttachResult(ok, pos_err, ang)

    def unlock_seat(self) -> None:
        """The seat's lock lets go of the dam, which the sealed cups hold (a removal's DETACH).
        Refused, with nothing changed: StateError unless the dam is locked on a seat and the
        cups are sealed on it (an unlocked dam with nothing holding it would fall)."""
        d, ids = self.data, self.ids
        if not d.eq_active[ids.eq_seat_lock]:
            raise StateError(f"unlocking the seat needs the dam locked on it; the dam is {self.dam_state()}")
        if not d.eq_active[ids.eq_suction]:
            ok, gap, tilt = self.seal_check()
            where = (f"worst cup gap {gap * 1000:.1f} mm, tilt {tilt:.1f} deg" if np.isfinite(gap)
                     else "the cups are off its face")
            raise StateError(f"unlocking the seat needs the cups sealed on the dam's face (vacuum "
                             f"{'on' if self._vacuum_on else 'off'}; {where}); the lock stays on")
        d.eq_active[ids.eq_seat_lock] = 0
        self.checker.sync(self.model, d)

    # --- observation ----------------------------------------------------------------------
    def dam_state(self) -> str:
        d, ids = self.data, self.ids
        if d.eq_active[ids.eq_seat_lock]:
            return "attached"
        if d.eq_active[ids.eq_suction]:
            return "held"
        return "on_stand" if self.dam_support() == "stand" else "loose"

    def dam_support(self) -> str | None:
        """What would carry the dam if the gripper let go now: ``"seat"`` (locked to it),
        ``"stand"`` (resting on its top: within 5 cm of its centre, its bottom within 1 cm
        of the top face), or None (it would fall)."""
        d, ids = self.data, self.ids
        if d.eq_active[ids.eq_seat_lock]:
            return "seat"
        top = d.site_xpos[ids.stand_top]
        p = d.xpos[ids.dam_body]
        if np.linalg.norm(p[:2] - top[:2]) < 0.05 and abs(p[2] - top[2] - c.DAM_SIZE_M[2] / 2) < 0.01:
            return "stand"
        return None

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Tool centre point in the world: position [m], quaternion wxyz."""
        d = self.data
        return d.site_xpos[self.ids.tcp].copy(), mat_to_quat(d.site_xmat[self.ids.tcp].reshape(3, 3))

    def keyframe_arm_q(self, name: str) -> np.ndarray:
        """The arm's joint positions (6,) [rad] of the MJCF keyframe ``name``."""
        return keyframe_arm_q(name, self.model)

    def site_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """World pose of a named site: position [m], quaternion wxyz."""
        i = lookup(self.model, mujoco.mjtObj.mjOBJ_SITE, name)
        return self.data.site_xpos[i].copy(), mat_to_quat(self.data.site_xmat[i].reshape(3, 3))

    def arm_base_transform(self) -> np.ndarray:
        """World pose (4 x 4) of the arm base frame (where the DH chain starts)."""
        t = np.eye(4)
        b = self.ids.arm_base_body
        t[:3, :3] = self.data.xmat[b].reshape(3, 3)
        t[:3, 3] = self.data.xpos[b]
        return t

    def compartment_transform(self) -> np.ndarray:
        """World pose (4 x 4) of the compartment frame C (ground truth)."""
        t = np.eye(4)
        b = self.ids.compartment_body
        t[:3, :3] = self.data.xmat[b].reshape(3, 3)
        t[:3, 3] = self.data.xpos[b]
        return t

    def state(self) -> TwinState:
        d, ids = self.data, self.ids
        tcp_pos, tcp_quat = self.tcp_pose()
        return TwinState(
            time_s=float(d.time),
            q=d.qpos[ids.arm_qpos].copy(),
            qdot=d.qvel[ids.arm_dof].copy(),
            q_ref=self._q_ref.copy(),
            base_pose=self.base_pose(),
            base_twist=self._twist.copy(),
            tcp_pos=tcp_pos,
            tcp_quat=tcp_quat,
            vacuum_on=self._vacuum_on,
            sealed=bool(d.eq_active[ids.eq_suction]),
            vacuum_kpa=float(self._vacuum_kpa),
            dam_state=self.dam_state(),
            dam_pos=d.xpos[ids.dam_body].copy(),
            dam_quat=d.xquat[ids.dam_body].copy(),
            arm_moving=self.arm_moving,
            stopped=self._stopped,
        )

    def robot_contacts(self) -> list[tuple[str, str, float]]:
        """Contacts in the physics between a robot geom and anything else (or itself)."""
        d, m = self.data, self.model
        robot = set(self.ids.robot_geoms.tolist())
        out = []
        for k in range(d.ncon):
            g1, g2 = int(d.contact.geom1[k]), int(d.contact.geom2[k])
            if g1 in robot or g2 in robot:
                if g1 not in robot:
                    g1, g2 = g2, g1
                out.append((m.geom(g1).name, m.geom(g2).name, float(d.contact.dist[k])))
        return out

    # --- camera ---------------------------------------------------------------------------
    # An OpenGL context belongs to one thread: every render runs on the twin's own render
    # thread, whichever thread asks (server routes, task phases, benchmarks).
    def _render_thread(self) -> ThreadPoolExecutor:
        if self._render_pool is None:
            self._render_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="manway-render")
        return self._render_pool

    def camera(self) -> RGBDCamera:
        if self._camera is None:
            self._camera = self._render_thread().submit(RGBDCamera, self.model).result()
        return self._camera

    def close_camera(self) -> RGBDCamera:
        """The D435i in its close-range mode (:func:`twin.camera.close_range_camera`)."""
        if self._close_camera is None:
            from manway.twin.camera import close_range_camera

            self._close_camera = self._render_thread().submit(close_range_camera, self.model).result()
        return self._close_camera

    def render_rgbd(self, noise: bool = True, noise_scale: float = 1.0) -> RGBDFrame:
        """One D435i frame (colour 1280 x 720, depth 1280 x 720) of the current state.
        The caller must keep the twin still meanwhile (e.g. hold the simulation lock)."""
        cam = self.camera()
        rng = self.rng if noise else None
        return self._render_thread().submit(cam.render, self.data, rng, noise_scale).result()

    def render_close(self, noise: bool = True) -> RGBDFrame:
        """One D435i frame in its close-range mode (480 x 270 both streams, depth from 0.105
        m: :func:`twin.camera.close_range_camera`) of the current state; as :meth:`render_rgbd`."""
        cam = self.close_camera()
        rng = self.rng if noise else None
        return self._render_thread().submit(cam.render, self.data, rng).result()

    def guard_points(self) -> np.ndarray:
        """The self-filtered depth points ``(N, 3)`` [m] (world) of :class:`twin.camera.GuardCamera`."""
        from manway.twin.camera import GuardCamera

        if self._guard_camera is None:
            self._guard_camera = self._render_thread().submit(GuardCamera, self.model).result()
        return self._render_thread().submit(self._guard_camera.points_world, self.data).result()

    # --- segments in place --------------------------------------------------------------
    def segment_slots(self) -> list[str]:
        """The compartment's segment slots, one a seat (``segment_slot_<k>``, the seats' order)."""
        return [segment_slot(k) for k in self._slots]

    def _slot_geom(self, slot: int) -> int:
        """The geom of segment slot ``slot``, or InvalidInputError naming the slots there are."""
        if slot not in self._slots:
            raise InvalidInputError(f"slot must be one of 0..{len(self._slots) - 1} (the compartment's seats), "
                                    f"got {slot!r}")
        return self._slots[slot][0]

    def _pose_slot(self, g: int, pos, quat) -> None:
        self.model.geom_pos[g], self.model.geom_quat[g] = pos, quat
        # compiled level, the slot is flagged to take the compartment's orientation (BODYROT),
        # which ignores its quat: a segment on the 30 deg seat stood level
        self.model.geom_sameframe[g] = mujoco.mjtSameFrame.mjSAMEFRAME_NONE
        refit_body_bvh(self.model, self.ids.compartment_body)
        mujoco.mj_kinematics(self.model, self.data)

    def place_segment(self, slot: int, center_c, quat_c) -> None:
        """A segment in place in the slot ``slot``: a static box of the segment's size at
        ``center_c`` (3,) [m] and ``quat_c`` (wxyz) in C, colliding and rendered like the
        compartment (the dam body is then free for the next segment). Checked before
        anything changes."""
        g = self._slot_geom(slot)
        pos = check_finite("center_c", center_c, (3,))
        q = check_finite("quat_c", quat_c, (4,))
        if np.linalg.norm(q) < 1e-9:
            raise InvalidInputError(f"quat_c must be a non-zero wxyz quaternion, got {q.tolist()}")
        self._pose_slot(g, pos, q / np.linalg.norm(q))

    def clear_segment(self, slot: int) -> None:
        """The slot ``slot`` emptied (its segment taken out): parked under the floor again."""
        self._slot_geom(slot)  # checked
        self._pose_slot(*self._slots[slot])

    def slot_pose(self, slot: int) -> tuple[np.ndarray, np.ndarray]:
        """Where slot ``slot``'s segment stands (the truth): centre (3,) [m] and quaternion
        wxyz (4,) in C, as :meth:`place_segment` takes them; InvalidInputError for a slot
        the compartment has not or one that holds no segment."""
        g = self._slot_geom(slot)
        if slot not in self.seated_slots():
            raise InvalidInputError(f"slot {slot} holds no segment (seated slots {self.seated_slots()})")
        return self.model.geom_pos[g].copy(), self.model.geom_quat[g].copy()

    def seated_slots(self) -> list[int]:
        """The indices of the slots that hold a segment (not parked), ascending."""
        return [k for k, (g, park, _) in self._slots.items() if not np.array_equal(self.model.geom_pos[g], park)]

    def _dam_on_stand(self, scenario: scn.Scenario) -> None:
        """The dam body on the staging stand, grip face up, at the scenario's offset, at rest
        (the compartment's pose already set; call mj_forward after)."""
        d, ids = self.data, self.ids
        top = d.site_xpos[ids.stand_top].copy()
        rot = d.xmat[ids.compartment_body].reshape(3, 3)
        off = rot @ np.array([*scenario.dam_offset_m, 0.0])
        d.qpos[ids.dam_qpos : ids.dam_qpos + 3] = top + off + [0, 0, c.DAM_SIZE_M[2] / 2 + 1e-4]
        d.qpos[ids.dam_qpos + 3 : ids.dam_qpos + 7] = yaw_quat(scenario.compartment_pose[2])
        d.qvel[ids.dam_dof : ids.dam_dof + 6] = 0.0

    def hand_over_segment(self, slot: int) -> tuple[np.ndarray, np.ndarray]:
        """The segment locked on the seat handed to segment slot ``slot``, and the next
        segment on the staging rack: the slot's static box takes the locked dam's pose (it
        stays there, colliding and rendered like the compartment), the seat's lock lets go
        of the dam body, and the dam body lies on its stand again as the next segment (grip
        face up, at the scenario's offset), free for the next PICK. The segment's pose in C
        as the twin has it (the truth): centre (3,) [m], quaternion wxyz (4,).

        Refused, with nothing changed: StateError unless the dam is locked on the seat with
        the vacuum off (the arm has let go of it), InvalidInputError for a slot the
        compartment has not or one that already holds a segment."""
        self._slot_geom(slot)  # checked
        state = self.dam_state()
        if state != "attached":
            raise StateError(f"handing the segment to its slot needs it locked on the seat; the dam is {state}")
        if self._vacuum_on:
            raise StateError("handing the segment to its slot needs the vacuum off (the gripper let go of it)")
        if slot in self.seated_slots():
            raise InvalidInputError(f"slot {slot} already holds a segment (seated slots {self.seated_slots()}); "
                                    "expected an empty one")
        d, ids = self.data, self.ids
        r_c = d.xmat[ids.compartment_body].reshape(3, 3)
        centre = r_c.T @ (d.xpos[ids.dam_body] - d.xpos[ids.compartment_body])
        quat = mat_to_quat(r_c.T @ d.xmat[ids.dam_body].reshape(3, 3))
        self.place_segment(slot, centre, quat)
        d.eq_active[ids.eq_seat_lock] = 0
        self._dam_on_stand(self.scenario)
        mujoco.mj_forward(self.model, d)
        self.checker.sync(self.model, d)
        return centre, quat

    def take_back_segment(self, slot: int) -> tuple[np.ndarray, np.ndarray]:
        """The reverse of :meth:`hand_over_segment`: the segment in slot ``slot`` becomes the
        dam body again, locked on that slot's seat where the slot held it (the slot parked),
        for a removal to grip and take out; the dam body must be free for it (on its stand,
        the vacuum off: the segment taken out before it lies on the rack). Returns the
        segment's pose in C (centre (3,) [m], quaternion wxyz (4,)).

        Refused, with nothing changed: InvalidInputError for a slot the compartment has not
        or one that holds no segment, StateError unless the dam lies on its stand with the
        vacuum off."""
        g = self._slot_geom(slot)  # checked
        if slot not in self.seated_slots():
            raise InvalidInputError(f"slot {slot} holds no segment (seated slots {self.seated_slots()}); "
                                    "expected one that does")
        state = self.dam_state()
        if state != "on_stand" or self._vacuum_on:
            raise StateError(f"taking segment {slot} back onto its seat needs the dam body free: on its stand with "
                             f"the vacuum off; the dam is {state}, vacuum {'on' if self._vacuum_on else 'off'}")
        d, m, ids = self.data, self.model, self.ids
        centre, quat = m.geom_pos[g].copy(), m.geom_quat[g].copy()
        r_c = d.xmat[ids.compartment_body].reshape(3, 3)
        d.qpos[ids.dam_qpos: ids.dam_qpos + 3] = d.xpos[ids.compartment_body] + r_c @ centre
        d.qpos[ids.dam_qpos + 3: ids.dam_qpos + 7] = mat_to_quat(r_c @ quat_to_mat(quat))
        d.qvel[ids.dam_dof: ids.dam_dof + 6] = 0.0
        self.clear_segment(slot)
        mujoco.mj_forward(m, d)
        seat = self._seat_bodies[slot] if slot < len(self._seat_bodies) else self._seat_bodies[0]
        m.eq_obj1id[ids.eq_seat_lock] = seat
        self._weld(ids.eq_seat_lock, seat)
        mujoco.mj_forward(m, d)
        self.checker.sync(m, d)
        return centre, quat

    def _park_segments(self) -> None:
        for g, pos, quat in self._slots.values():
            self.model.geom_pos[g], self.model.geom_quat[g] = pos, quat
        if self._slots:
            refit_body_bvh(self.model, self.ids.compartment_body)

    def place_intruder(self, position_w=None) -> None:
        """Move the foreign object (an 8 cm box) to ``position_w`` (3,) [m] in the world, or
        park it out of the scene (None). Fault injection only."""
        pos = self._intruder_park if position_w is None else check_finite("position_w", position_w, (3,))
        self.data.mocap_pos[self._intruder_mocap] = pos
        mujoco.mj_kinematics(self.model, self.data)

    def close(self) -> None:
        if self._guard_camera is not None:
            self._render_thread().submit(self._guard_camera.close).result()
            self._guard_camera = None
        if self._camera is not None:
            self._render_thread().submit(self._camera.close).result()
            self._camera = None
        if self._close_camera is not None:
            self._render_thread().submit(self._close_camera.close).result()
            self._close_camera = None
        if self._render_pool is not None:
            self._render_pool.shutdown(wait=True)
            self._render_pool = None
