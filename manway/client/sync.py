"""The blocking client: one method per route of the console's REST API, typed answers.

    from manway.client import Client

    with Client("http://127.0.0.1:8000", token="...") as api:
        api.reset_scene(seed=3)
        status = api.task_run(wait=True)

Motion commands that need an Idempotency-Key get a fresh one unless you pass
``idempotency_key``: pass the same key again to retry a command safely (it runs once).
"""

from __future__ import annotations

from typing import Any

import httpx

from manway.client import models as m
from manway.client._core import DEFAULT_TIMEOUT, DEFAULT_URL, Call, call, headers, read


class Client:
    """The console at ``url``; ``token`` is the bearer token commands need (reads from
    loopback need none); ``station``: this script's name as a station (``X-Manway-Station``;
    default: the script at its address), which must hold command to command.
    ``http``: an httpx.Client of your own (its base URL is used)."""

    def __init__(self, url: str = DEFAULT_URL, token: str | None = None, *,
                 timeout: httpx.Timeout | float = DEFAULT_TIMEOUT, http: httpx.Client | None = None,
                 station: str | None = None):
        self._own = http is None
        self.http = http or httpx.Client(base_url=url, timeout=timeout)
        self.http.headers.update(headers(token, station))

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._own:
            self.http.close()

    def send(self, c: Call) -> Any:
        return read(c.route, self.http.request(**c.request()))

    # --- the console ----------------------------------------------------------------------------
    def health(self) -> m.Health:
        return self.send(call("health"))

    def auth(self) -> m.AuthOut:
        """200 when the token is the console's; :class:`~manway.client.errors.Unauthorized` otherwise."""
        return self.send(call("auth"))

    def components(self) -> dict[str, m.ComponentOut]:
        return self.send(call("components"))

    def metrics(self) -> m.MetricsOut:
        return self.send(call("metrics"))

    # --- who commands, the alarms -------------------------------------------------------------------
    def command(self) -> m.CommandStatus:
        """Who holds command, who asks for it, who latched the stop in force."""
        return self.send(call("command"))

    def claim_command(self) -> m.CommandStatus:
        """Take command for this client's station (:class:`~manway.client.errors.StateConflict` naming the
        holder when another station holds it)."""
        return self.send(call("claim_command"))

    def request_command(self) -> m.CommandStatus:
        return self.send(call("request_command"))

    def grant_command(self) -> m.CommandStatus:
        return self.send(call("grant_command"))

    def release_command(self) -> m.CommandStatus:
        return self.send(call("release_command"))

    def take_command(self, reason: str) -> m.CommandStatus:
        """Take command without a grant (logged as a take-over, with ``reason``)."""
        return self.send(call("take_command", m.TakeCommand(reason=reason)))

    def alarms(self, past: bool = False) -> list[m.AlarmOut]:
        return self.send(call("alarms", past=past))

    def ack_alarm(self, alarm_id: int) -> m.AlarmOut:
        return self.send(call("ack_alarm", path={"alarm_id": alarm_id}))

    # --- the robot --------------------------------------------------------------------------------
    def state(self) -> m.RobotState:
        return self.send(call("state"))

    def keyframes(self) -> dict[str, list[float]]:
        return self.send(call("keyframes"))

    def gripper(self, on: bool, *, idempotency_key: str | None = None) -> m.GripperOut:
        return self.send(call("gripper", m.Gripper(on=on), key=idempotency_key))

    def move_arm(self, q: list[float], speed: float = 0.5, *, idempotency_key: str | None = None
                 ) -> m.JointMoveResult:
        return self.send(call("move_arm", m.JointMove(q=q, speed=speed), key=idempotency_key))

    def move_base(self, v: float, omega: float, duration_s: float, *, idempotency_key: str | None = None
                  ) -> m.BaseMoveResult:
        return self.send(call("move_base", m.BaseMove(v=v, omega=omega, duration_s=duration_s), key=idempotency_key))

    def policy_execute(self, target_c: list[float] | None = None, speed: float = 0.5, *,
                       idempotency_key: str | None = None) -> m.PassageResult:
        return self.send(call("policy_execute", m.PolicyExecute(target_c=target_c, speed=speed), key=idempotency_key))

    # --- safety and the scene -----------------------------------------------------------------------
    def estop(self) -> m.EStopOut:
        return self.send(call("estop"))

    def reset(self) -> m.TaskStatus:
        return self.send(call("reset"))

    def reset_scene(self, seed: int | None = None) -> m.SceneOut:
        return self.send(call("reset_scene", m.SceneReset(seed=seed)))

    # --- the task -------------------------------------------------------------------------------------
    def task(self) -> m.TaskStatus:
        return self.send(call("task"))

    def task_step(self, wait: bool = False, *, idempotency_key: str | None = None) -> m.TaskStatus:
        return self.send(call("task_step", key=idempotency_key, wait=wait))

    def task_run(self, wait: bool = False, *, idempotency_key: str | None = None) -> m.TaskStatus:
        return self.send(call("task_run", key=idempotency_key, wait=wait))

    def task_phase(self, name: m.Phase | str, wait: bool = False, *, idempotency_key: str | None = None
                   ) -> m.TaskStatus:
        return self.send(call("task_phase", key=idempotency_key, path={"name": m.Phase(name).value}, wait=wait))

    def task_holds(self, after_perceive: bool | None = None, before_insert: bool | None = None) -> m.TaskStatus:
        return self.send(call("task_holds", m.TaskHolds(after_perceive=after_perceive, before_insert=before_insert)))

    def task_approve(self, reason: str = "", wait: bool = False) -> m.TaskStatus:
        return self.send(call("task_approve", m.Decision(reason=reason), wait=wait))

    def task_refuse(self, reason: str = "") -> m.TaskStatus:
        return self.send(call("task_refuse", m.Decision(reason=reason)))

    def task_recover(self, action: str) -> m.TaskStatus:
        return self.send(call("task_recover", m.Recover(action=action)))

    def task_abort(self) -> m.TaskStatus:
        return self.send(call("task_abort"))

    def task_hand_over(self) -> m.TaskStatus:
        return self.send(call("task_hand_over"))

    def events(self, after: int = 0, timeout_s: float = 0.0) -> m.Events:
        """Events after ``after``, waiting up to ``timeout_s`` for one (pass ``last_seq`` on)."""
        return self.send(call("events", after=after, timeout_s=timeout_s))

    # --- services ---------------------------------------------------------------------------------------
    def perception_estimate(self, method: str | None = None, frames: int = 1) -> m.PerceptionEstimate:
        return self.send(call("perception_estimate", m.PerceptionEstimateRequest(method=method, frames=frames)))

    def irm_compute(self, target_c: m.Pose | None = None, grid: m.IrmGrid | None = None,
                    margin_m: float | None = None) -> m.IrmOut:
        body = m.IrmComputeRequest(target_c=target_c, grid=grid or m.IrmGrid(), margin_m=margin_m)
        return self.send(call("irm_compute", body))

    def irm_map(self) -> m.IrmMap:
        return self.send(call("irm_map"))

    def irm_map_png(self) -> bytes:
        return self.send(call("irm_map_png"))

    def navigate_to(self, goal: m.PlanarPose, *, idempotency_key: str | None = None) -> m.DriveResult:
        return self.send(call("navigate_to", m.NavigationGoto(goal=goal), key=idempotency_key))

    # --- the record -----------------------------------------------------------------------------------
    def runs(self, outcome: str | None = None, since: float | None = None, until: float | None = None,
             site: str | None = None, station: str | None = None) -> list[m.RunSummary]:
        """The runs matching every filter given (outcome: DONE, FAULT, ESTOP, INTERRUPTED or
        OPEN; since/until: started within, Unix time [s]; the site's name; the starting station)."""
        return self.send(call("runs", outcome=outcome, since=since, until=until, site=site, station=station))

    def run(self, run_id: int) -> m.RunOut:
        return self.send(call("run", path={"run_id": run_id}))

    def run_trajectory(self, run_id: int) -> m.RunTrajectory:
        return self.send(call("run_trajectory", path={"run_id": run_id}))

    def run_timeline(self, run_id: int) -> m.RunTimeline:
        return self.send(call("run_timeline", path={"run_id": run_id}))

    def run_report(self, run_id: int) -> m.RunReport:
        return self.send(call("run_report", path={"run_id": run_id}))

    def run_report_html(self, run_id: int) -> bytes:
        """The run's printable report page (HTML, UTF-8)."""
        return self.send(call("run_report_html", path={"run_id": run_id}))

    def run_report_pdf(self, run_id: int) -> bytes:
        """The run's report as an A4 PDF."""
        return self.send(call("run_report_pdf", path={"run_id": run_id}))

    def log(self, after: int = 0, limit: int = 100, kind: str | None = None) -> list[m.LogRowOut]:
        return self.send(call("log", after=after, limit=limit, kind=kind))

    def job_procedure(self, kind: str = "install", manways: list[str] | None = None) -> m.Procedure:
        """The steps a ``kind`` job (install, remove, full) on ``manways`` would run at the served site."""
        return self.send(call("job_procedure", kind=kind, manway=manways))

    def job(self) -> m.JobStatus:
        """The job's progress: each step's state, times and reason, where it stopped, how it resumes."""
        return self.send(call("job"))

    def job_start(self, kind: str = "install", manways: list[str] | None = None, *,
                  idempotency_key: str | None = None) -> m.JobStatus:
        """Start a ``kind`` job (install) on ``manways`` (None: the site's job man-way), from IDLE."""
        return self.send(call("job_start", m.JobStart(kind=kind, manways=manways), key=idempotency_key))

    def job_resume(self, *, idempotency_key: str | None = None) -> m.JobStatus:
        """Go on from the step where the job stopped (the task's resume, or the segment again from IDLE)."""
        return self.send(call("job_resume", key=idempotency_key))

    def job_cancel(self) -> m.JobStatus:
        """End the job where it stands (nothing moves)."""
        return self.send(call("job_cancel"))

    def log_head(self) -> m.LogHeadOut:
        return self.send(call("log_head"))

    def verify_log(self) -> m.LogVerifyOut:
        return self.send(call("verify_log"))

    def verify_log_head(self, head: m.LogHeadOut) -> m.LogVerifyOut:
        return self.send(call("verify_log_head", **head.model_dump()))

    # --- the view -------------------------------------------------------------------------------------
    def layers(self) -> list[m.Layer]:
        return self.send(call("layers"))

    def depth_cloud(self, stride: int = 8) -> m.PointCloud:
        return self.send(call("depth_cloud", stride=stride))

    def paths(self) -> m.Paths:
        return self.send(call("paths"))

    def viewer(self) -> m.ViewerOut:
        return self.send(call("viewer"))

    def replay(self, run_id: int, sample: int) -> m.ReplayOut:
        """Show run ``run_id``'s robot at trajectory ``sample`` in the 3D view (labelled REPLAY)."""
        return self.send(call("replay", m.ReplayIn(sample=sample), path={"run_id": run_id}))

    def replay_end(self) -> m.ReplayOut:
        return self.send(call("replay_end"))

    def camera_color(self) -> bytes:
        return self.send(call("camera_color"))

    def camera_depth(self) -> bytes:
        return self.send(call("camera_depth"))

    def camera_perceived(self) -> bytes:
        return self.send(call("camera_perceived"))

    def camera_overview(self) -> bytes:
        return self.send(call("camera_overview"))
