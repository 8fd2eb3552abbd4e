"""Verified motion: every arm and base command is checked for limits and collisions first.

A joint move follows a straight line in joint space (the twin's minimum-jerk profile), so
it is verified by sampling that line every ``JOINT_STEP_RAD`` with the CollisionChecker; a
base move (twist held for a duration) is verified by integrating the base's speed and
acceleration limits and checking the robot at every 1 cm / 0.01 rad of the predicted
path. Nothing moves when a check fails: limits raise LimitError, collisions raise
VerificationError naming the first contact, and a scene that changed during the check
raises StateError.

Every arm motion started here is recorded as a :class:`server.task.paths.Leg` in
``Motion.trail`` (cleared when a phase starts afresh), so that after a stop the way back
along it is known (:mod:`server.task.recovery`); such a way is verified again before it runs.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from manway.server.task.models import BaseMoveResult, Contact, JointMoveResult, Verification, world
from manway.server.task.paths import Leg
from manway.server.task.sim import SimLoop
from manway.twin import constants as c
from manway.twin.collision import CollisionChecker
from manway.twin.errors import InvalidInputError, LimitError, StateError, VerificationError, check_finite
from manway.twin.plant_model import PlantModel
from manway.twin.twin import check_joint_positions, check_speed

JOINT_STEP_RAD = 0.01
BASE_STEP_M = 0.01
BASE_STEP_RAD = 0.01
MIN_BASE_DURATION_S = 0.01  # five physics steps [s]
MAX_BASE_DURATION_S = 20.0


def _verification(samples: int, first_collision: int | None = None, contacts=(), checker=None) -> Verification:
    ref = {} if checker is None or checker.plant is None else checker.plant.ref()
    return Verification(samples=samples, collision_free=first_collision is None, first_collision=first_collision,
                        contacts=[Contact(geom_a=a, geom_b=b, distance_m=float(d)) for a, b, d in contacts],
                        margin_m=None if checker is None else checker.margin_m, **ref)


def _refuse_unless_free(ver: Verification, what: str) -> None:
    """Raise VerificationError naming the first contact unless the ``what`` path is free."""
    if not ver.collision_free:
        first = ver.contacts[0] if ver.contacts else Contact(geom_a="?", geom_b="?", distance_m=0.0)
        a, b, dist = first.geom_a, first.geom_b, first.distance_m
        raise VerificationError(f"the {what} path collides at sample {ver.first_collision} of {ver.samples}: "
                                f"{a} with {b} ({dist * 1000:.1f} mm); nothing moved")


def check_joint_goal(name: str, q) -> np.ndarray:
    """``q`` as a (6,) array [rad] within the joint limits (the twin's own check)."""
    return check_joint_positions(name, q)


def check_twist(v: float, omega: float, duration_s: float) -> tuple[float, float, float]:
    v, omega, duration_s = check_finite("base move", [v, omega, duration_s], (3,))
    if abs(v) > c.BASE_MAX_SPEED_M_S or abs(omega) > c.BASE_MAX_YAW_RATE_RAD_S:
        raise LimitError(f"twist ({v}, {omega}) exceeds |v| <= {c.BASE_MAX_SPEED_M_S} m/s, "
                         f"|omega| <= {c.BASE_MAX_YAW_RATE_RAD_S} rad/s")
    if not MIN_BASE_DURATION_S <= duration_s <= MAX_BASE_DURATION_S:
        raise InvalidInputError(f"duration_s must be in [{MIN_BASE_DURATION_S}, {MAX_BASE_DURATION_S}] s, "
                                f"got {duration_s}")
    return float(v), float(omega), float(duration_s)


def predict_base_path(pose, v: float, omega: float, duration_s: float, dt: float = c.TIMESTEP_S) -> np.ndarray:
    """Planar poses (K, 3) the base passes through: the twist ramps up within the
    acceleration limits, is held until ``duration_s``, then ramps down to rest."""
    lim = np.array([c.BASE_MAX_ACCEL_M_S2, c.BASE_MAX_YAW_ACCEL_RAD_S2]) * dt
    cmd, tw = np.array([v, omega]), np.zeros(2)
    p = np.array(pose, float)
    out, t = [p.copy()], 0.0
    while t < duration_s or np.any(np.abs(tw) > 1e-9):
        target = cmd if t < duration_s else np.zeros(2)
        tw = tw + np.clip(target - tw, -lim, lim)
        p = p + dt * np.array([tw[0] * np.cos(p[2]), tw[0] * np.sin(p[2]), tw[1]])
        out.append(p.copy())
        t += dt
    return np.array(out)


class Motion:
    """Verified joint and base moves on the loop's twin, with a private collision checker.

    Every command takes ``compartment_w``, where the robot believes the compartment is
    (x [m], y [m], yaw [rad] in the world, e.g. the run's perceived pose; None: where the
    twin has it), and verifies against that, with the compartment's geometry of the run's
    plant model (:attr:`plant`: a callable giving this run's
    :class:`twin.plant_model.PlantModel`, or None before PERCEIVE: then the design prior;
    never the twin's own geometry, which may be built as-built). Planning code that needs
    the checker itself takes it with :meth:`exclusive` and starts what it verified with
    :meth:`execute`."""

    def __init__(self, sim: SimLoop, margin_m: float = 0.01, plant=lambda: None):
        self.sim = sim
        self.plant = plant  # () -> this run's PlantModel or None; never called under the sim's lock
        self.seated = lambda: ()  # () -> the segments in place (SeatedSegment), in every plant model
        with sim.access() as twin:
            self.checker = CollisionChecker(twin.model, margin_m)
        self.checker.apply_plant(PlantModel.design_prior(site=sim.twin.site))
        self._lock = threading.Lock()  # the checker is not thread-safe
        self.trail: list[Leg] = []  # the arm's verified paths since the phase started, in order
        self.occupied_by: str | None = None  # a controller driving the robot itself (see ``occupied``)

    @contextmanager
    def occupied(self, what: str) -> Iterator[None]:
        """Mark the robot as driven by a controller of its own (e.g. the navigator) while
        the block runs: every verified command is refused meanwhile (StateError naming
        ``what``); StateError at once if the robot is not idle or already occupied."""
        with self._lock:
            with self.sim.access() as twin:
                self.require_idle(twin)
            self.occupied_by = what
        try:
            yield
        finally:
            self.occupied_by = None

    def plant_model(self, compartment_w=None) -> PlantModel:
        """The plant model motions are verified against now: this run's (PERCEIVE's), else
        the design prior at ``compartment_w``; with the segments in place (:attr:`seated`)."""
        p = self.plant()
        p = p if p is not None else PlantModel.design_prior(compartment_w, self.sim.twin.site)
        return p.with_segments(self.seated())

    def _sync(self, twin, compartment_w, plant: PlantModel) -> None:
        """The checker synced to the twin's robot and dam, the compartment at
        ``compartment_w`` with ``plant``'s geometry (call under the motion's lock and the
        sim's access)."""
        self.checker.sync(twin.model, twin.data, compartment_w)
        self.checker.apply_plant(plant)

    @property
    def margin_m(self) -> float:
        """The safety margin [m] every verification keeps to the surroundings."""
        return self.checker.margin_m

    # --- checks -----------------------------------------------------------------------
    def require_idle(self, twin) -> None:
        """StateError unless the robot is at rest and not e-stopped (call under access)."""
        if self.occupied_by is not None:
            raise StateError(f"the robot is busy {self.occupied_by}; wait for it to finish or stop it")
        if twin.stopped:
            raise StateError("the twin is e-stopped; reset first")
        if twin.arm_moving:
            raise StateError("the arm is moving; wait for it to finish or stop it")
        if self.sim.base_busy:
            raise StateError("the base is moving; wait for it to finish or stop it")

    def verify_joint_path(self, q0: np.ndarray, q1: np.ndarray) -> Verification:
        """Check the straight joint-space line from ``q0`` to ``q1`` (synced checker)."""
        n = max(2, int(np.ceil(np.max(np.abs(q1 - q0)) / JOINT_STEP_RAD)) + 1)
        path = q0 + np.linspace(0, 1, n)[:, None] * (q1 - q0)
        hit = self.checker.in_collision(path[1:])
        if hit.any():
            k = int(np.argmax(hit)) + 1
            return _verification(n, k, self.checker.contacts(path[k]), self.checker)
        return _verification(n, checker=self.checker)

    def verify_base_path(self, poses: np.ndarray, q: np.ndarray) -> Verification:
        keep, last = [0], poses[0]
        for k in range(1, len(poses)):
            d = poses[k] - last
            if np.hypot(d[0], d[1]) >= BASE_STEP_M or abs(d[2]) >= BASE_STEP_RAD or k == len(poses) - 1:
                keep.append(k)
                last = poses[k]
        for n, k in enumerate(keep):
            self.checker.set_base_pose(*poses[k])
            if self.checker.in_collision(q)[0]:
                return _verification(len(keep), n, self.checker.contacts(q), self.checker)
        return _verification(len(keep), checker=self.checker)

    @contextmanager
    def exclusive(self, compartment_w=None) -> Iterator[CollisionChecker]:
        """Exclusive use of the collision checker, to plan and verify against the live
        scene: StateError unless the robot is idle; the checker is synced to the twin now
        (the compartment at ``compartment_w``, see the class); no other verified move
        starts until the block ends. Yields the synced checker, with the run's plant model
        (:meth:`plant_model`) applied: ``checker.plant`` names it."""
        plant = self.plant_model(compartment_w)  # before the locks: it may read the machine's results
        with self._lock:
            with self.sim.access() as twin:
                self.require_idle(twin)
                self._sync(twin, compartment_w, plant)
            yield self.checker

    def execute(self, traj, q_start=None, speed: float = 0.5, ignore_free_dam: bool = False,
                label: str = "") -> float:
        """Start a trajectory verified by :func:`planning.trajectory.verify`; returns its
        duration [s]. StateError unless the robot is idle; VerificationError if the arm has
        left ``q_start`` (6,) [rad] (default: the trajectory's first point), where the
        trajectory was verified from. Recorded as a leg of the trail, with the ``speed`` and
        free-dam rule it was verified under."""
        from manway.planning.trajectory import execute

        q_start = traj.qs[0] if q_start is None else q_start
        with self.sim.access() as twin:
            self.require_idle(twin)
            if np.max(np.abs(twin.state().q_ref - np.asarray(q_start))) > 0.01:
                raise VerificationError("the arm moved after verification; nothing moved, retry")
            duration = execute(twin, traj)
            self.trail.append(Leg(traj.qs, traj.margin_m, float(speed), ignore_free_dam, label))
            return duration

    def verify_legs(self, legs: list[Leg], compartment_w=None) -> list:
        """Verify and time every leg against the live scene (each under its own margin and
        free-dam rule; the compartment at ``compartment_w``, see the class), before any of
        them moves: a VerifiedTrajectory per leg, or VerificationError naming the leg."""
        from manway.planning.trajectory import verify

        out = []
        with self.exclusive(compartment_w) as checker:
            for k, leg in enumerate(legs):
                checker.ignore_free_dam(leg.ignore_free_dam)
                try:
                    out.append(verify(leg.qs, checker, leg.margin_m, leg.speed))
                except VerificationError as e:
                    raise VerificationError(f"leg {k + 1} of {len(legs)} ({leg.label or 'path'}): {e}") from e
                finally:
                    checker.ignore_free_dam(False)
        return out

    def run_legs(self, legs: list[Leg], cancel: threading.Event | None = None, compartment_w=None) -> dict:
        """Verify every leg first (nothing moves if one fails), then run them one after
        another, waiting (cancellable) for each; the duration [s], the points and the
        smallest clearance [m] of the legs verified with a margin (None if none was)."""
        trajs = self.verify_legs(legs, compartment_w)
        total = 0.0
        for leg, traj in zip(legs, trajs, strict=True):
            total += self.execute(traj, speed=leg.speed, ignore_free_dam=leg.ignore_free_dam, label=leg.label)
            self.wait_idle(traj.duration_s + 5.0, cancel)
        with_margin = [t.min_clearance_m for leg, t in zip(legs, trajs, strict=True) if leg.margin_m > 0]
        return {"legs": len(legs), "duration_s": total, "points": int(sum(len(t.qs) for t in trajs)),
                "min_clearance_m": min(with_margin, default=None)}

    # --- commands -----------------------------------------------------------------------
    def move_joints(self, q_goal, speed: float = 1.0, compartment_w=None) -> JointMoveResult:
        """Verify then start a joint move; returns its duration [s] and verification."""
        q_goal = check_joint_goal("q_goal", q_goal)
        check_speed(speed)
        plant = self.plant_model(compartment_w)
        with self._lock:
            with self.sim.access() as twin:
                self.require_idle(twin)
                q0 = twin.state().q_ref
                self._sync(twin, compartment_w, plant)
            ver = self.verify_joint_path(q0, q_goal)
        _refuse_unless_free(ver, "joint")
        with self.sim.access() as twin:
            self.require_idle(twin)
            if np.max(np.abs(twin.state().q_ref - q0)) > 0.01:
                raise StateError("the arm moved during verification; nothing moved, retry")
            duration = twin.move_joints(q_goal, speed)
            n = max(2, int(np.ceil(np.max(np.abs(q_goal - q0)) / JOINT_STEP_RAD)) + 1)
            self.trail.append(Leg(q0 + np.linspace(0, 1, n)[:, None] * (q_goal - q0), self.checker.margin_m,
                                  float(speed), label="joint move"))
        return JointMoveResult(duration_s=duration, q_start=q0.tolist(), q_goal=q_goal.tolist(), verification=ver)

    def move_base(self, v: float, omega: float, duration_s: float, compartment_w=None) -> BaseMoveResult:
        """Verify then drive the base at (v [m/s], omega [rad/s]) for ``duration_s``."""
        v, omega, duration_s = check_twist(v, omega, duration_s)
        plant = self.plant_model(compartment_w)
        with self._lock:
            with self.sim.access() as twin:
                self.require_idle(twin)
                pose0, q = twin.base_pose(), twin.state().q
                self._sync(twin, compartment_w, plant)
            path = predict_base_path(pose0, v, omega, duration_s)
            ver = self.verify_base_path(path, q)
        _refuse_unless_free(ver, "base")
        with self.sim.access() as twin:
            self.require_idle(twin)
            if np.max(np.abs(twin.base_pose() - pose0)) > 0.01:
                raise StateError("the base moved during verification; nothing moved, retry")
            twin.command_twist(v, omega)
            self.sim.set_base_deadline(twin.time + duration_s)
        return BaseMoveResult(duration_s=duration_s, pose_start_w=world(pose0), pose_end_predicted_w=world(path[-1]),
                              verification=ver)

    def wait_idle(self, timeout_sim_s: float, cancel: threading.Event | None = None) -> float:
        """Block until the arm and the base are at rest (simulated seconds waited)."""
        return self.sim.wait_until(lambda t: not t.arm_moving and not self.sim.base_busy, timeout_sim_s, cancel)
