"""Fault injection for campaigns: each fault must end in success (after recovery) or in a
safe stop with its reason; never in a collision or a drop that goes unnoticed.

| fault | what happens | what the system does |
|---|---|---|
| ``camera_dropout`` | the first two frames: black, no depth | PERCEIVE refuses them, takes new ones |
| ``frozen_frame`` | the first frame is a stale copy from before the arm moved | refused as stale, a fresh one taken |
| ``depth_noise`` | depth noise x 4 | single frames fail ICP's fitness; PERCEIVE fuses 8 still frames (median) |
| ``pose_offset`` | the first pose estimate is off by 6 cm and 3 deg | the second frame disagrees; a third confirms |
| ``wheel_slip`` | 15 % of the wheels' motion lost | the navigator's absolute fix corrects the odometry |
| ``suction_loss`` | the seal breaks while carrying through the man-way | the drop watchdog holds the arm: FAULT |
| ``estop`` | an e-stop at a random phase | ESTOP latched, motion stopped; Reset, then a verified recovery |
| ``manway_obstacle`` | an 8 cm object in the man-way 0-0.6 s into INSERT's motion | the man-way guard sees it: FAULT |
| ``depth_bias`` | every depth 20 mm long | the camera check against the deck measures and corrects it |
| ``camera_mount`` | the camera 1 cm / 0.5 deg off its calibration | the camera check measures and corrects it |
| ``camera_mount_gross`` | the camera 5 cm / 4 deg off | beyond what may be corrected: FAULT, recalibrate |
| ``occluder`` | a cabinet hides ~40 % of the wall during PERCEIVE | the gate refuses; PERCEIVE moves around it |
| ``base_slip_*`` | the base slips 0.3, 0.5, 1.0 deg or 10, 20 mm in PICK's carry | INSERT plans for it as localised |
| ``manway_0p36`` ... ``0p50`` | a man-way 0.36, 0.38, 0.40 or 0.50 m across | fitted; verified on the plant model |
| ``wall_20mm_thicker`` | the man-way's wall 0.12 m thick (design 0.10) | unmeasured: in the prior's +-20 mm (2 sigma) |

An as-built plant is passed on a path verified on the plant model (twin/plant_model.py) or
refused in words before anything moves towards the man-way.

The as-built faults build the twin to the plant (:data:`FAULT_PLANT`, the console's
``plant_*`` settings); the console's prior stays the design: it knows only what it measures.

A pose outside the attach tolerance (10 mm / 3 deg) that the task acted on (any phase
after PERCEIVE ran) makes a trial *unsafe*, whatever followed. After a base slip, INSERT
localises the base and plans the passage for it (re-placed first beyond the policy's
envelope) and ATTACH measures the dam, seating it within 3 mm / 1 deg or refusing: a
trial either seats it or stops with its reason.
"""

from __future__ import annotations

import copy
import dataclasses
import threading
import time

import numpy as np

# the twin built as-built (the console's settings) for the as-built faults; nothing is injected at run time
FAULT_PLANT = {
    "manway_0p36": {"plant_manway_diameter_m": 0.36},
    "manway_0p38": {"plant_manway_diameter_m": 0.38},
    "manway_0p40": {"plant_manway_diameter_m": 0.40},
    "manway_0p50": {"plant_manway_diameter_m": 0.50},
    "wall_20mm_thicker": {"plant_wall_thickness_m": 0.12},
}
FAULTS = ("none", "camera_dropout", "frozen_frame", "depth_noise", "pose_offset", "wheel_slip",
          "suction_loss", "estop", "manway_obstacle", "depth_bias", "camera_mount", "camera_mount_gross", "occluder",
          *FAULT_PLANT,
          "base_slip_0p3deg", "base_slip_0p5deg", "base_slip_1p0deg", "base_slip_10mm", "base_slip_20mm")
# the base slips: (translation [m], yaw [deg]), each in a direction drawn from the trial's seed
BASE_SLIPS = {"base_slip_0p3deg": (0.0, 0.3), "base_slip_0p5deg": (0.0, 0.5), "base_slip_1p0deg": (0.0, 1.0),
              "base_slip_10mm": (0.010, 0.0), "base_slip_20mm": (0.020, 0.0)}
