"""Request and response models of the REST API (pydantic; they make the OpenAPI schema)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

Finite = Annotated[float, Field(allow_inf_nan=False)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


# --- requests -----------------------------------------------------------------------------
class SceneReset(Strict):
    seed: int | None = Field(None, ge=0, le=2**31 - 1, description="scenario seed; null: the nominal layout")


class Gripper(Strict):
    on: bool = Field(description="true: vacuum on (seals on the dam's face); false: release")


class JointMove(Strict):
    q: list[Finite] = Field(min_length=6, max_length=6, description="joint goal [rad], joint_1..joint_6")
    speed: Finite = Field(0.5, gt=0, le=1, description="peak joint speed as a fraction of the velocity limits")


class BaseMove(Strict):
    v: Finite = Field(description="forward speed [m/s]")
    omega: Finite = Field(description="yaw rate [rad/s]")
    duration_s: Finite = Field(gt=0, le=20, description="how long the twist is held [s]")


class PolicyExecute(Strict):
    target_c: list[Finite] | None = Field(None, min_length=3, max_length=3,
                                          description="TCP target [m] in C; null: the attach target")
    speed: Finite = Field(0.5, gt=0, le=1, description="fraction of the velocity limits")


class TaskHolds(Strict):
    after_perceive: bool = Field(False, description="in a run, wait for approval after PERCEIVE")
    before_insert: bool = Field(False, description="in a run, wait for approval before INSERT")


# --- responses ----------------------------------------------------------------------------
class Health(BaseModel):
    status: Literal["ok"]
    sim_running: bool
    task_state: str


class TaskSummary(BaseModel):
    state: str
    busy: bool
    next_phase: str | None
    fault_reason: str | None
    run_id: int | None


class Hold(BaseModel):
    point: str
    summary: str


class TaskOut(TaskSummary):
    phase_started: float | None
    results: dict[str, dict[str, Any]]
    hold: Hold | None = Field(None, description="where the run waits for the operator's approval")
    holds: dict[str, bool] = Field(default_factory=dict, description="after_perceive, before_insert")


class StateOut(BaseModel):
    model_config = ConfigDict(extra="allow")
    time_s: float
    q: list[float]
    qdot: list[float]
    q_ref: list[float]
    base_pose: list[float]
    base_twist: list[float]
    odometry: list[float]
    tcp_pos: list[float]
    tcp_quat: list[float]
    vacuum_on: bool
    sealed: bool
    vacuum_kpa: float
    dam_state: str
    dam_pos: list[float]
    dam_quat: list[float]
    arm_moving: bool
    stopped: bool
    scenario_seed: int | None
    task: TaskSummary


class SceneOut(BaseModel):
    scenario: dict[str, Any]


class GripperOut(BaseModel):
    vacuum_on: bool
    sealed: bool
    dam_state: str


class VerificationOut(BaseModel):
    samples: int
    collision_free: bool
    first_collision: int | None
    contacts: list[tuple[str, str, float]]


class JointMoveOut(BaseModel):
    duration_s: float
    q_start: list[float]
    q_goal: list[float]
    verification: VerificationOut


class BaseMoveOut(BaseModel):
    duration_s: float
    pose_start: list[float]
    pose_end_predicted: list[float]
    verification: VerificationOut


class PolicyOut(BaseModel):
    policy: str
    target_c: list[float]
    planning_s: float
    policy_distance_m: float
    passed_waypoint: bool
    method_used: str = Field(description="what carried the dam: 'policy' (the policy alone), or the verified "
                                         "fallback 'final_approach' or 'rrtconnect'")
    final_approach: bool
    fallback_tries: list[dict] = Field(default_factory=list,
                                       description="the methods tried before, and why they failed")
    duration_s: float
    verification: dict[str, float]
    planned_tcp_error_m: float
    trajectory_q: list[list[float]]


class EStopOut(BaseModel):
    state: str
    latency_ms: float = Field(description="command received to zero-velocity command [ms]")
    steps_after: int = Field(description="physics steps (2 ms) the twin ran between receipt and the command")


class RunSummary(BaseModel):
    run_id: int
    started: float
    ended: float
    rows: int
    last_state: str | None
    reason: str | None


class RunOut(BaseModel):
    run_id: int
    results: dict[str, dict[str, Any]]
    transitions: list[dict[str, Any]]
    commands: list[dict[str, Any]]


class LogRowOut(BaseModel):
    id: int
    ts: float
    kind: str
    run_id: int | None
    name: str
    payload: dict[str, Any]


class LogVerifyOut(BaseModel):
    ok: bool
    rows: int
    first_bad_id: int | None


class Percentiles(BaseModel):
    p50: float | None
    p99: float | None
    n: int


class Table4Out(BaseModel):
    """The paper's Table 4 over the run history: mean error rates [%] (null: no run has
    one yet) and [successes, tries]."""

    perception_translation_pct: float | None
    perception_orientation_pct: float | None
    navigation_translation_pct: float | None
    navigation_orientation_pct: float | None
    trajectory_success: list[int]
    task_success: list[int]


class MetricsOut(BaseModel):
    uptime_s: float
    sim_time_s: float
    sim_ticks: int
    runs: int
    run_outcomes: dict[str, int]
    log_rows: dict[str, int]
    executions: int
    estop_latency_ms: Percentiles
    estop_steps_after_max: int | None
    rest_latency_ms: Percentiles
    phase_wall_s: dict[str, dict[str, float]]
    table4: Table4Out


class ComponentOut(BaseModel):
    available: bool
    reason: str | None


class ErrorOut(BaseModel):
    detail: str
