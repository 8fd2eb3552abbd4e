"""Request and response models of the REST API (pydantic; they make the OpenAPI schema).

The results of the task's phases, the poses and the robot's state are the task layer's
records (:mod:`server.task.models`), re-exported here: one contract from phase to route.
Request models are strict (unknown fields are refused) and reusable, e.g. to validate
the same commands arriving over the WebSocket.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, JsonValue, model_validator

from manway.server.task.models import (  # noqa: F401  (re-exported: the API's result models)
    PHASES,
    AttachResult,
    BaseMoveResult,
    DriveResult,
    Events,
    Finite,
    Frame,
    Hold,
    Holds,
    InsertResult,
    IrmGrid,
    IrmMap,
    IrmOut,
    IrmStats,
    JointMoveResult,
    JointVector,
    Layer,
    NavigateResult,
    PassageResult,
    Paths,
    PerceiveResult,
    PerceptionEstimate,
    PerceptionMethod,
    Phase,
    PhaseResult,
    PickResult,
    PlanarPose,
    PlanBaseResult,
    PointCloud,
    Pose,
    RetractResult,
    RobotState,
    RunTrajectory,
    Scenario,
    TaskState,
    TaskStatus,
    TaskSummary,
    Vector3,
    n_array,
)
from manway.server.task.replay import RunTimeline, TimelineMark  # noqa: F401  (re-exported)
from manway.server.task.run_report import RunReport  # noqa: F401  (re-exported)
from manway.twin.constants import MIN_SPEED_FRACTION as MIN_SPEED  # slower asks for ~1/speed path samples


class Strict(BaseModel):
    """A command body: no unknown fields, no coercion (``false`` is no seed, ``"1"`` no boolean;
    an integer stands for a float, nothing else does)."""

    model_config = ConfigDict(extra="forbid", strict=True)


# --- requests -------------------------------------------------------------------------------------
class SceneReset(Strict):
    seed: int | None = Field(None, ge=0, le=2**31 - 1, description="scenario seed; null: the nominal layout")


class Gripper(Strict):
    on: bool = Field(description="true: vacuum on (seals on the dam's face); false: release")
    emergency_release: bool = Field(False, description="with on=false: let go of a held dam that nothing "
                                                       "supports (it falls loose where it is); logged with that "
                                                       "consequence. Without it such a release is refused (409)")


class JointMove(Strict):
    q: JointVector = Field(description="joint goal joint_1..joint_6 [rad]")
    speed: Finite = Field(0.5, ge=MIN_SPEED, le=1, description="peak joint speed as a fraction of the velocity "
                                                               "limits, 0.01 to 1; a move lasts at most 120 s (422)")


class BaseMove(Strict):
    v: Finite = Field(description="forward speed [m/s]")
    omega: Finite = Field(description="yaw rate [rad/s]")
    duration_s: Finite = Field(ge=0.01, le=20, description="how long the twist is held [s], 0.01 to 20")


class PolicyExecute(Strict):
    target_c: Annotated[list[Finite], Field(min_length=3, max_length=3)] | None = Field(
        None, description="TCP target x, y, z [m] in C; null: the attach target")
    speed: Finite = Field(0.5, ge=MIN_SPEED, le=1, description="fraction of the velocity limits, 0.01 to 1")


class Decision(Strict):
    reason: str = Field("", max_length=500, description="why the operator approves or refuses (logged)")


class Recover(Strict):
    action: Literal["resume", "retract", "put_back"] = Field(
        description="resume: the interrupted phase re-planned from here, then the rest of the run; retract: the "
                    "arm home along the reversed verified path; put_back: the held dam onto its stand, the arm home")


class TaskHolds(Strict):
    """A partial update: each hold given is set, a hold left out keeps its value."""

    after_perceive: bool | None = Field(None, description="in a run, wait for approval after PERCEIVE")
    before_insert: bool | None = Field(None, description="in a run, wait for approval before INSERT")

    @model_validator(mode="after")
    def _names_one(self) -> TaskHolds:
        if self.after_perceive is None and self.before_insert is None:
            raise ValueError("name at least one hold: after_perceive and/or before_insert")
        return self


MAX_IRM_POSES = 2_000_000  # base poses one IRM request may score (the paper's grid: 902,500)


class PerceptionEstimateRequest(Strict):
    method: PerceptionMethod | None = Field(None, description="hybrid (network + PnP + ICP), dope (network + PnP) or "
                                                              "icp (ICP alone); null: the console's configured method")
    frames: int = Field(1, ge=1, le=16, description="frames to take in one burst; more than one are fused "
                                                    "(per-pixel median depth)")


class IrmComputeRequest(Strict):
    target_c: Pose | None = Field(None, description="the TCP target in C (frame compartment); null: the attach "
                                                    "target, the MJCF site target")
    grid: IrmGrid = Field(default_factory=IrmGrid, description="the candidate base poses; default the paper's")
    margin_m: Finite | None = Field(None, ge=0.0, le=0.1, description="safety margin of the collision checks [m]; "
                                                                      "null: the console's")

    @model_validator(mode="after")
    def _check(self) -> IrmComputeRequest:
        if self.target_c is not None and self.target_c.frame != Frame.COMPARTMENT:
            raise ValueError(f"target_c must be in the compartment frame, got frame {self.target_c.frame.value!r}")
        g = self.grid
        for name, (lo, hi) in (("x_m", g.x_m), ("y_m", g.y_m), ("yaw_deg", g.yaw_deg)):
            if not lo < hi:
                raise ValueError(f"grid.{name} must be (low, high) with low < high, got {[lo, hi]}")
        if not (-180.0 <= g.yaw_deg[0] and g.yaw_deg[1] <= 180.0):
            raise ValueError(f"grid.yaw_deg must lie within [-180, 180], got {list(g.yaw_deg)}")
        poses = g.nx * g.ny * (int(round((g.yaw_deg[1] - g.yaw_deg[0]) / g.yaw_step_deg)) + 1)
        if poses > MAX_IRM_POSES:
            raise ValueError(f"the grid has {poses} base poses; at most {MAX_IRM_POSES} (fewer cells or a "
                             "coarser yaw step)")
        return self


class NavigationGoto(Strict):
    goal: PlanarPose = Field(description="where the base should stop: frame world, or compartment (placed by the "
                                         "run's perceived compartment, before PERCEIVE by the twin's)")


# --- responses ------------------------------------------------------------------------------------
class Alarm(BaseModel):
    source: Literal["run_log", "stop_line"]
    kind: Literal["unwritable", "proof", "down", "stalled"] = Field(
        description="run_log unwritable: commits fail now (rows wait, in order); proof: the log failed its check "
                    "at start. stop_line down: its process died (restarted by the console); stalled: its "
                    "heartbeat is late")
    reason: str | None
    since: float | None = Field(description="since when [s since the epoch]")
    first_bad_id: int | None = Field(description="proof: the first row that fails it")
    pending_rows: int | None = Field(description="unwritable: rows waiting to be written")


class StopLineOut(BaseModel):
    state: Literal["up", "stalled", "down"] = Field(description="up: serving, its heartbeat fresh")
    host: str
    port: int = Field(description="POST http://<host>:<port>/estop stops the robot (no token needed)")
    pid: int | None
    since: float | None = Field(description="down since [s since the epoch]")
    restarts: int = Field(description="times the console restarted it after it died")
    last_exit: str | None = Field(description="how it last ended")
    heartbeat_age_s: float | None
    latched: bool = Field(description="a stop on the line holds until POST /api/reset (with the token)")
    seq: int = Field(description="stops latched on the line since the console started")


class SiteInfo(BaseModel):
    name: str = Field(description="the site's name (twin/sites/, a site file)")
    manway: str = Field(description="the man-way the job is at")
    sha256: str = Field(description="the site file's sha256 (what each run's log records)")
    built_from: str = Field(description="'the site file' or 'the committed scene' (the testbed's)")
    manways: list[str] = Field(description="the site's man-ways (ids), the job's one among them")


class Health(BaseModel):
    status: Literal["ok"]
    sim_running: bool
    task_state: TaskState
    alarms: list[Alarm] = Field(description="what needs the operator's attention; empty when all is well")
    stop_line: StopLineOut | None = Field(None, description="the stop on its own path (docs/stop-path.md); null "
                                                            "when not served (MANWAY_STOP_PORT=0)")
    site: SiteInfo | None = Field(None, description="the site the twin was built from")


class Station(BaseModel):
    """Who: the station's name (its operator's, or a script's) and its client kind."""

    station: str = Field(description="the station's name (X-Manway-Station), else the client at its address")
    client: str = Field(description="page, script (or service: the console itself)")


