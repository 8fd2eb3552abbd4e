"""Every route the client calls, one record each: what it sends and what it answers.

``tests/client/test_contract.py`` checks this table against the served OpenAPI document
both ways: each route exists with its method, body, query, path parameters and
Idempotency-Key rule, answers the type given here, and no served route is missing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field, TypeAdapter

from manway.client import models as m

KeyRule = Literal["required", "optional", "none"]
Joints = Annotated[list[float], Field(min_length=6, max_length=6)]  # joint_1..joint_6 [rad]


@dataclass(frozen=True)
class Route:
    """One operation: ``method`` and ``path`` (``{name}`` for a path parameter), the body
    model (``body_required``: may it be left out), the query parameters, the
    Idempotency-Key rule and the answer (a type pydantic reads, or ``bytes`` of
    ``media``)."""

    method: Literal["GET", "POST"]
    path: str
    response: Any
    body: type[BaseModel] | None = None
    body_required: bool = True
    query: tuple[str, ...] = ()
    key: KeyRule = "none"
    media: str = "application/json"
    adapter: TypeAdapter | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.media == "application/json":
            object.__setattr__(self, "adapter", TypeAdapter(self.response))


def _get(path: str, response: Any, **kw: Any) -> Route:
    return Route("GET", path, response, **kw)


def _post(path: str, response: Any, **kw: Any) -> Route:
    return Route("POST", path, response, **kw)


ROUTES: dict[str, Route] = {
    # the console
    "health": _get("/api/health", m.Health),
    "auth": _post("/api/auth", m.AuthOut),
    "components": _get("/api/components", dict[str, m.ComponentOut]),
    "metrics": _get("/api/metrics", m.MetricsOut),
    # who commands, the alarms
    "command": _get("/api/command", m.CommandStatus),
    "claim_command": _post("/api/command/claim", m.CommandStatus),
    "request_command": _post("/api/command/request", m.CommandStatus),
    "grant_command": _post("/api/command/grant", m.CommandStatus),
    "release_command": _post("/api/command/release", m.CommandStatus),
    "take_command": _post("/api/command/take", m.CommandStatus, body=m.TakeCommand),
    "alarms": _get("/api/alarms", list[m.AlarmOut], query=("past",)),
    "ack_alarm": _post("/api/alarms/{alarm_id}/ack", m.AlarmOut),
    # the robot
    "state": _get("/api/state", m.RobotState),
    "keyframes": _get("/api/keyframes", dict[str, Joints]),
    "gripper": _post("/api/gripper", m.GripperOut, body=m.Gripper, key="optional"),
    "move_arm": _post("/api/arm/move", m.JointMoveResult, body=m.JointMove, key="required"),
    "move_base": _post("/api/base/move", m.BaseMoveResult, body=m.BaseMove, key="required"),
    "policy_execute": _post("/api/policy/execute", m.PassageResult, body=m.PolicyExecute, key="required"),
    # safety and the scene
    "estop": _post("/api/estop", m.EStopOut),
    "reset": _post("/api/reset", m.TaskStatus),
    "reset_scene": _post("/api/scene/reset", m.SceneOut, body=m.SceneReset),
    # the task
    "task": _get("/api/task", m.TaskStatus),
    "task_step": _post("/api/task/step", m.TaskStatus, query=("wait",), key="required"),
    "task_run": _post("/api/task/run", m.TaskStatus, query=("wait",), key="optional"),
    "task_phase": _post("/api/task/phases/{name}", m.TaskStatus, query=("wait",), key="optional"),
    "task_holds": _post("/api/task/holds", m.TaskStatus, body=m.TaskHolds),
    "task_approve": _post("/api/task/approve", m.TaskStatus, body=m.Decision, body_required=False, query=("wait",)),
    "task_refuse": _post("/api/task/refuse", m.TaskStatus, body=m.Decision, body_required=False),
    "task_recover": _post("/api/task/recover", m.TaskStatus, body=m.Recover),
    "task_abort": _post("/api/task/abort", m.TaskStatus),
    "task_hand_over": _post("/api/task/segment/hand-over", m.TaskStatus),
    "events": _get("/api/events", m.Events, query=("after", "timeout_s")),
    # services
    "perception_estimate": _post("/api/perception/estimate", m.PerceptionEstimate, body=m.PerceptionEstimateRequest),
    "irm_compute": _post("/api/irm/compute", m.IrmOut, body=m.IrmComputeRequest),
    "irm_map": _get("/api/irm/map", m.IrmMap),
    "irm_map_png": _get("/api/irm/map.png", bytes, media="image/png"),
    "navigate_to": _post("/api/navigation/goto", m.DriveResult, body=m.NavigationGoto, key="required"),
    # the record
    "runs": _get("/api/runs", list[m.RunSummary], query=("outcome", "since", "until", "site", "station")),
    "run": _get("/api/runs/{run_id}", m.RunOut),
    "run_trajectory": _get("/api/runs/{run_id}/trajectory", m.RunTrajectory),
    "run_timeline": _get("/api/runs/{run_id}/timeline", m.RunTimeline),
    "run_report": _get("/api/runs/{run_id}/report.json", m.RunReport),
    "run_report_html": _get("/api/runs/{run_id}/report", bytes, media="text/html"),
    "run_report_pdf": _get("/api/runs/{run_id}/report.pdf", bytes, media="application/pdf"),
    "log": _get("/api/log", list[m.LogRowOut], query=("after", "limit", "kind")),
    "job_procedure": _get("/api/job/procedure", m.Procedure, query=("kind", "manway")),
    "job": _get("/api/job", m.JobStatus),
    "job_start": _post("/api/job/start", m.JobStatus, body=m.JobStart, key="optional"),
    "job_resume": _post("/api/job/resume", m.JobStatus, key="optional"),
    "job_cancel": _post("/api/job/cancel", m.JobStatus),
    "log_head": _get("/api/log/head", m.LogHeadOut),
    "verify_log": _get("/api/log/verify", m.LogVerifyOut),
    "verify_log_head": _get("/api/log/verify/head", m.LogVerifyOut, query=("rows", "head_hash", "time", "signature")),
    # the view
    "layers": _get("/api/layers", list[m.Layer]),
    "depth_cloud": _get("/api/layers/depth-cloud", m.PointCloud, query=("stride",)),
    "paths": _get("/api/layers/paths", m.Paths),
    "viewer": _get("/api/viewer", m.ViewerOut),
    "replay": _post("/api/runs/{run_id}/replay", m.ReplayOut, body=m.ReplayIn),
    "replay_end": _post("/api/replay/end", m.ReplayOut),
    "camera_color": _get("/api/camera/color.jpg", bytes, media="image/jpeg"),
    "camera_depth": _get("/api/camera/depth.png", bytes, media="image/png"),
    "camera_perceived": _get("/api/camera/perceived.jpg", bytes, media="image/jpeg"),
    "camera_overview": _get("/api/camera/overview.jpg", bytes, media="image/jpeg"),
}
