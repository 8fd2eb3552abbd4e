"""The typed contract from phase to route: poses, the phase names and one frozen result
model per phase (pydantic), shared by the task machine, the REST API, the campaign and the
operator page (through the OpenAPI schema).

Conventions: lengths in metres, angles in degrees where a name ends in ``_deg`` and in
radians where it ends in ``_rad`` (joint positions are radians: ``q`` is ``[rad]``, six
values joint_1..joint_6), times in seconds (``_s``, simulated unless a description says
wall time). Every pose says its frame:

- ``world`` (W): the floor's fixed frame, z up;
- ``compartment`` (C): the compartment's frame, origin on the floor below the man-way
  centre, x through the wall into the compartment, z up (where the robot believes it is:
  perceived, unless a field says it is the twin's truth).

A planar pose is ``{frame, x_m, y_m, yaw_deg}`` (yaw counter-clockwise about +z from +x);
a 6D pose is ``{frame, position_m, quat_wxyz}`` (unit quaternion, scalar first).
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

# the checks and the search counts are the library's own records (one per concept: a field
# added there is in the API and the run log, see twin/records.py)
from manway.perception.camcheck import CameraCheck
from manway.perception.floorcheck import FloorCheck
from manway.perception.gate import GateResult
from manway.perception.wallfit import AsBuilt
from manway.planning.irm import IrmStats
from manway.twin.plant_model import PlantModel, SeatedSegment
from manway.twin.records import Finite, n_array
from manway.twin.transforms import make_transform, mat_to_quat, wrap_angle

JointVector = Annotated[list[Finite], Field(min_length=6, max_length=6, description="joint_1..joint_6 [rad]")]
Vector3 = Annotated[tuple[Finite, Finite, Finite], Field(description="x, y, z [m]"), n_array(3)]
Quat = Annotated[tuple[Finite, Finite, Finite, Finite], n_array(4)]
Pair = Annotated[tuple[Finite, Finite], n_array(2)]


class Frozen(BaseModel):
    """A record between modules: immutable, no unknown fields."""

    model_config = ConfigDict(frozen=True, extra="forbid")


class Frame(StrEnum):
    WORLD = "world"
    COMPARTMENT = "compartment"


class Phase(StrEnum):
    """The task's phases: the installation's, in order (the paper's Fig. 7), then the
    removal's (a segment locked on its seat taken out to its stand)."""

    PERCEIVE = "PERCEIVE"
    PLAN_BASE = "PLAN_BASE"
    NAVIGATE = "NAVIGATE"
    PICK = "PICK"
    INSERT = "INSERT"
    ATTACH = "ATTACH"
    RETRACT = "RETRACT"
    REACH = "REACH"
    DETACH = "DETACH"
    EXTRACT = "EXTRACT"
    PLACE = "PLACE"


# the installation's phases (a run from IDLE), and the removal's (a run from DONE, the
# segment locked on its seat: TaskMachine.remove)
PHASES: tuple[Phase, ...] = (Phase.PERCEIVE, Phase.PLAN_BASE, Phase.NAVIGATE, Phase.PICK, Phase.INSERT,
                             Phase.ATTACH, Phase.RETRACT)
REMOVAL_PHASES: tuple[Phase, ...] = (Phase.REACH, Phase.DETACH, Phase.EXTRACT, Phase.PLACE)
ALL_PHASES: tuple[Phase, ...] = PHASES + REMOVAL_PHASES


def phase_sequence(phase) -> tuple[Phase, ...]:
    """The phases of the run ``phase`` belongs to (the installation's or the removal's)."""
    return REMOVAL_PHASES if Phase(phase) in REMOVAL_PHASES else PHASES


class TaskState(StrEnum):
    """The task machine's state: IDLE, a phase (running while ``busy``, else the last one
    finished), DONE, HOLD (a run waits for the operator's decision), FAULT (a phase
    failed), ESTOP (latched), STOPPED (stopped by the operator, or an e-stop released: at
    rest, recoveries offered) or RECOVERY (a recovery moves the arm)."""

    IDLE = "IDLE"
    PERCEIVE = "PERCEIVE"
    PLAN_BASE = "PLAN_BASE"
    NAVIGATE = "NAVIGATE"
    PICK = "PICK"
    INSERT = "INSERT"
    ATTACH = "ATTACH"
    RETRACT = "RETRACT"
    REACH = "REACH"
    DETACH = "DETACH"
    EXTRACT = "EXTRACT"
    PLACE = "PLACE"
    DONE = "DONE"
    FAULT = "FAULT"
    ESTOP = "ESTOP"
    HOLD = "HOLD"
    STOPPED = "STOPPED"
    RECOVERY = "RECOVERY"


DamState = Literal["on_stand", "held", "loose", "attached"]
PerceptionMethod = Literal["hybrid", "dope", "icp"]


# --- poses ------------------------------------------------------------------------------------
class PlanarPose(Frozen):
    """A pose on the floor in ``frame``: position ``x_m``, ``y_m`` [m] and heading
    ``yaw_deg`` [deg], counter-clockwise about +z from +x, in [-180, 180]."""

    frame: Frame = Field(description="world (W) or compartment (C)")
    x_m: Finite = Field(description="x [m]")
    y_m: Finite = Field(description="y [m]")
    yaw_deg: Finite = Field(ge=-180.0, le=180.0, description="heading [deg], counter-clockwise from +x")

    @classmethod
    def of(cls, frame: Frame, xy_yaw_rad) -> PlanarPose:
        """From an array (x [m], y [m], yaw [rad]), the yaw wrapped to [-180, 180)."""
        x, y, yaw = (float(v) for v in np.asarray(xy_yaw_rad, float).reshape(3))
        return cls(frame=frame, x_m=x, y_m=y, yaw_deg=float(np.degrees(wrap_angle(yaw))))

    def array(self) -> np.ndarray:
        """(x [m], y [m], yaw [rad]): the form the planning code takes."""
        return np.array([self.x_m, self.y_m, np.radians(self.yaw_deg)])


class Pose(Frozen):
    """A 6D pose in ``frame``: ``position_m`` (x, y, z) [m] and the unit quaternion
    ``quat_wxyz`` (scalar first) of its orientation."""

    frame: Frame = Field(description="world (W) or compartment (C)")
    position_m: Vector3
    quat_wxyz: Quat = Field(description="unit quaternion w, x, y, z")

    @classmethod
    def of(cls, frame: Frame, transform) -> Pose:
        """From a 4 x 4 transform [m]."""
        t = np.asarray(transform, float)
        return cls(frame=frame, position_m=tuple(float(v) for v in t[:3, 3]),
                   quat_wxyz=tuple(float(v) for v in mat_to_quat(t[:3, :3])))

    def transform(self) -> np.ndarray:
        """The 4 x 4 transform [m]."""
        return make_transform(np.array(self.position_m), np.array(self.quat_wxyz))


def world(xy_yaw_rad) -> PlanarPose:
    return PlanarPose.of(Frame.WORLD, xy_yaw_rad)


def in_c(xy_yaw_rad) -> PlanarPose:
    return PlanarPose.of(Frame.COMPARTMENT, xy_yaw_rad)


# --- shared pieces ------------------------------------------------------------------------------
class ErrorRates(Frozen):
    """The paper's Table 4 error rates (Eqs. 23-24) [%], from the robot's start: the
    distance rate |d* - d| / d and the heading rate |psi* - psi| / |psi| (null when the
    heading to compare against is under 1 deg)."""

    translation_pct: float = Field(description="|d* - d| / d [%]")
    orientation_pct: float | None = Field(description="|psi* - psi| / |psi| [%]; null when |psi| < 1 deg")


class Contact(Frozen):
    geom_a: str
    geom_b: str
    distance_m: float = Field(description="signed distance [m] (negative: penetration)")


class Verification(Frozen):
    """What a motion's collision check looked at and found."""

    samples: int = Field(description="configurations checked along the path")
    collision_free: bool
    first_collision: int | None = Field(None, description="index of the first colliding sample")
    contacts: list[Contact] = Field(default_factory=list, description="the first colliding sample's contacts")
    margin_m: float | None = Field(None, description="the safety margin the check kept [m]")
    plant_model_id: str | None = Field(None, description="the plant model the check used (PlantModel.id)")
    plant_model_source: str | None = Field(None, description="where that model's values came from")


class JointMoveResult(Frozen):
    """A verified joint move (straight in joint space, minimum-jerk timing)."""

    duration_s: float = Field(description="the move's duration [s]")
    q_start: JointVector
    q_goal: JointVector
    verification: Verification
    q_reached: JointVector | None = Field(None, description="where the arm came to rest, when the move was waited for")


class BaseMoveResult(Frozen):
    """A verified base move: a twist held for a duration, then a ramp down to rest."""

    duration_s: float = Field(description="how long the twist is held [s]")
    pose_start_w: PlanarPose
    pose_end_predicted_w: PlanarPose = Field(description="where the base will stop (by its speed and acceleration "
                                                         "limits)")
    verification: Verification


class PassageVerification(Frozen):
    collision_free: bool = Field(description="always true: a path with any point within the margin is refused")
    margin_m: float = Field(description="the safety margin the path keeps [m]")
    min_clearance_m: float = Field(description="the smallest clearance along the path [m]")
    points: int = Field(description="configurations of the verified path")
    path_length_rad: float = Field(description="the path's length in joint space [rad]")
    plant_model_id: str | None = Field(None, description="the plant model the path was verified on (PlantModel.id)")
    plant_model_source: str | None = Field(None, description="where that model's values came from")


class FallbackTry(Frozen):
    method: str = Field(description="'policy', 'final_approach' or 'rrtconnect'")
    ok: bool
    reason: str = Field("", description="why it gave no verified path")
    planning_s: float = Field(description="wall time it took [s]")
    verify_s: float | None = Field(None, description="wall time of its path's verification, which rejected it [s]; "
                                   "None where it gave no path to verify")


class PassageResult(Frozen):
    """The trained passage policy's path from home through the man-way to a target:
    planned, verified against the live scene, started."""

    policy: str = Field(description="the policy's file stem under planning/policies/")
    target_c: Vector3 = Field(description="the TCP target in C [m]")
    planning_s: float = Field(description="wall time of the policy rollout and any fallbacks tried [s]")
    policy_distance_m: float = Field(description="closest approach of the policy's TCP to the target [m]")
    passed_waypoint: bool = Field(description="the TCP passed the man-way's centre (the waypoint)")
    method_used: Literal["policy", "final_approach", "rrtconnect"] = Field(
        description="what carried the dam: the policy alone, or its verified fallback (the final approach from "
                    "0.10 m, or the windowed RRTConnect)")
    fallback_tries: list[FallbackTry] = Field(default_factory=list,
                                              description="the methods tried before it, and why they failed")
    final_approach: bool = Field(description="the final approach closed the last gap (method_used)")
    duration_s: float = Field(description="the trajectory's duration [s]")
    verification: PassageVerification
    planned_tcp_error_m: float = Field(description="distance of the planned final TCP to the target [m], on the "
                                       "model the motion runs on (the base as localised, the perceived compartment)")
    planned_tcp_angle_deg: float = Field(default=0.0, description="the planned final tool's angle to the attach "
                                         "orientation [deg], likewise")
    planned_base_c: PlanarPose | None = Field(default=None, description="the base pose in C the passage was planned "
                                              "and verified for (as localised)")
    trajectory_q: list[JointVector] = Field(description="the verified joint path, downsampled to about 50 points [rad]")


# --- phase results --------------------------------------------------------------------------------
class Resumed(Frozen):
    """How a phase resumed after a stop went on: along the rest of its verified path."""

    after: str | None = Field(None, description="why the phase had stopped")
    legs: int = Field(0, description="verified legs run from where the arm stood")
    points: int | None = Field(None, description="configurations of the rest of the path")
    duration_s: float = Field(0.0, description="the rest's duration [s]")
    min_clearance_m: float | None = Field(None, description="the rest's smallest clearance [m]")


class PhaseResultBase(Frozen):
    wall_s: float = Field(0.0, description="wall time the phase took [s] (set by the task machine), its holds "
                                           "left out")
    resumed: Resumed | None = Field(None, description="set when the phase was resumed after a stop")
    plant_model_id: str = Field("", description="the plant model the phase's motions were planned and verified "
                                                "against (PlantModel.id; set by the task machine; '' before)")
    plant_model_source: str = Field("", description="where that model's values came from")
    verify_margin_m: float | None = Field(None, description="the safety margin every verification kept [m]")


class PerceptionChecks(Frozen):
    """What the accepted estimate was checked against."""

    source: Literal["network", "depth"] = Field(description="where the pose came from: the DOPE network, or the "
                                                            "depth-only wall detector when the network found nothing")
    gate: GateResult = Field(description="the confidence gate's verdict on the accepted estimate "
                                         "(perception/gate.py)")
    as_built: AsBuilt = Field(description="the wall as built, fitted from depth (perception/wallfit.py), in C")
    floor: FloorCheck = Field(description="the floor plane seen from the camera's kinematic pose")


class PerceiveResult(PhaseResultBase):
    """PERCEIVE: the compartment's pose from the D435i, confirmed by two agreeing frames, after
    the camera check and any moves to better views."""

    phase: Literal[Phase.PERCEIVE] = Phase.PERCEIVE
    method: PerceptionMethod
    compartment_w: PlanarPose = Field(description="the perceived compartment frame C on the floor, in W")
    pose_w: Pose = Field(description="the perceived compartment frame C, 6D, in W")
    network_pose_w: Pose | None = Field(None, description="the network's pose before ICP refinement (hybrid), in W")
    fitness: float | None = Field(description="ICP fitness: share of the cropped scene points the model explains "
                                              "[0, 1]; null for dope")
    rmse_m: float | None = Field(description="ICP inlier RMSE [m]; null for dope")
    timing_ms: dict[str, float] = Field(description="wall time of each stage of the accepted estimate [ms]")
    frames: int = Field(description="single frames tried")
    fused_frames: int = Field(description="fused sets taken (each the per-pixel median of 8-16 still frames); 0: none")
    rejected: list[str] = Field(description="why each refused frame or estimate was refused")
    camera_check: CameraCheck | None = Field(None, description="the camera check against the robot's deck: "
                                             "mounting error, depth scale and bias, noise")
    views: list[str] = Field(default_factory=list, description="the views moved to after the first was refused")
    log: list[str] = Field(default_factory=list, description="what the perception session did, step by step")
    checks: PerceptionChecks | None = Field(None, description="the accepted estimate's checks: the gate's verdict, "
                                            "the as-built wall, the floor check, the source of the pose")
    error_vs_twin_m: float = Field(description="distance [m] of the perceived C to the twin's true C on the floor "
                                               "(for the operator; the phases act on the estimate)")
    yaw_error_vs_twin_deg: float = Field(description="heading error [deg] of the perceived C against the twin's")
    error_rate_pct: ErrorRates
    plant_model: PlantModel | None = Field(None, description="the compartment as this run now knows it, which every "
                                           "later motion is planned and verified against; null: the design at "
                                           "the perceived pose")


class PlanBaseResult(PhaseResultBase):
    """PLAN_BASE: the base pose b_opt from the inverse reachability map, placed by the
    perceived compartment pose (p* = T_WC b_opt, Eq. 11)."""

    phase: Literal[Phase.PLAN_BASE] = Phase.PLAN_BASE
    b_opt_c: PlanarPose = Field(description="the chosen base pose in C")
    p_star_w: PlanarPose = Field(description="the chosen base pose in W (by the perceived compartment)")
    feasibility: float = Field(description="d at b_opt (Eq. 7) [0, 1]")
    robust_feasibility: float = Field(description="the worst d over the base-error box around b_opt [0, 1]")
    q_opt: JointVector | None = Field(description="the attach configuration at b_opt with the most clearance [rad]")
    cached: bool = Field(description="the search was served from this process's cache")
    stats: IrmStats


class DriveResult(Frozen):
    """A verified drive of the base to a goal pose (planned path, tracked, aligned)."""

    goal_w: PlanarPose
    final_pose_w: PlanarPose = Field(description="where the base stopped (the twin's truth)")
    estimate_w: PlanarPose = Field(description="where the localiser believes it stopped")
    translation_error_m: float = Field(description="final to goal on the floor [m]")
    yaw_error_deg: float = Field(description="final to goal heading [deg]")
    sim_s: float = Field(description="simulated time the drive took [s]")
    corrections: int = Field(description="final alignment corrections made")
    path_length_m: float = Field(description="length of the planned path [m]")
    contacts: int = Field(description="robot-environment contacts during the drive (0 when safe)")


class BaseEstimate(Frozen):
    """The base localised standing still (``server.task.localise``): the mean of the AMR
    localiser's fixes (sigma 5 mm / 0.2 deg each), not the twin's truth; in C by the
    perceived compartment; its offset from the passage policy's base pose ``BASE_POSE_C``
    in that pose's own frame."""

    pose_w: PlanarPose
    pose_c: PlanarPose = Field(description="the estimate in C, by the perceived compartment")
    sigma_xy_m: float = Field(description="standard deviation of the estimate in x and in y [m]")
    sigma_yaw_deg: float = Field(description="standard deviation of the estimate's heading [deg]")
    fixes: int = Field(description="localiser fixes averaged")
    sim_s: float = Field(description="simulated time stood still for them [s]")
    offset_along_m: float = Field(description="from the policy's base pose, along its heading [m]")
    offset_lateral_m: float = Field(description="from the policy's base pose, to its left [m]")
    offset_yaw_deg: float = Field(description="from the policy's base pose, heading [deg]")


class NavigateResult(DriveResult, PhaseResultBase):
    """NAVIGATE: the drive to p*."""

    phase: Literal[Phase.NAVIGATE] = Phase.NAVIGATE
    error_rate_pct: ErrorRates
    localised: BaseEstimate = Field(description="the base localised standing still after the drive")


class Segment(Frozen):
    duration_s: float
    points: int = Field(description="configurations of the verified segment")
    min_clearance_m: float


class PickSegments(Frozen):
    approach: Segment
    descend: Segment
    lift: Segment
    carry: Segment


class PickResult(PhaseResultBase):
    """PICK: the dam taken off its stand by the suction gripper, carried to the policy's
    start pose; every segment verified."""

    phase: Literal[Phase.PICK] = Phase.PICK
    segments: PickSegments
    grip_tcp_w: Vector3 = Field(description="the TCP position at the grip, in W [m]")
    seal_gap_m: float = Field(description="the worst suction cup's gap to the grip face [m]")
    seal_tilt_deg: float = Field(description="tilt of the gripper to the grip face [deg]")
    dam_state: DamState
    dam_located_offset_m: Vector3 = Field(description="where the dam was found against where it should lie, in W [m]")
    grasp_offset_m: Vector3 = Field(default=(0.0, 0.0, 0.015), description="the held dam's centre in the tool frame, "
                                    "measured at the seal (the located grip face against the TCP) [m]; nominal (0, 0, "
                                    "half its thickness)")


class BaseMoveTry(Frozen):
    turn_deg: float = Field(description="the turn in place [deg]")
    drive_m: float = Field(description="the straight drive along the heading [m]")
    after: BaseEstimate = Field(description="the base re-localised after the move")


class BaseReplacement(Frozen):
    """The base re-placed onto the policy's pose, closed-loop: move (turn, drive), re-localise,
    again while beyond the policy's envelope, at most a few times."""

    from_c: PlanarPose = Field(description="the estimate before, in C")
    to_c: PlanarPose = Field(description="the last estimate, in C")
    turn_deg: float = Field(description="the first turn in place [deg]")
    drive_m: float = Field(description="the first straight drive along the heading [m]")
    tries: list[BaseMoveTry] = Field(default_factory=list, description="each move and the estimate after it")


class InsertResult(PassageResult, PhaseResultBase):
    """INSERT: the dam carried through the man-way to the attach pose by the policy."""

    phase: Literal[Phase.INSERT] = Phase.INSERT
    base_before_c: PlanarPose = Field(description="the base in C before the passage (by the perceived compartment)")
    localised: BaseEstimate | None = Field(default=None, description="the base as localised just before the "
                                           "passage: the pose it was planned and verified for")
    envelope_m: float = Field(default=0.0, description="the base offset the policy is planned for without a "
                              "re-placement, translation [m]")
    envelope_deg: float = Field(default=0.0, description="likewise, heading [deg]")
    replaced_base: BaseReplacement | None = Field(description="the verified re-placement onto the policy's base "
                                                              "pose, if the base stood off it")
    attach_error_m: float = Field(description="the dam's distance to its attach pose after the passage [m]")
    attach_error_deg: float = Field(description="the dam's angle to its attach pose after the passage [deg]")


class SeatCorrection(Frozen):
    """A small verified joint move onto the attach pose's IK (where the dam was measured off)."""

    before_m: float = Field(description="the estimated error before it [m]")
    before_deg: float = Field(description="the estimated error before it [deg]")
    duration_s: float
    points: int
    min_clearance_m: float


class SeatLook(Frozen):
    """ATTACH's close-range look at the seat (:mod:`perception.seatfit`): where it looked
    from, what the fit rests on, and how far the seat it measured is from where the pose
    chain (base as localised, perceived compartment) had it."""

    back_off_m: float = Field(description="the tool backed off the attach pose along its axis to look [m]")
    points: int = Field(description="depth points on the seat's face")
    plane_rms_m: float = Field(description="their rms from the fitted face plane [m]")
    edges: dict[str, float] = Field(description="the plate's edges seen (+x, -x, +y, -y) and their spans [m]")
    pose_chain_error_m: float = Field(description="the dam's error at INSERT's end by the pose chain (arm joints, "
                                      "grasp, base as localised, perceived compartment) [m]")
    pose_chain_error_deg: float = Field(description="likewise [deg]")
    measured_error_m: float = Field(description="the dam's error at INSERT's end against the seat as seen [m]")
    measured_error_deg: float = Field(description="likewise [deg]")


class AttachResult(PhaseResultBase):
    """ATTACH: the dam re-measured at the seat (corrected by a small verified move if off),
    locked to it within the seating tolerance (3 mm / 1 deg), the vacuum released."""

    phase: Literal[Phase.ATTACH] = Phase.ATTACH
    locked: bool
    position_error_m: float = Field(description="[m] to the attach pose (the seat's own lock, for evaluation)")
    angle_error_deg: float = Field(description="[deg] to the attach pose (the seat's own lock, for evaluation)")
    estimated_error_m: float = Field(default=0.0, description="[m] to the attach pose as the console measured it "
                                     "before releasing: the arm's joints and the grasp against the seat as its "
                                     "close-range look saw it")
    estimated_error_deg: float = Field(default=0.0, description="[deg] likewise")
    tolerance_m: float = Field(default=0.003, description="the seating tolerance [m]")
    tolerance_deg: float = Field(default=1.0, description="the seating tolerance [deg]")
    correction: SeatCorrection | None = Field(default=None, description="the correction made before the lock")
    localised: BaseEstimate | None = Field(default=None, description="the base as localised at the seat")
    seat_look: SeatLook | None = Field(default=None, description="the close-range look at the seat it measured with")
    seated: SeatedSegment | None = Field(default=None, description="the segment as locked, as this run knows it: "
                                         "the dam at the lock (the joints reached, the grasp PICK measured) "
                                         "against the seat as the close-range look saw it, on the seat where C "
                                         "has it; handed to its slot, it is a known obstacle of every later "
                                         "verification")


class ReversedPath(Frozen):
    points: int = Field(description="configurations of the reversed INSERT path")
    leave_points: int = Field(description="of which the first, checked without the released dam and no margin")
    min_clearance_m: float | None = Field(description="smallest clearance of the rest [m]; null if there is none")


class RetractResult(PhaseResultBase):
    """RETRACT: back out along the inserted path (verified again), then to the home pose."""

    phase: Literal[Phase.RETRACT] = Phase.RETRACT
    reversed: ReversedPath | None = Field(description="the reversed INSERT path; null without one in this run")
    home: JointMoveResult


class LegsRun(Frozen):
    """Verified legs a phase ran (each verified again on the current plant model, the other
    seated segments in it, before the first moved)."""

    legs: int = Field(description="how many legs")
    points: int = Field(description="their configurations")
    duration_s: float = Field(description="their time [s]")
    min_clearance_m: float | None = Field(description="smallest clearance of the legs checked with the margin "
                                          "[m]; null if none was")


class ReachResult(PhaseResultBase):
    """REACH: the empty arm in through the man-way to the segment locked on its seat: to the
    passage's start, then the run's INSERT path forward, its last part (onto the face, the
    cups meet it) checked without the segment and no margin; the arm where ATTACH left it."""

    phase: Literal[Phase.REACH] = Phase.REACH
    slot: int = Field(ge=0, description="the seat's slot whose segment is taken out")
    to_start: JointMoveResult | None = Field(description="the verified joint move to the passage's start (null: "
                                             "resumed on the way in)")
    way_in: LegsRun


class DetachResult(PhaseResultBase):
    """DETACH: the vacuum on, the cups sealed on the installed face, the seat unlocked; the
    gripper holds the segment."""

    phase: Literal[Phase.DETACH] = Phase.DETACH
    seal_gap_m: float = Field(description="the worst suction cup's gap to the face [m]")
    seal_tilt_deg: float = Field(description="tilt of the gripper to the face [deg]")
    vacuum_kpa: float = Field(description="the vacuum when the seat let go [kPa]")
    dam_state: DamState


class ExtractResult(PhaseResultBase):
    """EXTRACT: the held segment carried out along the run's INSERT path reversed."""

    phase: Literal[Phase.EXTRACT] = Phase.EXTRACT
    way_out: LegsRun
    dam_state: DamState


class PlaceResult(PhaseResultBase):
    """PLACE: PICK's path reversed (carry, lift) onto the stand, the vacuum off, the dam
    checked on its stand, then off its face (descent, approach reversed) and home."""

    phase: Literal[Phase.PLACE] = Phase.PLACE
    onto_stand: LegsRun
    away: LegsRun
    home: JointMoveResult
    dam_state: DamState


PhaseResult = Annotated[PerceiveResult | PlanBaseResult | NavigateResult | PickResult | InsertResult | AttachResult
                        | RetractResult | ReachResult | DetachResult | ExtractResult | PlaceResult,
                        Field(discriminator="phase")]
RESULT_TYPES: dict[Phase, type[PhaseResultBase]] = {
    Phase.PERCEIVE: PerceiveResult, Phase.PLAN_BASE: PlanBaseResult, Phase.NAVIGATE: NavigateResult,
    Phase.PICK: PickResult, Phase.INSERT: InsertResult, Phase.ATTACH: AttachResult, Phase.RETRACT: RetractResult,
    Phase.REACH: ReachResult, Phase.DETACH: DetachResult, Phase.EXTRACT: ExtractResult, Phase.PLACE: PlaceResult,
}


# --- the task ----------------------------------------------------------------------------------------
HoldPoint = Literal["after PERCEIVE", "before INSERT"]


class HoldDetails(Frozen):
    """What a hold's decision is made on: after PERCEIVE the pose and the fit against its
    thresholds; before INSERT the verified path, its minimum clearance and duration."""

    x_m: float | None = Field(None, description="the perceived compartment in W: x [m]")
    y_m: float | None = Field(None, description="y [m]")
    yaw_deg: float | None = Field(None, description="heading [deg]")
    fitness: float | None = Field(None, description="ICP fitness [0, 1]")
    min_fitness: float | None = Field(None, description="the fitness an estimate needs [0, 1]")
    rmse_m: float | None = Field(None, description="ICP inlier RMSE [m]")
    max_rmse_m: float | None = Field(None, description="the RMSE an estimate may have at most [m]")
    method: PerceptionMethod | None = None
    frames: int | None = None
    fused_frames: int | None = None
    policy: str | None = Field(None, description="the passage policy that planned the path")
    duration_s: float | None = Field(None, description="the verified path's duration [s]")
    min_clearance_m: float | None = Field(None, description="its smallest clearance [m]")
    margin_m: float | None = Field(None, description="the margin it was verified with [m]")
    points: int | None = Field(None, description="configurations of the verified path")
    trajectory_q: list[JointVector] | None = Field(None, description="the verified path, downsampled [rad]")
    nominal_x_m: float | None = Field(None, description="after PERCEIVE: where the compartment is expected (the "
                                                        "nominal layout) in W: x [m]")
    nominal_y_m: float | None = Field(None, description="y [m]")
    nominal_yaw_deg: float | None = Field(None, description="heading [deg]")
    deviation_m: float | None = Field(None, description="the perceived position's distance from the nominal [m]")
    deviation_deg: float | None = Field(None, description="the perceived heading's difference from the nominal [deg]")
    limit_m: float | None = Field(None, description="how far (per axis) the compartment may stand from the nominal [m]")
    limit_deg: float | None = Field(None, description="how far its heading may be from the nominal [deg]")
    approve_starts: str | None = Field(None, description="what Approve starts, in words")
    approve_duration_s: float | None = Field(None, description="how long that takes: the verified motion's "
                                                               "duration, or the run history's mean [s]")


class Hold(Frozen):
    """Where a run waits for the operator's approval, and what to check."""

    point: HoldPoint
    summary: str
    details: HoldDetails = Field(default_factory=lambda: HoldDetails(), description="what the decision is made on")
    since: float | None = Field(None, description="when the hold began (Unix time [s])")


class Interrupted(Frozen):
    """Where a stopped run was."""

    phase: Phase | None = Field(description="the phase the stop interrupted (or the last one finished)")
    finished: bool = Field(description="that phase had finished: the stop came between phases")
    cause: Literal["e-stop", "fault", "operator", "link"]
    reason: str
    remaining: list[Phase] = Field(description="the phases the run would still run, the interrupted one first")
    mode: Literal["run", "step"] = Field(description="a whole-task run or single steps")
    at: float = Field(description="when (Unix time [s])")


class Situation(Frozen):
    """Where the arm and the dam are now (the twin, by the perceived compartment)."""

    arm: str = Field(description="in the man-way, at home, or outside the man-way")
    arm_in_manway: bool = Field(description="the TCP, the gripper or the held dam is past the man-way's front face")
    arm_home: bool = Field(description="every joint within 0.01 rad of the home keyframe")
    past_front_face_m: float = Field(description="how far the robot reaches past the front face [m] (< 0: before it)")
    dam: DamState
    dam_text: str = Field(description="held by the gripper, on its stand, on the seat, dropped")
    vacuum_on: bool
    sealed: bool
    stopped: bool = Field(description="the e-stop is latched")
    text: str


class OfferDetail(Frozen):
    how: str | None = Field(None, description="what it does, in words")
    legs: int | None = Field(None, description="verified legs it runs")
    duration_s: float | None = Field(None, description="its motion's duration [s]")
    min_clearance_m: float | None = Field(None, description="the smallest clearance of its legs verified with the "
                                                            "margin [m]")
    refused: str | None = Field(None, description="why its verification refused it")


class Offer(Frozen):
    """A recovery after a stop, checked now: available, or why not."""

    action: Literal["resume", "retract", "put_back"]
    label: str
    available: bool
    why: str | None = Field(None, description="why it is not available")
    detail: OfferDetail | None = Field(None, description="what it would do, verified now")
    phases: list[Phase] | None = Field(None, description="resume: the phases it runs")
    recommended: bool = Field(False, description="the one recommended now (at most one)")
    because: str | None = Field(None, description="why it is recommended")


class RecoveryDone(Frozen):
    """A recovery run in this run."""

    action: Literal["retract", "put_back"]
    ok: bool
    error: str | None = None
    legs: int | None = None
    duration_s: float | None = Field(None, description="the motion's duration [s]")
    min_clearance_m: float | None = Field(None, description="the smallest clearance of the legs verified with the "
                                                            "margin [m]")
    dam_state: DamState | None = None
    wall_s: float | None = None
    t: float = Field(description="when it ended (Unix time [s])")
    plant_model_id: str | None = Field(None, description="the plant model its motions were verified against")
    verify_margin_m: float | None = Field(None, description="the safety margin its verifications kept [m]")


class Holds(Frozen):
    """Where a multi-phase run stops for the operator's approval."""

    after_perceive: bool = Field(description="wait after PERCEIVE (check the pose)")
    before_insert: bool = Field(description="wait before INSERT (check the pick and the plan)")


class TaskSummary(Frozen):
    state: TaskState
    busy: bool = Field(description="a phase is running (or the run waits on a hold)")
    next_phase: Phase | None = Field(description="the phase a step would start; null when none may start")
    fault_reason: str | None = Field(description="why the task is in FAULT (or was e-stopped)")
    run_id: int | None = Field(description="the run in progress or last run, until a reset")


class TaskStatus(TaskSummary):
    """The task machine now: its state, this run's phase results and the operator holds."""

    phase: Phase | None = Field(None, description="the phase running, or the last one started in this run")
    phase_started: float | None = Field(description="when the current phase started (Unix time [s])")
    results: dict[Phase, PhaseResult] = Field(description="every finished phase's result in this run")
    hold: Hold | None = Field(description="where the run waits for the operator's approval, if it does")
    holds: Holds
    interrupted: Interrupted | None = Field(None, description="where a stopped run was")
    situation: Situation | None = Field(None, description="where the arm and the dam are now")
    recoveries: list[Offer] | None = Field(None, description="the recoveries after a stop, checked now (null: none "
                                                             "checked)")
    recoveries_planning: bool = Field(False, description="the recoveries are being checked")
    recovered: list[RecoveryDone] = Field(default_factory=list, description="the recoveries run in this run")
    seated: list[SeatedSegment] = Field(default_factory=list, description="the segments in place that every "
                                        "verification accounts for (each handed to its slot after its ATTACH; "
                                        "kept across runs until a scene reset)")
    allowed: dict[str, str | None] | None = Field(None, description="each command: null when the state allows it "
                                                                    "now, else why not (in words)")
    server_time: float | None = Field(None, description="the console's clock (Unix time [s])")


# --- the robot and the scene -------------------------------------------------------------------------
class Twist(Frozen):
    v_m_s: float = Field(description="forward speed [m/s]")
    omega_rad_s: float = Field(description="yaw rate [rad/s], counter-clockwise")


class RobotState(Frozen):
    """The twin now (its truth; the phases act on their own estimates)."""

    time_s: float = Field(description="simulated time [s]")
    q: JointVector = Field(description="joint positions joint_1..joint_6 [rad]")
    qdot: JointVector = Field(description="joint speeds [rad/s]")
    q_ref: JointVector = Field(description="the joint servos' reference [rad]")
    base_pose_w: PlanarPose
    base_twist: Twist
    odometry_w: PlanarPose = Field(description="the base pose as the wheel odometry reports it (drifts)")
    tcp_pose_w: Pose = Field(description="the tool centre point (MJCF site tcp)")
    vacuum_on: bool
    sealed: bool = Field(description="the suction cups hold a part")
    vacuum_kpa: float = Field(description="vacuum at the cups [kPa]")
    dam_state: DamState
    dam_pose_w: Pose
    arm_moving: bool
    stopped: bool = Field(description="e-stopped: motion is refused until a reset")
    scenario_seed: int | None = Field(description="the scene's seed; null: the nominal layout")
    task: TaskSummary


class Scenario(Frozen):
    """One testbed layout (the twin's truth)."""

    seed: int | None = Field(description="null: the nominal layout of the MJCF")
    compartment_w: PlanarPose = Field(description="the compartment frame C on the floor")
    robot_start_w: PlanarPose = Field(description="the base's start pose")
    light_intensity: float = Field(description="scale of the key light's diffuse colour")
    light_offset_m: Vector3 = Field(description="the key light's offset [m]")
    wall_rgb: Vector3 = Field(description="wall colour, each 0-1")
    floor_rgb: Vector3 = Field(description="floor colour, each 0-1")
    dam_offset_m: Pair = Field(description="the dam's placement on its stand (x, y in C) [m]")

    @classmethod
    def of(cls, sc) -> Scenario:
        """From a :class:`twin.scenario.Scenario`."""
        return cls(seed=sc.seed, compartment_w=world(sc.compartment_pose), robot_start_w=world(sc.robot_start),
                   light_intensity=sc.light_intensity, light_offset_m=tuple(sc.light_offset_m),
                   wall_rgb=tuple(sc.wall_rgb), floor_rgb=tuple(sc.floor_rgb), dam_offset_m=tuple(sc.dam_offset_m))


# --- services a script calls on their own -------------------------------------------------------------
class PerceptionEstimate(Frozen):
    """One pose estimate of the compartment from the camera as it looks now (no motion)."""

    found: bool = Field(description="a trustworthy pose was found; else ``reason`` says why not")
    reason: str = Field(description="ok, empty_depth, no_detection or low_confidence")
    method: PerceptionMethod
    pose_w: Pose | None = Field(description="the compartment frame C, 6D, in W; null when not found")
    compartment_w: PlanarPose | None = Field(description="C on the floor, in W; null when not found")
    fitness: float | None = Field(description="ICP fitness [0, 1]; null for dope")
    rmse_m: float | None = Field(description="ICP inlier RMSE [m]; null for dope")
    timing_ms: dict[str, float] = Field(description="wall time of each stage [ms] (dope, pnp, cloud, icp, total)")
    frames: int = Field(description="frames taken; more than one are fused by the per-pixel median depth")
    sim_time_s: float = Field(description="simulated time of the (last) frame [s]")
    error_vs_twin_m: float | None = Field(description="distance to the twin's true C on the floor [m] (the twin's "
                                                      "truth, for checking)")
    yaw_error_vs_twin_deg: float | None = Field(description="heading error against the twin's C [deg]")


class IrmGrid(Frozen):
    """Candidate base poses in C: ``nx`` x ``ny`` cells over ``x_m`` x ``y_m`` (cell
    centres) and yaws from ``yaw_deg[0]`` to ``yaw_deg[1]`` in ``yaw_step_deg`` steps (both
    ends included). The defaults are the paper's 50 x 50 x 361 grid."""

    x_m: Pair = Field((-1.15, -0.75), description="x range of the grid in C [m]")
    y_m: Pair = Field((-0.10, 0.10), description="y range of the grid in C [m]")
    nx: int = Field(50, ge=2, le=200, description="cells along x")
    ny: int = Field(50, ge=2, le=200, description="cells along y")
    yaw_deg: Pair = Field((-90.0, 90.0), description="yaw range [deg], within [-180, 180]")
    yaw_step_deg: Finite = Field(0.5, ge=0.1, le=45.0, description="yaw step [deg]")


class ScoreStats(Frozen):
    """How the base poses of the grid scored (d = |b| / max |b|, Eq. 7)."""

    feasible_share: float = Field(description="share of the grid's poses with a collision-free IK branch [0, 1]")
    mean_feasibility: float = Field(description="mean d over the grid [0, 1]")
    best_cell_score: float = Field(description="the best per-cell score (Eqs. 5-8 over cells) [0, 1]")
    mean_cell_score: float = Field(description="mean per-cell score [0, 1]")
    max_robust: float = Field(description="the best worst-case d over the base-error box [0, 1]")


class IrmOut(Frozen):
    """An IRM search: the best base pose for the target and how the grid scored."""

    target_c: Pose = Field(description="the TCP target searched for, in C")
    grid: IrmGrid
    margin_m: float = Field(description="the safety margin the collision checks kept [m]")
    b_opt_c: PlanarPose = Field(description="the best base pose, in C")
    p_star_w: PlanarPose | None = Field(description="b_opt in W by this run's perceived compartment; null before "
                                                    "PERCEIVE")
    feasibility: float = Field(description="d at b_opt [0, 1]")
    robust_feasibility: float = Field(description="the worst d over the base-error box around b_opt [0, 1]")
    q_opt: list[JointVector] = Field(description="the collision-free attach configurations at b_opt, most clearance "
                                                 "first [rad]")
    scores: ScoreStats
    stats: IrmStats
    cached: bool = Field(description="served from this process's cache (the task's own search)")


class IrmCell(Frozen):
    x_m: float = Field(description="cell centre x in C [m]")
    y_m: float = Field(description="cell centre y in C [m]")
    x_w_m: float | None = Field(description="cell centre x in W [m] by the run's perceived compartment")
    y_w_m: float | None = Field(description="cell centre y in W [m]")
    score: float = Field(description="best d over yaw [0, 1]")
    mean: float = Field(description="mean d over yaw [0, 1]")
    cell_score: float = Field(description="the paper's per-cell score [0, 1]")
    robust: float = Field(description="best worst-case d over yaw [0, 1]")
    yaw_deg: float = Field(description="the yaw giving ``score``, in C [deg]")


class IrmMap(Frozen):
    """The heat map of the last IRM search (the task's or a script's), cell by cell."""

    target_c: Pose
    grid: IrmGrid
    b_opt_c: PlanarPose
    b_opt_w: PlanarPose | None = Field(description="b_opt in W by the run's perceived compartment; null before "
                                                   "PERCEIVE")
    cells: list[IrmCell] = Field(description="nx x ny cells, x-major")


class TrajectorySample(Frozen):
    t_s: float = Field(description="simulated time [s]")
    phase: Phase
    q: JointVector = Field(description="joint positions [rad]")
    tcp_w_m: Vector3 = Field(description="the TCP position in W [m]")
    base_w: PlanarPose


class RunTrajectory(Frozen):
    """What the robot did in a run, sampled while its phases ran."""

    run_id: int
    period_s: float = Field(description="sampling period in simulated time [s]")
    samples: list[TrajectorySample]


class PointCloud(Frozen):
    """The D435i depth cloud now, in W."""

    frame: Frame
    sim_time_s: float = Field(description="simulated time of the frame [s]")
    stride: int = Field(description="every stride-th pixel in both directions")
    points_m: list[Vector3] = Field(description="valid depth points, x, y, z in W [m]")


class Paths(Frozen):
    """The TCP paths of this run's INSERT: planned (the verified trajectory) and executed
    (sampled), in W."""

    planned_tcp_w_m: list[Vector3] = Field(description="the planned TCP path in W [m]; empty before INSERT")
    waypoint_w_m: Vector3 = Field(description="the man-way's centre (MJCF site waypoint) in W [m]")
    executed_tcp_w_m: list[Vector3] = Field(description="the executed TCP path in W [m], sampled during INSERT")


class Layer(Frozen):
    name: str = Field(description="the layer's name in the 3D view")
    href: str = Field(description="where its data is read")
    description: str


# --- events ------------------------------------------------------------------------------------------
class EventBase(Frozen):
    seq: int = Field(description="increasing number of the event")
    t: float = Field(description="Unix time [s]")


class StateEvent(EventBase):
    type: Literal["state"] = "state"
    from_state: TaskState
    to_state: TaskState
    reason: str | None
    phase: Phase | None = Field(None, description="the phase running, or the last one started in the run")


class ResultEvent(EventBase):
    type: Literal["result"] = "result"
    phase: Phase
    ok: bool


class HoldEvent(EventBase):
    type: Literal["hold"] = "hold"
    point: HoldPoint
    summary: str


class DecisionEvent(EventBase):
    type: Literal["decision"] = "decision"
    point: HoldPoint
    decision: Literal["approve", "refuse"] | None = Field(description="null: the run was cancelled while on hold")
    reason: str = Field("", description="the operator's reason")


class NamedEvent(EventBase):
    """Something a phase or the console reports on the way (sealed, attached, link_lost)."""

    type: Literal["event"] = "event"
    name: str
    data: dict[str, float | int | str | bool | None] = Field(description="what it reports, by name (units in names)")


Event = Annotated[StateEvent | ResultEvent | HoldEvent | DecisionEvent | NamedEvent, Field(discriminator="type")]


class Events(Frozen):
    """Events after ``after``, in order; empty when none came before the timeout."""

    events: list[Event]
    last_seq: int = Field(description="the newest event's seq: pass it as ``after`` to wait for the next")
    oldest_seq: int | None = Field(description="the oldest event still kept; older ones are gone (a gap: missed)")