class AuthOut(BaseModel):
    token_ok: bool
    station: Station | None = Field(None, description="the station this request named (X-Manway-Station), or the "
                                                      "script at its address")


# --- command ownership and alarms ------------------------------------------------------------------
class CommandRequest(Station):
    at: float = Field(description="when it asked (Unix time [s])")


class StopBy(Station):
    via: str = Field(description="api (POST /api/estop, the command socket) or stop_line")
    at: float = Field(description="when it latched (Unix time [s])")
    peer: str | None = Field(None, description="(stop line) the peer's address:port")


class CommandStatus(BaseModel):
    """Who holds command, who asks for it, and who latched the stop now in force."""

    holder: Station | None = Field(description="the station in command (null: nobody; the first command takes it)")
    since: float | None = Field(description="since when (Unix time [s])")
    request: CommandRequest | None = Field(description="a station asking the holder for command")
    stop_by: StopBy | None = Field(description="who latched the e-stop now in force (null: none is)")


class TakeCommand(Strict):
    reason: str = Field(min_length=1, max_length=500, description="why command is taken without a grant (logged)")


class AlarmOut(BaseModel):
    """One alarm of the list (NUREG-0700 style): priority, when, the data behind it, its
    acknowledgement and its return to normal."""

    id: int
    key: str = Field(description="the condition: estop, fault, clearance, dam_loose, stop_line_*, run_log_*")
    priority: int = Field(ge=1, le=3, description="1 high, 2 medium, 3 low")
    text: str = Field(description="what is wrong, in words")
    data: dict[str, JsonValue] = Field(description="the values behind it")
    raised: float = Field(description="when it was raised (Unix time [s])")
    active: bool = Field(description="its condition holds now (false: back to normal)")
    cleared: float | None = Field(description="when it returned to normal")
    acknowledged: float | None = Field(description="when the operator acknowledged it")
    acknowledged_by: Station | None = None
    returns: int = Field(0, description="how often its condition came back before it was acknowledged")