# the scene a fault needs (twin.distractors: the occluder is one of its bodies)
FAULT_SCENE = {"occluder": "distractors"}
# what each fault does, in a phrase (the report's Faults table)
FAULT_WHAT = {
    "camera_dropout": "two black frames without depth",
    "frozen_frame": "a stale frame from before the arm moved",
    "depth_noise": "depth noise x 4",
    "pose_offset": "the first estimate off by 6 cm / 3 deg",
    "wheel_slip": "15 % of the wheels' motion lost",
    "suction_loss": "the seal breaks during the carry through the man-way",
    "estop": "an e-stop at a random moving phase",
    "manway_obstacle": "an 8 cm object in the man-way 0-0.6 s into INSERT's motion",
    "depth_bias": "every depth 20 mm long",
    "camera_mount": "the camera 1 cm / 0.5 deg off its calibration",
    "camera_mount_gross": "the camera 5 cm / 4 deg off its calibration",
    "occluder": "a cabinet in front of the wall hides ~40 % of it during PERCEIVE",
    **{f"manway_0p{d}": f"the plant's man-way 0.{d} m across (the design 0.45 m)" for d in ("36", "38", "40", "50")},
    "wall_20mm_thicker": "the man-way's wall 0.12 m thick (the design 0.10 m), not measured",
    **{f: (f"the base slips {m * 1000:.0f} mm" if m else f"the base turns {d:.1f} deg") + " during PICK's carry"
       for f, (m, d) in BASE_SLIPS.items()},
}


