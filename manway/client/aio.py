"""The asyncio client: the same methods as :class:`manway.client.Client`, awaited.

    from manway.client import AsyncClient

    async with AsyncClient("http://127.0.0.1:8000", token="...") as api:
        events = await api.events(after=0, timeout_s=10)

Motion commands that need an Idempotency-Key get a fresh one unless you pass
``idempotency_key``: pass the same key again to retry a command safely (it runs once).
"""

from __future__ import annotations

from typing import Any

import httpx

from manway.client import models as m
from manway.client._core import DEFAULT_TIMEOUT, DEFAULT_URL, Call, call, headers, read


class AsyncClient:
    """The console at ``url``; ``token`` is the bearer token commands need (reads from
    loopback need none); ``station``: this script's name as a station (``X-Manway-Station``;
    default: the script at its address), which must hold command to command.
    ``http``: an httpx.AsyncClient of your own (its base URL is used)."""

    def __init__(self, url: str = DEFAULT_URL, token: str | None = None, *,
                 timeout: httpx.Timeout | float = DEFAULT_TIMEOUT, http: httpx.AsyncClient | None = None,
                 station: str | None = None):
        self._own = http is None
        self.http = http or httpx.AsyncClient(base_url=url, timeout=timeout)
        self.http.headers.update(headers(token, station))

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def close(self) -> None:
        if self._own:
            await self.http.aclose()

    async def send(self, c: Call) -> Any:
        return read(c.route, await self.http.request(**c.request()))

    # --- the console ----------------------------------------------------------------------------
    async def health(self) -> m.Health:
        return await self.send(call("health"))

    async def auth(self) -> m.AuthOut:
        """200 when the token is the console's; :class:`~manway.client.errors.Unauthorized` otherwise."""
        return await self.send(call("auth"))

    async def components(self) -> dict[str, m.ComponentOut]:
        return await self.send(call("components"))

    async def metrics(self) -> m.MetricsOut:
        return await self.send(call("metrics"))

    # --- who commands, the alarms -------------------------------------------------------------------
    async def command(self) -> m.CommandStatus:
        """Who holds command, who asks for it, who latched the stop in force."""
        return await self.send(call("command"))

    async def claim_command(self) -> m.CommandStatus:
        """Take command for this client's station (:class:`~manway.client.errors.StateConflict` naming the
        holder when another station holds it)."""
        return await self.send(call("claim_command"))

    async def request_command(self) -> m.CommandStatus:
        return await self.send(call("request_command"))

    async def grant_command(self) -> m.CommandStatus:
        return await self.send(call("grant_command"))

    async def release_command(self) -> m.CommandStatus:
        return await self.send(call("release_command"))

    async def take_command(self, reason: str) -> m.CommandStatus:
        """Take command without a grant (logged as a take-over, with ``reason``)."""
        return await self.send(call("take_command", m.TakeCommand(reason=reason)))

    async def alarms(self, past: bool = False) -> list[m.AlarmOut]:
        return await self.send(call("alarms", past=past))

    async def ack_alarm(self, alarm_id: int) -> m.AlarmOut:
        return await self.send(call("ack_alarm", path={"alarm_id": alarm_id}))

    # --- the robot --------------------------------------------------------------------------------
    async def state(self) -> m.RobotState:
        return await self.send(call("state"))

    async def keyframes(self) -> dict[str, list[float]]:
        return await self.send(call("keyframes"))

    async def gripper(self, on: bool, *, idempotency_key: str | None = None) -> m.GripperOut:
        return await self.send(call("gripper", m.Gripper(on=on), key=idempotency_key))

    async def move_arm(self, q: list[float], speed: float = 0.5, *, idempotency_key: str | None = None
                 ) -> m.JointMoveResult:
        return await self.send(call("move_arm", m.JointMove(q=q, speed=speed), key=idempotency_key))

    async def move_base(self, v: float, omega: float, duration_s: float, *, idempotency_key: str | None = None
                  ) -> m.BaseMoveResult:
        body = m.BaseMove(v=v, omega=omega, duration_s=duration_s)
        return await self.send(call("move_base", body, key=idempotency_key))

    async def policy_execute(self, target_c: list[float] | None = None, speed: float = 0.5, *,
                       idempotency_key: str | None = None) -> m.PassageResult:
        body = m.PolicyExecute(target_c=target_c, speed=speed)
        return await self.send(call("policy_execute", body, key=idempotency_key))

    # --- safety and the scene -----------------------------------------------------------------------
    async def estop(self) -> m.EStopOut:
        return await self.send(call("estop"))

    async def reset(self) -> m.TaskStatus:
        return await self.send(call("reset"))

    async def reset_scene(self, seed: int | None = None) -> m.SceneOut:
        return await self.send(call("reset_scene", m.SceneReset(seed=seed)))

    # --- the task -------------------------------------------------------------------------------------
    async def task(self) -> m.TaskStatus:
        return await self.send(call("task"))

    async def task_step(self, wait: bool = False, *, idempotency_key: str | None = None) -> m.TaskStatus:
        return await self.send(call("task_step", key=idempotency_key, wait=wait))

    async def task_run(self, wait: bool = False, *, idempotency_key: str | None = None) -> m.TaskStatus:
        return await self.send(call("task_run", key=idempotency_key, wait=wait))

    async def task_phase(self, name: m.Phase | str, wait: bool = False, *, idempotency_key: str | None = None
                   ) -> m.TaskStatus:
        return await self.send(call("task_phase", key=idempotency_key, path={"name": m.Phase(name).value}, wait=wait))

    async def task_holds(self, after_perceive: bool | None = None, before_insert: bool | None = None) -> m.TaskStatus:
        body = m.TaskHolds(after_perceive=after_perceive, before_insert=before_insert)
        return await self.send(call("task_holds", body))

    async def task_approve(self, reason: str = "", wait: bool = False) -> m.TaskStatus:
        return await self.send(call("task_approve", m.Decision(reason=reason), wait=wait))

    async def task_refuse(self, reason: str = "") -> m.TaskStatus:
        return await self.send(call("task_refuse", m.Decision(reason=reason)))

    async def task_recover(self, action: str) -> m.TaskStatus:
        return await self.send(call("task_recover", m.Recover(action=action)))

    async def task_abort(self) -> m.TaskStatus:
        return await self.send(call("task_abort"))

    async def task_hand_over(self) -> m.TaskStatus:
        return await self.send(call("task_hand_over"))

    async def events(self, after: int = 0, timeout_s: float = 0.0) -> m.Events:
        """Events after ``after``, waiting up to ``timeout_s`` for one (pass ``last_seq`` on)."""
        return await self.send(call("events", after=after, timeout_s=timeout_s))

    # --- services ---------------------------------------------------------------------------------------
    async def perception_estimate(self, method: str | None = None, frames: int = 1) -> m.PerceptionEstimate:
        return await self.send(call("perception_estimate", m.PerceptionEstimateRequest(method=method, frames=frames)))

    async def irm_compute(self, target_c: m.Pose | None = None, grid: m.IrmGrid | None = None,
                    margin_m: float | None = None) -> m.IrmOut:
        body = m.IrmComputeRequest(target_c=target_c, grid=grid or m.IrmGrid(), margin_m=margin_m)
        return await self.send(call("irm_compute", body))

    async def irm_map(self) -> m.IrmMap:
        return await self.send(call("irm_map"))

    async def irm_map_png(self) -> bytes:
        return await self.send(call("irm_map_png"))

    async def navigate_to(self, goal: m.PlanarPose, *, idempotency_key: str | None = None) -> m.DriveResult:
        return await self.send(call("navigate_to", m.NavigationGoto(goal=goal), key=idempotency_key))

    # --- the record -----------------------------------------------------------------------------------
    async def runs(self, outcome: str | None = None, since: float | None = None, until: float | None = None,
             site: str | None = None, station: str | None = None) -> list[m.RunSummary]:
        """The runs matching every filter given (outcome: DONE, FAULT, ESTOP, INTERRUPTED or
        OPEN; since/until: started within, Unix time [s]; the site's name; the starting station)."""
        return await self.send(call("runs", outcome=outcome, since=since, until=until, site=site, station=station))

    async def run(self, run_id: int) -> m.RunOut:
        return await self.send(call("run", path={"run_id": run_id}))

    async def run_trajectory(self, run_id: int) -> m.RunTrajectory:
        return await self.send(call("run_trajectory", path={"run_id": run_id}))

    async def run_timeline(self, run_id: int) -> m.RunTimeline:
        return await self.send(call("run_timeline", path={"run_id": run_id}))

    async def run_report(self, run_id: int) -> m.RunReport:
        return await self.send(call("run_report", path={"run_id": run_id}))

    async def run_report_html(self, run_id: int) -> bytes:
        """The run's printable report page (HTML, UTF-8)."""
        return await self.send(call("run_report_html", path={"run_id": run_id}))

    async def run_report_pdf(self, run_id: int) -> bytes:
        """The run's report as an A4 PDF."""
        return await self.send(call("run_report_pdf", path={"run_id": run_id}))

    async def log(self, after: int = 0, limit: int = 100, kind: str | None = None) -> list[m.LogRowOut]:
        return await self.send(call("log", after=after, limit=limit, kind=kind))

    async def job_procedure(self, kind: str = "install", manways: list[str] | None = None) -> m.Procedure:
        """The steps a ``kind`` job (install, remove, full) on ``manways`` would run at the served site."""
        return await self.send(call("job_procedure", kind=kind, manway=manways))

    async def job(self) -> m.JobStatus:
        """The job's progress: each step's state, times and reason, where it stopped, how it resumes."""
        return await self.send(call("job"))

    async def job_start(self, kind: str = "install", manways: list[str] | None = None, *,
                  idempotency_key: str | None = None) -> m.JobStatus:
        """Start a ``kind`` job (install) on ``manways`` (None: the site's job man-way), from IDLE."""
        return await self.send(call("job_start", m.JobStart(kind=kind, manways=manways), key=idempotency_key))

    async def job_resume(self, *, idempotency_key: str | None = None) -> m.JobStatus:
        """Go on from the step where the job stopped (the task's resume, or the segment again from IDLE)."""
        return await self.send(call("job_resume", key=idempotency_key))

    async def job_cancel(self) -> m.JobStatus:
        """End the job where it stands (nothing moves)."""
        return await self.send(call("job_cancel"))

    async def log_head(self) -> m.LogHeadOut:
        return await self.send(call("log_head"))

    async def verify_log(self) -> m.LogVerifyOut:
        return await self.send(call("verify_log"))

    async def verify_log_head(self, head: m.LogHeadOut) -> m.LogVerifyOut:
        return await self.send(call("verify_log_head", **head.model_dump()))

    # --- the view -------------------------------------------------------------------------------------
    async def layers(self) -> list[m.Layer]:
        return await self.send(call("layers"))

    async def depth_cloud(self, stride: int = 8) -> m.PointCloud:
        return await self.send(call("depth_cloud", stride=stride))

    async def paths(self) -> m.Paths:
        return await self.send(call("paths"))

    async def viewer(self) -> m.ViewerOut:
        return await self.send(call("viewer"))

    async def replay(self, run_id: int, sample: int) -> m.ReplayOut:
        """Show run ``run_id``'s robot at trajectory ``sample`` in the 3D view (labelled REPLAY)."""
        return await self.send(call("replay", m.ReplayIn(sample=sample), path={"run_id": run_id}))

    async def replay_end(self) -> m.ReplayOut:
        return await self.send(call("replay_end"))

    async def camera_color(self) -> bytes:
        return await self.send(call("camera_color"))

    async def camera_depth(self) -> bytes:
        return await self.send(call("camera_depth"))

    async def camera_perceived(self) -> bytes:
        return await self.send(call("camera_perceived"))

    async def camera_overview(self) -> bytes:
        return await self.send(call("camera_overview"))