class SceneOut(BaseModel):
    scenario: Scenario


class GripperOut(BaseModel):
    vacuum_on: bool
    sealed: bool = Field(description="the cups hold a part")
    dam_state: Literal["on_stand", "held", "loose", "attached"]


class EStopOut(BaseModel):
    state: TaskState
    latency_ms: float = Field(description="command received to zero-velocity command [ms]")
    steps_after: int = Field(description="physics steps (2 ms) the twin ran between receipt and the command")


class RunSummary(BaseModel):
    run_id: int
    started: float = Field(description="first log row of the run (Unix time [s])")
    ended: float = Field(description="last log row of the run (Unix time [s])")
    rows: int = Field(description="log rows of the run")
    last_state: TaskState | Literal["INTERRUPTED"] | None = Field(
        description="the run's outcome: its first terminal state (DONE, FAULT, ESTOP, never rewritten by what came "
                    "after; INTERRUPTED when the service stopped during it), else its last state")
    reason: str | None = Field(description="the reason given with that state")
    site: str | None = Field(None, description="the site the run ran at (its name; null: logged before sites)")
    manway: str | None = Field(None, description="the site's man-way the run worked on")
    station: str | None = Field(None, description="the station whose command started the run")
    client: str | None = Field(None, description="that station's client: page, script or service")


class PhaseFailure(BaseModel):
    error: str = Field(description="why the phase failed")
    type: str = Field(description="the error's class")
    wall_s: float = Field(description="wall time until it failed [s]")


class Transition(BaseModel):
    ts: float = Field(description="Unix time [s]")
    from_state: TaskState | None
    to_state: TaskState | Literal["INTERRUPTED"] = Field(
        description="INTERRUPTED: the service stopped during the run (marked at the restart)")
    reason: str | None


class CommandRow(BaseModel):
    id: int = Field(description="log row id")
    ts: float = Field(description="Unix time [s]")
    name: str = Field(description="the console method, e.g. move_joints")
    payload: dict[str, JsonValue] = Field(description="the command's arguments as received")


class RunOut(BaseModel):
    run_id: int
    results: dict[Phase, PhaseResult] = Field(description="every phase that finished in the run")
    failures: dict[Phase, PhaseFailure] = Field(description="the phase that failed, if one did")
    transitions: list[Transition]
    commands: list[CommandRow]


class LogRowOut(BaseModel):
    id: int
    ts: float = Field(description="Unix time [s]")
    kind: Literal["command", "state", "result", "event"]
    run_id: int | None
    name: str
    payload: dict[str, JsonValue] = Field(description="the row's content as logged (JSON)")