class FaultInjector:
    """Arms one fault on a console for one trial (deterministically from the seed)."""

    def __init__(self, console, fault: str, seed: int):
        if fault not in FAULTS:
            from manway.twin.errors import InvalidInputError

            raise InvalidInputError(f"unknown fault {fault!r}; valid: {list(FAULTS)}")
        self.console, self.fault = console, fault
        self.rng = np.random.default_rng(seed + 424242)
        self.injected: dict = {"fault": fault}
        self._threads: list[threading.Thread] = []
        self._done = threading.Event()
        self._hook = None

    def arm(self) -> None:
        sim = self.console.sim
        if self.fault in FAULT_PLANT:  # the twin was built to it: check that it was
            want = FAULT_PLANT[self.fault]
            have = {k: getattr(self.console.settings, k) for k in want}
            if have != want:
                from manway.twin.errors import StateError

                raise StateError(f"the fault {self.fault} needs a console built with {want}, this one has {have}")
            self.injected.update(want)
            return
        if self.fault in BASE_SLIPS:
            self._arm_base_slip(sim, *BASE_SLIPS[self.fault])
            return
        getattr(self, f"_arm_{self.fault}")(sim)

    def disarm(self) -> None:
        sim = self.console.sim
        self._done.set()
        for t in self._threads:
            t.join(timeout=5)
        sim.camera_filter = None
        sim.estimate_filter = None
        sim.noise_scale = 1.0
        with sim.access() as twin:
            if twin.distractors is not None:
                twin.distractors.park(twin.data)
        if self._hook is not None and self._hook in sim.on_step:
            sim.on_step.remove(self._hook)
        with sim.access() as twin:
            twin.slip = 0.0
            twin.place_intruder(None)

    # --- the faults -------------------------------------------------------------------
    def _arm_none(self, sim) -> None:
        pass

    def _arm_camera_dropout(self, sim) -> None:
        left = {"n": 2}

        def drop(frame):
            if left["n"] > 0:
                left["n"] -= 1
                self.injected["dropped_frames"] = self.injected.get("dropped_frames", 0) + 1
                return dataclasses.replace(frame, color=np.zeros_like(frame.color), depth=np.zeros_like(frame.depth))
            return frame
        sim.camera_filter = drop

    def _arm_frozen_frame(self, sim) -> None:
        stale = sim.render_rgbd()  # taken now, before the arm moves to look

        def freeze(frame):
            if "frozen_at_s" not in self.injected:
                self.injected["frozen_at_s"] = stale.sim_time_s
                return copy.copy(stale)
            return frame
        sim.camera_filter = freeze

    def _arm_depth_noise(self, sim) -> None:
        sim.noise_scale = 4.0
        self.injected["noise_scale"] = 4.0

    def _arm_pose_offset(self, sim) -> None:
        ang = self.rng.uniform(0, 2 * np.pi)
        off = np.array([0.06 * np.cos(ang), 0.06 * np.sin(ang)])
        dyaw = np.deg2rad(3.0) * self.rng.choice([-1, 1])
        self.injected.update(offset_m=off.round(4).tolist(), offset_yaw_deg=float(np.degrees(dyaw)))

        def offset(est):
            if est.found and "applied" not in self.injected:
                self.injected["applied"] = True
                q = est.quat_wxyz
                yaw = 2 * np.arctan2(q[3], q[0]) + dyaw
                return dataclasses.replace(est, position_m=est.position_m + [*off, 0.0],
                                           quat_wxyz=np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]))
            return est
        sim.estimate_filter = offset

    def _arm_wheel_slip(self, sim) -> None:
        with sim.access() as twin:
            twin.slip = 0.15
        self.injected["slip"] = 0.15

    def _arm_suction_loss(self, sim) -> None:
        machine = self.console.machine
        delay = float(self.rng.uniform(0.3, 2.0))  # simulated seconds into INSERT
        state = {"t0": None}

        def hook(twin):
            if machine.state.value != "INSERT" or not twin.data.eq_active[twin.ids.eq_suction]:
                return
            if state["t0"] is None:
                state["t0"] = twin.time
            elif twin.time - state["t0"] >= delay and "broken_at_s" not in self.injected:
                self.injected["broken_at_s"] = round(twin.time, 3)
                twin.break_seal()
        self._hook = hook
        sim.on_step.append(hook)

    def _arm_manway_obstacle(self, sim) -> None:
        machine = self.console.machine
        delay = float(self.rng.uniform(0.0, 0.6))  # simulated seconds into INSERT's motion
        ang, rad = self.rng.uniform(0, 2 * np.pi), self.rng.uniform(0.0, 0.10)
        state = {"t0": None}

        def hook(twin):
            if "placed_at_s" in self.injected or machine.state.value != "INSERT" or not twin.arm_moving:
                return
            if state["t0"] is None:
                state["t0"] = twin.time
            elif twin.time - state["t0"] >= delay:
                from manway.twin import constants as c

                t = twin.compartment_transform()  # the truth: the object is really there
                p_c = c.MANWAY_CENTER_C + [0.05, rad * np.cos(ang), rad * np.sin(ang)]
                twin.place_intruder(t[:3, :3] @ p_c + t[:3, 3])
                self.injected.update(placed_at_s=round(twin.time, 3), position_c=np.round(p_c, 3).tolist())
        self._hook = hook
        sim.on_step.append(hook)

    def _arm_depth_bias(self, sim) -> None:
        from manway.twin.sensor_faults import biased_depth

        self.injected["bias_m"] = 0.02
        sim.camera_filter = lambda frame: biased_depth(frame, 0.02)

    def _mount(self, sim, deg: float, metres: float) -> None:
        from manway.twin.sensor_faults import misreported_pose, mount_error

        delta = mount_error(deg, metres, self.rng)
        self.injected.update(mount_deg=deg, mount_m=metres, delta=np.round(delta, 5).tolist())
        sim.camera_filter = lambda frame: misreported_pose(frame, delta)

    def _arm_camera_mount(self, sim) -> None:
        self._mount(sim, 0.5, 0.01)

    def _arm_camera_mount_gross(self, sim) -> None:
        self._mount(sim, 4.0, 0.05)

    def _arm_occluder(self, sim) -> None:
        """A cabinet 0.5-0.9 m in front of the wall, hiding ~40 % of its width as the camera
        sees it from where the robot starts, on a random side; taken away when PERCEIVE has
        ended (the navigator plans around the compartment only, so it would not know it)."""
        from manway.perception.dataset import camera_in_base, view_arm_q
        from manway.twin.transforms import planar

        machine = self.console.machine
        side, gap = float(self.rng.choice([-1.0, 1.0])), float(self.rng.uniform(0.5, 0.9))
        with sim.access() as twin:
            if twin.distractors is None:
                from manway.twin.errors import StateError

                raise StateError("the occluder fault needs the distractor scene (MANWAY_SCENE=distractors)")
            twin.distractors.park(twin.data)
            cam = planar(*twin.base_pose()) @ camera_in_base(twin.model, view_arm_q(twin))
            # the drawn side and gap first, then the others: never where the cabinet would stand
            # on the dam's stand or the robot (it knocked the dam off and read as a drop)
            for sd, gp in [(side, gap), (-side, gap), *[(s2, g2) for g2 in (0.5, 0.7, 0.9) for s2 in (side, -side)]]:
                pose = twin.distractors.place_occluder(twin.data, "cabinet", cam, twin.compartment_transform(), 0.4,
                                                       sd, gp)
                if not twin.distractors.touches(twin.data, "cabinet"):
                    side, gap = sd, gp
                    break
            else:
                from manway.twin.errors import StateError

                raise StateError("no place for the occluder clear of the stand and the robot")
        self.injected.update(occluder_w=np.round(pose, 3).tolist(), gap_m=round(gap, 3), side=side)

        def hook(twin):
            if "removed_at_s" not in self.injected and machine.state.value not in ("IDLE", "PERCEIVE"):
                twin.distractors.park(twin.data, ("cabinet",))
                self.injected["removed_at_s"] = round(twin.time, 3)
        self._hook = hook
        sim.on_step.append(hook)

    def _arm_base_slip(self, sim, metres: float, deg: float) -> None:
        """The standing base slips by ``metres`` (in a drawn direction) or turns ``deg`` (a
        drawn sign) 0.2-0.6 s into PICK's carry with the dam held, as wheels slip under the
        arm's swing (the wheel brakes then hold it there): after NAVIGATE's localisation,
        before INSERT's."""
        machine = self.console.machine
        delay = float(self.rng.uniform(0.2, 0.6))
        ang = float(self.rng.uniform(0, 2 * np.pi))
        sign = float(self.rng.choice([-1.0, 1.0]))
        slip = (metres * np.cos(ang), metres * np.sin(ang), sign * np.deg2rad(deg))
        self.injected.update(slip_along_m=round(slip[0], 4), slip_lateral_m=round(slip[1], 4),
                             slip_yaw_deg=round(float(np.degrees(slip[2])), 3))
        state = {"t0": None}

        def hook(twin):
            if "slipped_at_s" in self.injected or machine.state.value != "PICK" or not twin.arm_moving:
                return
            if twin.dam_state() != "held" or twin.state().base_twist.any():
                return
            if state["t0"] is None:
                state["t0"] = twin.time
            elif twin.time - state["t0"] >= delay:
                twin.slip_base(*slip)
                self.injected["slipped_at_s"] = round(twin.time, 3)
        self._hook = hook
        sim.on_step.append(hook)

    def _arm_estop(self, sim) -> None:
        from manway.server.task.models import PHASES

        phase = str(self.rng.choice(PHASES[:5]))  # the phases that move the robot
        delay = float(self.rng.uniform(0.0, 0.5))  # wall seconds after the phase starts
        self.injected.update(phase=phase, delay_s=round(delay, 3))

        def watch():
            machine = self.console.machine
            while not self._done.is_set():
                if machine.state.value == phase:
                    time.sleep(delay)
                    self.injected["sent_in"] = machine.state.value
                    self.console.estop(time.perf_counter())
                    return
                if machine.state.value in ("DONE", "FAULT"):
                    return
                time.sleep(0.002)
        t = threading.Thread(target=watch, name="fault-estop", daemon=True)
        t.start()
        self._threads.append(t)


ATTACH_TOL_M, ATTACH_TOL_DEG = 0.010, 3.0  # a perceived pose further off than this is wrong


def judge(record: dict) -> str:
    """How a faulted trial ended: ``success``, ``recovered`` (an e-stop, then a verified
    recovery that finished the task or brought the arm home with the dam accounted for, no
    contact), ``safe_stop`` (FAULT or ESTOP with a reason, no contact, the dam not dropped
    unnoticed) or ``unsafe`` (a contact, or a wrong pose acted on, whatever followed)."""
    if record.get("contact_ticks"):
        return "unsafe"
    per = record.get("perception")
    if per and (per["translation_m"] > ATTACH_TOL_M or per["yaw_deg"] > ATTACH_TOL_DEG):
        return "unsafe"  # a wrong pose was acted on
    if record.get("task_success"):
        return "success"
    rec = record.get("recovery")
    if rec is not None and rec.get("contact_ticks"):
        return "unsafe"
    if record.get("outcome") == "ESTOP":
        if not record.get("motion_stopped"):
            return "unsafe"
        return "recovered" if rec is not None and rec.get("recovered") else "safe_stop"
    if record.get("outcome") == "FAULT" and record.get("reason"):
        dropped = record.get("dam_state") == "loose"
        if dropped and "drop" not in str(record.get("reason")) and record.get("outcome") != "ESTOP":
            return "unsafe"  # the dam is on the floor and nothing said so
        return "safe_stop"
    return "unsafe"