class LogVerifyOut(BaseModel):
    ok: bool = Field(description="the hash chain and SQLite's integrity check hold")
    rows: int
    first_bad_id: int | None
    reason: str | None = Field(description="why the log fails its check (null when ok)")
    keyed_from: int = Field(description="the first row under the keyed (HMAC) chain; earlier rows are SHA-256")


class LogHeadOut(BaseModel):
    """The log's signed head (record it elsewhere; ``/api/log/verify`` checks it later)."""

    rows: int
    head_hash: str
    time: float = Field(description="when it was signed [s since the epoch]")
    signature: str = Field(description="HMAC-SHA256 under the log's key")


class Percentiles(BaseModel):
    p50: float | None
    p99: float | None
    n: int


class PhaseTime(BaseModel):
    n: int = Field(description="logged results with a wall time")
    mean: float = Field(description="mean wall time [s]")
    median: float = Field(description="median wall time [s]")


class Table4Out(BaseModel):
    """The paper's Table 4 over the run history: mean error rates [%] (null: no run has
    one yet) and [successes, tries]."""

    perception_translation_pct: float | None
    perception_orientation_pct: float | None
    navigation_translation_pct: float | None
    navigation_orientation_pct: float | None
    trajectory_success: Annotated[tuple[int, int], n_array(2, "integer")] = Field(
        description="[collision-free INSERTs, INSERTs]")
    task_success: Annotated[tuple[int, int], n_array(2, "integer")] = Field(description="[runs DONE, runs ended]")
    operator_stopped: int = Field(0, description="runs stopped by the operator (a refusal at a hold, an abort): "
                                                 "left out of task_success")


class MetricsOut(BaseModel):
    uptime_s: float = Field(description="wall time since start [s]")
    sim_time_s: float
    sim_ticks: int
    runs: int
    run_outcomes: dict[str, int] = Field(description="runs by last state")
    log_rows: dict[str, int] = Field(description="log rows by kind")
    executions: int = Field(description="idempotent commands executed (replays not counted)")
    estop_latency_ms: Percentiles
    estop_steps_after_max: int | None
    rest_latency_ms: Percentiles
    phase_wall_s: dict[Phase, PhaseTime]
    table4: Table4Out


class ComponentOut(BaseModel):
    available: bool
    reason: str | None = Field(description="why it is missing, or what is loaded")
    versions: dict[str, str] | None = Field(default=None, description="under 'stack': python, manway, mujoco, numpy, "
                                                                      "torch, open3d, ompl, ... as installed")


class ViewerOut(BaseModel):
    enabled: bool = Field(description="the live 3D view (viser) is served")
    path: str | None = Field(description="where, on this origin (the console relays it; its own port is loopback only)")
    clients: int = Field(description="browsers connected to it")


ErrorKind = Literal["invalid_input", "limit", "verification", "planning", "state", "not_found", "unknown_name",
                    "unavailable", "validation", "unauthorized", "too_large", "not_allowed", "http", "internal",
                    "bad_host", "bad_request", "timeout", "rate_limited"]


class FieldError(BaseModel):
    loc: list[str | int] = Field(description="where: body, query, header or path, then the field")
    msg: str
    type: str = Field(description="pydantic's error type, e.g. missing, finite_number, extra_forbidden")


class ErrorOut(BaseModel):
    """Every error the API answers, whatever its status (see the README's error table)."""

    status: int = Field(description="the HTTP status, repeated")
    error: ErrorKind = Field(description="what kind of error, for programs")
    detail: str = Field(description="what went wrong and what was expected, for people")
    errors: list[FieldError] = Field(default_factory=list, description="validation errors: each field's problem")
    task_state: TaskState | None = Field(None, description="(409) the task's state when it was refused")
    in_command: Station | None = Field(None, description="(409) the station holding command then (null: nobody)")


class ReplayIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    sample: int = Field(ge=0, le=10_000_000, description="the trajectory sample to show (GET /api/runs/{id}/timeline)")


class ReplayOut(BaseModel):
    """What the 3D view replays now (``run_id`` null: only the live robot)."""

    run_id: int | None
    sample: int | None
    t_s: float | None = Field(description="the sample's replay time [s]")
    phase: str | None
    tcp_w_m: Vector3 | None = Field(description="the replayed TCP, in W [m]")
