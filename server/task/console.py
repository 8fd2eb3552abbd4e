"""The console service: one object the routes call, one method per command or query.

It owns the simulation loop, verified motion, the task state machine and the run log (the
app adds the idempotency store of the REST commands, :mod:`server.api.idempotency`). Every
command is logged (``command`` rows) before it is acknowledged; state changes and results
are logged by the machine.
"""

from __future__ import annotations

import asyncio
import statistics
import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack

import numpy as np
from pydantic import ValidationError

from manway.server import actor, memory
from manway.server.runlog import TERMINAL, RunLog
from manway.server.settings import Settings
from manway.server.task import table4
from manway.server.task.alarms import AlarmList
from manway.server.task.clearance import ClearanceWatch
from manway.server.task.command_seat import CommandSeat
from manway.server.task.components import Components
from manway.server.task.machine import TaskMachine
from manway.server.task.models import (
    PHASES,
    RESULT_TYPES,
    DecisionEvent,
    DriveResult,
    Events,
    Frame,
    HoldEvent,
    IrmGrid,
    IrmMap,
    IrmOut,
    Layer,
    NamedEvent,
    Paths,
    PerceptionEstimate,
    PlanarPose,
    PointCloud,
    Pose,
    ResultEvent,
    RobotState,
    RunTrajectory,
    Scenario,
    StateEvent,
    TaskStatus,
    TaskSummary,
    TrajectorySample,
    Twist,
    world,
)
from manway.server.task.motion import Motion
from manway.server.task.phases import HANDLERS
from manway.server.task.recorder import TrajectoryRecorder, from_payload, to_payload
from manway.server.task.replay import Moment, RunTimeline, moment, timeline
from manway.server.task.run_report import RunReport, build_report
from manway.server.task.sim import SimLoop
from manway.server.task.watchdogs import DropWatch, ManwayGuard
from manway.twin import constants as c
from manway.twin.errors import NotFoundError, StateError
from manway.twin.twin import Twin

WAIT_S = 600.0  # the longest a ?wait=true request waits [s]
EVENTS_KEPT = 1000  # for GET /api/events


def _phase_times(results) -> dict:
    """Mean and median wall time [s] per phase over the logged results that carry one (the
    console's job view sets each step's time against the median)."""
    out: dict[str, list[float]] = {}
    for r in results:
        if "wall_s" in r.payload:
            out.setdefault(r.name, []).append(r.payload["wall_s"])
    return {k: {"n": len(v), "mean": statistics.fmean(v), "median": statistics.median(v)} for k, v in out.items()}


def event_model(e: dict):
    """A console event (as pushed by the machine and the phases) as its typed model."""
    head = {"seq": e["seq"], "t": e["t"]}
    kind = e.get("type")
    if kind == "state":
        return StateEvent(**head, from_state=e["from"], to_state=e["to"], reason=e.get("reason"), phase=e.get("phase"))
    if kind == "result":
        return ResultEvent(**head, phase=e["phase"], ok=e.get("ok", True))
    if kind == "hold":
        return HoldEvent(**head, point=e["point"], summary=e["summary"])
    if kind == "decision":
        return DecisionEvent(**head, point=e["point"], decision=e.get("decision"), reason=e.get("reason") or "")
    data = {k: (v if isinstance(v, (int, float, str, bool)) or v is None else str(v))
            for k, v in e.items() if k not in ("seq", "t", "type", "name")}
    return NamedEvent(**head, name=str(e.get("name", kind)), data=data)


def _line_actor(source: str) -> dict:
    """Who stopped over the stop line: its record's ``"address:port station=<name>"``."""
    peer, _, rest = source.partition(" station=")
    return {"station": rest or f"page@{peer.rsplit(':', 1)[0]}", "client": "page", "via": "stop_line",
            "peer": peer}


def _pose_w(position_m, quat_wxyz) -> dict:
    """A 6D pose in W as telemetry sends it (the ``Pose`` model's JSON)."""
    return {"frame": "world", "position_m": [float(v) for v in position_m], "quat_wxyz": [float(v) for v in quat_wxyz]}


def _percentiles(values) -> dict:
    v = sorted(values)
    if not v:
        return {"p50": None, "p99": None, "n": 0}
    def pct(p):
        return float(v[min(len(v) - 1, int(round(p / 100 * (len(v) - 1))))])
    return {"p50": pct(50), "p99": pct(99), "n": len(v)}


class Console:
    def __init__(self, settings: Settings, components: Components, handlers=None):
        self.settings = settings
        self.components = components
        from manway.twin.plant import scene_path, site_scene_path

        # the twin is the plant: built from the site file where one is given, as-built where
        # the settings say so (fault campaigns); the console's prior stays the design, the
        # site's (twin.plant_model)
        if settings.site is not None:
            from manway.twin.errors import InvalidInputError
            from manway.twin.site import load_site

            if settings.plant_manway_diameter_m is not None or settings.plant_wall_thickness_m is not None:
                raise InvalidInputError("a site file and the as-built settings (plant_manway_diameter_m, "
                                        "plant_wall_thickness_m) cannot be combined: describe the plant in the site")
            site = load_site(settings.site)
            if settings.site_manway is not None:
                site = site.model_copy(update={"job": site.job.model_copy(
                    update={"manway": site.manway(settings.site_manway).id, "seat": 0})})
            twin = Twin(site_scene_path(site, distractors=settings.scene == "distractors"), site=site)
        else:
            twin = Twin(scene_path(1.0, settings.plant_manway_diameter_m, settings.scene == "distractors",
                                   settings.plant_wall_thickness_m))
        twin.reset(seed=settings.seed)
        self.sim = SimLoop(twin, settings.realtime_factor, lockstep=settings.lockstep)
        self.motion = Motion(self.sim, settings.collision_margin_m)
        self.sim.on_step.append(DropWatch(self.sim))
        self.log = RunLog(settings.db_path, settings.log_key.get_secret_value() if settings.log_key else None,
                          settings.log_key_file)
        self._automation_by: actor.Actor | None = None  # whose command set the running automation going
        self.log.actor = self._row_actor  # every row names who caused it (server/actor.py)
        self.events: deque[dict] = deque(maxlen=EVENTS_KEPT)
        self.recorder = TrajectoryRecorder()  # a run's timed trajectory, phase by phase
        self.sim.on_step.append(self.recorder)
        self.listeners: list = []  # callables(event) told of every event
        self._event_seq = 0
        self._event_lock = threading.Lock()
        self.guard = ManwayGuard(self.sim)  # INSERT has it watch the man-way
        self.sim.on_step.append(self.guard)
        self.machine = TaskMachine(self.sim, self.motion, self.log, handlers or HANDLERS,
                                   on_event=self.push_event, extras={"components": components}, guard=self.guard)
        from manway.server.task.job import JobRunner
        from manway.twin.site import testbed

        self.job = JobRunner(self.machine, self.log, lambda: self.sim.twin.site or testbed())  # after the machine
        self.motion.plant = self.machine.plant_model  # every verification on this run's plant model
        self.motion.seated = lambda: self.machine.seated  # ... with the segments in place
        self.clearance = ClearanceWatch(self.sim, self.motion, lambda: self.machine.state.value,
                                        self.machine.compartment_w)
        self.estop_latency_ms: deque[float] = deque(maxlen=10_000)
        self.estop_steps_after: deque[int] = deque(maxlen=10_000)
        self.rest_latency_ms: deque[float] = deque(maxlen=10_000)
        self.started = time.time()
        self._stop_pool = ThreadPoolExecutor(4, thread_name_prefix="manway-stop")
        self.stop_line = None  # the supervised stop line (server/stopline), when served
        self._line_handled = 0
        self.line_latency_ms: deque[float] = deque(maxlen=10_000)  # line stops: received to applied
        # who commands (server/task/command_seat.py); every log row names who caused it
        self.seat = CommandSeat(lambda name, p: self.log.record("command", name, p, run_id=self.machine.log_run_id))
        self.alarms = AlarmList(self._alarm_conditions,
                                lambda name, p: self.log.record("event", name, p, run_id=self.machine.log_run_id))

    def start(self) -> None:
        self.sim.start()
        self.clearance.start()
        self.alarms.start()

    def _row_actor(self) -> dict:
        """Who caused a log row now: the request's station, else the one whose command the
        automation runs, else the console itself."""
        who = actor.current()
        if who is not None:
            return who.to_dict()
        if self._automation_by is not None:
            return {**self._automation_by.to_dict(), "via": "automation"}
        return actor.CONSOLE.to_dict()

    def _alarm_conditions(self) -> dict[str, dict]:
        """The conditions that need the operator now (the alarm list's input)."""
        m = self.machine
        out: dict[str, dict] = {}
        state = m.state.value
        if state == "ESTOP":
            out["estop"] = {"priority": 1, "text": "E-STOP latched: nothing moves until the station in command "
                                                   "resets it", "data": {"reason": m.fault_reason,
                                                                         "stopped_by": self.seat.stop_by}}
        if state == "FAULT":
            out["fault"] = {"priority": 1, "text": f"FAULT: {m.fault_reason}",
                            "data": {"phase": m.phase, "reason": m.fault_reason}}
        c = self.clearance.reading() or {}
        now = c.get("now")
        if now and state in ("INSERT", "RETRACT", "RECOVERY", "ATTACH"):
            gap = now["m"]
            if gap < c["verify_margin_m"]:
                out["clearance"] = {"priority": 1, "text": f"man-way clearance {gap * 1000:.0f} mm: under the "
                                    f"{c['verify_margin_m'] * 1000:.0f} mm verification margin",
                                    "data": {"clearance_m": gap, "limit_m": c["verify_margin_m"]}}
        with self.sim.access() as twin:
            dam = twin.dam_state()
        if dam == "loose":
            out["dam_loose"] = {"priority": 1, "text": "the dam is loose (dropped)", "data": {"dam": dam}}
        for a in self.log_alarms():
            out[f"{a['source']}_{a['kind']}"] = {"priority": 2 if a["source"] == "run_log" else 1,
                                                 "text": a["reason"], "data": a}
        return out

    def attach_stop_line(self, line) -> None:
        """Serve the stop line ``line`` (a started :class:`server.stopline.supervisor.StopLine`):
        the twin reads its latch before every physics step; its stops become ESTOP here."""
        self.stop_line = line
        self.sim.attach_stop_line(line.latch)
        self._line_handled = line.latch.seq()

    def on_line_stop(self) -> None:
        """A stop latched on the line (the supervisor's thread): applied to the twin at once
        if it is free (else its stepping thread has, or will before its next step), then
        ESTOP, then the log row, queued: the line has answered long before."""
        rec = self.stop_line.latch.last() if self.stop_line is not None else None
        if rec is None or rec.seq <= self._line_handled:
            return
        self._line_handled = rec.seq
        self.sim.apply_line_stop_now()
        self.machine.stop_now(rec.t_received)
        who = _line_actor(rec.source)
        self.seat.stopped(who)
        token = actor.use(actor.Actor(who["station"], who["client"]))
        try:
            self._line_stop_rows(rec)
        finally:
            actor.restore(token)

    def _line_stop_rows(self, rec) -> None:
        stop = self.machine.record_stop()
        line = self.sim.last_line_stop if (self.sim.last_line_stop or {}).get("seq") == rec.seq else {}
        if line:
            self.line_latency_ms.append(line["latency_ms"])
        self.log.record("command", "estop", {
            "via": "stop_line", "from": rec.source, "token_ok": rec.token_ok, "seq": rec.seq,
            "receive_to_latch_ms": rec.receive_to_latch_ms, "latch_to_applied_ms": line.get("latch_to_applied_ms"),
            "latency_ms": line.get("latency_ms", stop["latency_ms"]), "steps_after": 0,
            "applied_by": line.get("applied_by")}, run_id=self.machine.log_run_id)

    def site_info(self) -> dict:
        """The site in force (twin.site.site_record), less the file's path."""
        if not hasattr(self, "_site_info"):
            from manway.twin.site import site_record

            rec = site_record(self.sim.twin.site)
            self._site_info = {k: rec[k] for k in ("name", "manway", "sha256", "built_from")}
            from manway.twin.site import testbed

            self._site_info["manways"] = [m.id for m in (self.sim.twin.site or testbed()).manways]
        return self._site_info

    def procedure(self, kind: str, manways: list[str] | None):
        """The procedure a ``kind`` job on ``manways`` would run at the site in force
        (server.task.procedure.build_procedure; None: the site's job man-way)."""
        from manway.server.task.procedure import build_procedure
        from manway.twin.site import testbed

        return build_procedure(self.sim.twin.site or testbed(), kind, manways)

    def job_status(self):
        """The job's progress (server/task/job.py)."""
        return self.job.status()

    def job_start(self, kind: str, manways: list[str] | None):
        self._command("job_start", {"kind": kind, "manways": manways})
        return self._acked(self.job.start(kind, manways))

    def job_resume(self):
        self._command("job_resume")
        return self._acked(self.job.resume())

    def job_cancel(self):
        self._command("job_cancel")
        return self._acked(self.job.cancel())

    def stop_line_status(self) -> dict | None:
        """The stop line's state (``StopLine.status``), or None when it is not served."""
        return None if self.stop_line is None else self.stop_line.status()

    def close(self) -> None:
        self.job.close()
        self.alarms.stop()
        self.machine._cancel.set()
        with self.sim.access():
            self.sim.halt()
        self.clearance.stop()
        self.sim.stop()
        self.machine.wait(2.0)
        self._stop_pool.shutdown(wait=True)
        self.sim.twin.close()
        self.log.close()

    # --- events (telemetry) -------------------------------------------------------------
    def push_event(self, event: dict) -> None:
        with self._event_lock:
            self._event_seq += 1
            self.events.append({"seq": self._event_seq, "t": time.time(), **event})
        self._record(event)
        for listener in self.listeners:  # e.g. the 3D view; must return at once
            listener(event)

    def events_after(self, after: int) -> Events:
        """The events with a seq above ``after`` (typed), and where the kept ones start."""
        with self._event_lock:
            raw = [e for e in self.events if e["seq"] > after]
            oldest = self.events[0]["seq"] if self.events else None
            last = self._event_seq
        return Events(events=[event_model(e) for e in raw], last_seq=last, oldest_seq=oldest)

    def _record(self, event: dict) -> None:
        """Sample the trajectory while a phase runs; log each phase's samples when it ends
        (its result, or a transition out of it: FAULT, ESTOP)."""
        if event.get("type") == "state" and event.get("to") in PHASES:
            self._flush_trajectory()
            self.recorder.start(event["to"])
        elif event.get("type") == "result" or event.get("type") == "state":
            self._flush_trajectory()

    def _flush_trajectory(self) -> None:
        phase, samples = self.recorder.take()
        if phase is not None and samples:
            self.log.record("event", "trajectory", to_payload(phase, samples, self.recorder.period_s),
                            run_id=self.machine.run_id)

    def _command(self, name: str, payload: dict | None = None) -> None:
        self.log.append("command", name, payload or {}, run_id=self.machine.log_run_id)
        who = actor.current()
        if who is not None:
            self._automation_by = who

    # --- queries ------------------------------------------------------------------------
    def state(self) -> RobotState:
        with self.sim.access() as twin:
            s = twin.state()
            odom, seed = twin.odometry(), twin.scenario.seed
        t = self.machine.snapshot()
        return RobotState(
            time_s=s.time_s, q=s.q.tolist(), qdot=s.qdot.tolist(), q_ref=s.q_ref.tolist(),
            base_pose_w=world(s.base_pose), base_twist=Twist(v_m_s=s.base_twist[0], omega_rad_s=s.base_twist[1]),
            odometry_w=world(odom), tcp_pose_w=Pose(frame=Frame.WORLD, position_m=s.tcp_pos, quat_wxyz=s.tcp_quat),
            vacuum_on=s.vacuum_on, sealed=s.sealed, vacuum_kpa=s.vacuum_kpa, dam_state=s.dam_state,
            dam_pose_w=Pose(frame=Frame.WORLD, position_m=s.dam_pos, quat_wxyz=s.dam_quat),
            arm_moving=s.arm_moving, stopped=s.stopped, scenario_seed=seed,
            task=TaskSummary(**t.model_dump(include=set(TaskSummary.model_fields))))

    def task(self) -> TaskStatus:
        return self.machine.snapshot()

    def keyframes(self) -> dict[str, list[float]]:
        """The MJCF's named arm poses: joint_1..joint_6 [rad]."""
        with self.sim.access() as twin:
            return {k: twin.keyframe_arm_q(k).tolist() for k in c.KEYFRAMES}

    def telemetry_frame(self) -> dict:
        with self.sim.access() as twin:
            s = twin.state()
        m = self.machine
        with self._event_lock:
            events = list(self.events)[-16:]
        return {
            "type": "telemetry", "time_s": s.time_s, "wall_t": time.time(),
            "q": s.q.tolist(), "qdot": s.qdot.tolist(), "base_pose_w": world(s.base_pose).model_dump(mode="json"),
            "base_twist": {"v_m_s": float(s.base_twist[0]), "omega_rad_s": float(s.base_twist[1])},
            "tcp_pose_w": _pose_w(s.tcp_pos, s.tcp_quat),
            "gripper": {"vacuum_on": s.vacuum_on, "sealed": s.sealed, "vacuum_kpa": s.vacuum_kpa},
            "dam": {"state": s.dam_state, "pose_w": _pose_w(s.dam_pos, s.dam_quat)},
            "arm_moving": s.arm_moving, "stopped": s.stopped,
            "task": {"state": m.state.value, "busy": m.busy, "fault_reason": m.fault_reason, "run_id": m.run_id,
                     "phase": m.phase, "phase_started": m.phase_started,
                     "hold": m.hold.point if m.hold else None},
            "clearance": self.clearance.reading(),
            "service_started": self.started,  # changes when the service restarts
            "command": self.seat.status(),  # who commands (every screen shows it)
            "alarms": self.alarms.summary(),  # the page reads the list when its version changes
            "events": events,
        }

    def runs(self, outcome: str | None = None, since: float | None = None, until: float | None = None,
             site: str | None = None, station: str | None = None) -> list[dict]:
        """The runs, those that match every filter given: the outcome (a terminal state, or
        OPEN for a run not ended), started within [``since``, ``until``] (Unix time [s]),
        the site's name, the station that started it."""
        out = []
        for r in self.log.runs():
            ended = r["last_state"] in TERMINAL
            if outcome is not None and (r["last_state"] if ended else "OPEN") != outcome:
                continue
            if (since is not None and r["started"] < since) or (until is not None and r["started"] > until):
                continue
            if (site is not None and r["site"] != site) or (station is not None and r["station"] != station):
                continue
            out.append(r)
        return out

    def run_report(self, run_id: int) -> RunReport:
        """The run's report (server/task/run_report.py): NotFoundError when there is no such run."""
        rows = self.log.rows(run_id=run_id, limit=1_000_000)
        if not rows:
            raise NotFoundError(f"no run with id {run_id}")
        return build_report(run_id, rows, self.log.head(), self.log.verify())

    def run_timeline(self, run_id: int) -> RunTimeline:
        """The run's replay axis with its events marked (server/task/replay.py)."""
        traj = self.run_trajectory(run_id)
        return timeline(traj, self.log.rows(run_id=run_id, limit=1_000_000))

    def replay_moment(self, run_id: int, sample: int) -> Moment:
        """The run's robot at one trajectory sample (what the 3D view replays)."""
        return moment(self.run_trajectory(run_id), sample)

    def run(self, run_id: int) -> dict:
        rows = self.log.rows(run_id=run_id, limit=100_000)
        if not rows:
            raise NotFoundError(f"no run with id {run_id}")
        results, failures = {}, {}
        for r in rows:
            if r.kind != "result" or r.name not in RESULT_TYPES:
                continue
            body = {k: v for k, v in r.payload.items() if k != "ok"}
            if r.payload.get("ok"):
                try:
                    results[r.name] = RESULT_TYPES[r.name].model_validate(body)
                except ValidationError:  # written by an older version: shown as it was, with the reason
                    failures[r.name] = {"error": "the stored result does not match this version's model",
                                        "type": "UnreadableRecord", "wall_s": body.get("wall_s", 0.0)}
            else:
                failures[r.name] = {"error": body.get("error", ""), "type": body.get("type", ""),
                                    "wall_s": body.get("wall_s", 0.0)}
        return {"run_id": run_id, "results": results, "failures": failures,
                "transitions": [{"ts": r.ts, "from_state": r.payload.get("from"), "to_state": r.payload.get("to"),
                                 "reason": r.payload.get("reason")} for r in rows if r.kind == "state"],
                "commands": [{"id": r.id, "ts": r.ts, "name": r.name, "payload": r.payload}
                             for r in rows if r.kind == "command"]}

    def log_rows(self, after: int, limit: int, kind: str | None) -> list[dict]:
        return [r.to_dict() for r in self.log.rows(after=after, limit=limit, kind=kind)]

    def verify_log(self, head: dict | None = None) -> dict:
        return self.log.verify(head)

    def log_head(self) -> dict:
        return self.log.head()

    def metrics(self) -> dict:
        runs = self.log.runs()
        results = self.log.rows(kind="result", limit=100_000)  # read once: phase times and Table 4
        outcomes: dict[str, int] = {}
        for r in runs:
            outcomes[r["last_state"] or "?"] = outcomes.get(r["last_state"] or "?", 0) + 1
        with self.sim.access() as twin:
            sim_time = twin.time
        return {
            "uptime_s": time.time() - self.started, "sim_time_s": sim_time, "sim_ticks": self.sim.ticks,
            "runs": len(runs), "run_outcomes": outcomes, "log_rows": self.log.count(),
            "estop_latency_ms": _percentiles(self.estop_latency_ms),
            "estop_steps_after_max": max(self.estop_steps_after, default=None),
            "rest_latency_ms": _percentiles(self.rest_latency_ms),
            "phase_wall_s": _phase_times(results),
            # the paper's Table 4 over the run history (server/task/table4.py)
            "table4": table4.history([(r.run_id, r.name, r.payload) for r in results if r.run_id is not None],
                                     {r["run_id"]: table4.outcome(r["last_state"], r["reason"]) for r in runs}),
        }

    # --- commands -----------------------------------------------------------------------
    def reset_scene(self, seed: int | None, new_trial: bool = False) -> dict:
        """A new scene (``seed``, else nominal); ``new_trial``: the campaign's next trial
        (:meth:`TaskMachine.scene_reset`; logged as such, never offered over REST)."""
        self._command("scene_reset", {"seed": seed, **({"new_trial": True} if new_trial else {})})

        def apply() -> dict:
            with self.sim.access() as twin:
                self.sim.set_base_deadline(None)
                self.sim.clear_alarm()
                sc = twin.reset(seed=seed)
                return {"scenario": Scenario.of(sc)}
        out = self.machine.scene_reset(apply, new_trial=new_trial)
        memory.trim()
        self.push_event({"type": "scene", "seed": seed})  # the 3D view clears its layers
        return self._acked(out)

    def gripper(self, on: bool, emergency_release: bool = False) -> dict:
        """Vacuum on, or off: a held dam is let go only where the seat or its stand carries
        it, or by an emergency release, logged with where the dam falls (StateError, 409,
        otherwise; nothing changes)."""
        self._command("gripper", {"on": on, "emergency_release": emergency_release})
        with self.machine.manual("switch the gripper"):
            if on:
                with self.sim.access() as twin:
                    twin.gripper_on()
                    s = twin.state()
                return {"vacuum_on": s.vacuum_on, "sealed": s.sealed, "dam_state": s.dam_state}
            sit = self.machine.recovery.situation(self.machine.compartment_w())
            with self.sim.access() as twin:
                unsupported = twin.dam_state() == "held" and twin.dam_support() is None
                height = float(twin.state().dam_pos[2])
            if unsupported:
                falls = f"the dam falls loose {sit['arm']} from {height:.2f} m above the floor"
                if not emergency_release:
                    raise StateError(f"cannot release the gripper: the dam is held and nothing supports it ({falls}); "
                                     "release it on the seat or on its stand, or send emergency_release=true to "
                                     "drop it")
                self.log.append("event", "emergency_release", {"consequence": falls, "situation": sit["text"]},
                                run_id=self.machine.log_run_id)
                self.push_event({"type": "event", "name": "emergency_release", "consequence": falls})
            with self.sim.access() as twin:
                if unsupported != (twin.dam_state() == "held" and twin.dam_support() is None):
                    raise StateError("cannot release the gripper: the dam moved during the check; "
                                     "nothing changed, retry")
                twin.gripper_off()
                s = twin.state()
            return {"vacuum_on": s.vacuum_on, "sealed": s.sealed, "dam_state": s.dam_state}

    def move_joints(self, q: list[float], speed: float) -> dict:
        self._command("move_joints", {"q": q, "speed": speed})
        with self.machine.manual("move the arm"):
            return self.motion.move_joints(np.asarray(q, float), speed, compartment_w=self.machine.compartment_w())

    def move_base(self, v: float, omega: float, duration_s: float) -> dict:
        self._command("move_base", {"v": v, "omega": omega, "duration_s": duration_s})
        with self.machine.manual("move the base"):
            return self.motion.move_base(v, omega, duration_s, compartment_w=self.machine.compartment_w())

    def policy_execute(self, target_c: list[float] | None, speed: float) -> dict:
        self._command("policy_execute", {"target_c": target_c, "speed": speed})
        with self.machine.manual("run the policy"):
            return self.components.get("policy").execute(self.motion, target_c, speed,
                                                         compartment_w=self.machine.compartment_w())

    def estop(self, t_received: float) -> dict:
        """The protective stop (from any thread): the stop first, the log after."""
        self.machine.stop_now(t_received)
        return self._record_stop()

    async def estop_async(self, t_received: float) -> dict:
        """:meth:`estop` for the event loop: the stop is applied (or handed to the stepping
        thread) without waiting for any lock, then the transition is made by the stop's own
        threads (never the shared pool, which busy requests may fill) while the loop serves
        everyone else; answered once the twin is stopped and the machine in ESTOP. Its log
        rows are queued, never awaited: a locked or full log cannot delay or fail the stop
        (they are written, in order, when it is writable again)."""
        self.machine.stop_now(t_received)
        by = actor.current()  # the stop's own threads do not share this context
        return await asyncio.get_running_loop().run_in_executor(self._stop_pool, self._record_stop, by)

    def _record_stop(self, by: actor.Actor | None = None) -> dict:
        who = by or actor.current() or actor.CONSOLE
        self.seat.stopped({**who.to_dict(), "via": "api"})
        token = actor.use(who)  # the stop's thread: its rows (the transition too) name the station
        try:
            stop = self.machine.record_stop()
            self.estop_latency_ms.append(stop["latency_ms"])
            self.estop_steps_after.append(stop["steps_after"])
            self.log.record("command", "estop", stop, run_id=self.machine.log_run_id)
        finally:
            actor.restore(token)
        return {"state": self.machine.state.value, **stop}

    def log_alarms(self) -> list[dict]:
        """What the console warns of about its log: writes failing now, or a log that failed
        its proof at start (a cut tail, a downgraded chain), each with its reason."""
        out = []
        st = self.log.status()
        if not st["writable"]:
            out.append({"source": "run_log", "kind": "unwritable", "reason": st["reason"], "since": st["failing_since"],
                        "first_bad_id": None, "pending_rows": st["pending_rows"]})
        line = self.stop_line_status()
        if line is not None and line["state"] != "up":
            out.append({"source": "stop_line", "kind": line["state"], "since": line["since"],
                        "reason": f"the stop line on port {line['port']} is {line['state']}"
                                  + (f" ({line['last_exit']})" if line["last_exit"] else "")
                                  + "; POST /api/estop still stops", "first_bad_id": None, "pending_rows": None})
        p = self.log.proof
        if not p["ok"]:
            out.append({"source": "run_log", "kind": "proof", "reason": p["reason"], "since": self.started,
                        "first_bad_id": p["first_bad_id"], "pending_rows": None})
        return out

    def _acked(self, out):
        """``out``, once the rows the command queued (its transitions) are on disk, while the
        log is writable: what is acknowledged survives a crash."""
        self.log.flush()
        return out

    def link_lost(self, reason: str) -> None:
        """The operator link that commanded motion dropped: halt (no latch); a running
        phase goes to FAULT. Never waits for the log."""
        self.log.record("command", "link_lost", {"reason": reason}, run_id=self.machine.log_run_id)
        self.push_event({"type": "event", "name": "link_lost", "reason": reason})
        self.machine.halt(f"operator link lost: {reason}")

    def reset(self) -> dict:
        self._command("reset", {"stop_by": self.seat.stop_by} if self.seat.stop_by else None)
        out = self.machine.reset()
        if self.machine.state.value != "ESTOP":
            self.seat.released()
        memory.trim()  # a run has ended and nothing moves: give its freed memory back
        return self._acked(out)

    def task_step(self, wait: bool) -> dict:
        self._command("task_step", {"wait": wait})
        return self._acked(self._maybe_wait(self.machine.step(), wait))

    def task_run(self, wait: bool) -> dict:
        self._command("task_run", {"wait": wait})
        return self._acked(self._maybe_wait(self.machine.run(), wait))

    def task_phase(self, name: str, wait: bool) -> dict:
        self._command("task_phase", {"phase": name, "wait": wait})
        return self._acked(self._maybe_wait(self.machine.run_phase(name), wait))

    def task_holds(self, after_perceive: bool | None, before_insert: bool | None) -> TaskStatus:
        """Set the holds named (not None); the others keep their values."""
        self._command("task_holds", {k: v for k, v in (("after_perceive", after_perceive),
                                                       ("before_insert", before_insert)) if v is not None})
        return self._acked(self.machine.set_holds(after_perceive, before_insert))

    def task_decide(self, approve: bool, wait: bool = False, reason: str = "") -> TaskStatus:
        self._command("task_approve" if approve else "task_refuse", {"wait": wait, "reason": reason})
        return self._acked(self._maybe_wait(self.machine.decide(approve, reason), wait))

    def task_recover(self, action: str) -> TaskStatus:
        self._command("task_recover", {"action": action})
        return self._acked(self.machine.recover(action))

    def task_hand_over(self) -> dict:
        self._command("task_hand_over")
        return self._acked(self.machine.hand_over_segment())

    def task_abort(self) -> dict:
        self._command("task_abort")
        return self._acked(self.machine.abort())

    def _maybe_wait(self, snap: TaskStatus, wait: bool) -> TaskStatus:
        """With ``wait``, answer when the phases started have finished or the run waits on
        a hold (with the hold), at most ``WAIT_S``; else the snapshot at the start."""
        if wait:
            self.machine.wait_settled(WAIT_S)
            return self.machine.snapshot()
        return snap

    # --- services a script calls on their own -------------------------------------------
    def perception_estimate(self, method: str | None, frames: int) -> PerceptionEstimate:
        """One estimate of the compartment pose from the camera as it looks now (fused over
        ``frames`` still frames); nothing moves."""
        self._command("perception_estimate", {"method": method, "frames": frames})
        return self.components.get("perception").estimate_now(self.sim, method, frames)

    def irm_compute(self, target_c: Pose | None, grid: IrmGrid, margin_m: float | None) -> IrmOut:
        """An IRM search for ``target_c`` (in C; default the attach target) over ``grid``;
        the task's own search (all defaults) comes from the cache."""
        self._command("irm_compute", {"target_c": None if target_c is None else target_c.model_dump(mode="json"),
                                      "grid": grid.model_dump(mode="json"), "margin_m": margin_m})
        margin = self.motion.margin_m if margin_m is None else margin_m
        comp = self.machine.compartment_w()
        return self.components.get("base_placement").compute(self.sim, target_c, grid, margin, comp,
                                                             self.motion.plant_model(comp))

    def irm_map(self) -> IrmMap:
        """The heat map of the last IRM search (PLAN_BASE's or a script's)."""
        return self.components.get("base_placement").heatmap(self.machine.compartment_w())

    def irm_map_png(self) -> bytes:
        return self.components.get("base_placement").heatmap_png()

    def navigate_to(self, goal: PlanarPose) -> DriveResult:
        """Drive the base to ``goal`` (in W, or in C by the run's perceived compartment, else
        the twin's) with the navigator; refused (409) while busy, e-stopped or moving."""
        from manway.planning.irm import world_base_pose
        from manway.twin.transforms import planar_of

        self._command("navigation_goto", {"goal": goal.model_dump(mode="json")})
        with ExitStack() as driving:
            with self.machine.manual("drive the base"):  # checked and marked busy as one
                nav = self.components.get("navigation")
                comp = self.machine.compartment_w()
                if comp is None:
                    with self.sim.access() as twin:
                        comp = planar_of(twin.compartment_transform())
                goal_w = goal.array() if goal.frame == Frame.WORLD else world_base_pose(comp, goal.array())
                driving.enter_context(self.motion.occupied("driving to a goal"))
            drive, _ = nav.drive(self.sim, goal_w, comp, plant=self.motion.plant_model(comp))
        return drive

    def run_trajectory(self, run_id: int) -> RunTrajectory:
        """The run's timed trajectory: its logged phases, and the phase recording now."""
        rows = self.log.rows(run_id=run_id, kind="event", limit=100_000)
        if not rows and not any(r["run_id"] == run_id for r in self.log.runs()):
            raise NotFoundError(f"no run with id {run_id}")
        parts = [(r.payload["phase"], from_payload(r.payload)) for r in rows if r.name == "trajectory"]
        if run_id == self.machine.run_id:
            phase, samples = self.recorder.peek()
            if phase is not None:
                parts.append((phase, samples))
        out = [TrajectorySample(t_s=t, phase=ph, q=q, tcp_w_m=tuple(tcp), base_w=world(b))
               for ph, samples in parts for t, q, tcp, b in samples]
        return RunTrajectory(run_id=run_id, period_s=self.recorder.period_s, samples=out)

    def depth_cloud(self, stride: int) -> PointCloud:
        """The D435i depth cloud now (the 3D view's depth layer), every ``stride``-th pixel."""
        frame = self.sim.render_rgbd()
        pts = frame.point_cloud("world", stride=stride)
        return PointCloud(frame=Frame.WORLD, sim_time_s=frame.sim_time_s, stride=stride,
                          points_m=[tuple(p) for p in np.round(pts, 4).tolist()])

    def paths(self) -> Paths:
        """This run's INSERT: the planned TCP path and the executed one (the 3D view's path layers)."""
        from manway.twin.camera import transform_points
        from manway.twin.kinematics import tcp_pose

        ins = self.machine.results.get("INSERT")
        with self.sim.access() as twin:
            t_wa = twin.arm_base_transform()
            waypoint, _ = twin.site_pose("waypoint")
        planned = [] if ins is None else transform_points(t_wa, tcp_pose(np.array(ins.trajectory_q))[:, :3, 3])
        executed = []
        if self.machine.run_id is not None:
            executed = [s.tcp_w_m for s in self.run_trajectory(self.machine.run_id).samples if s.phase == "INSERT"]
        return Paths(planned_tcp_w_m=[tuple(p) for p in np.round(planned, 4).tolist()],
                     waypoint_w_m=tuple(float(v) for v in waypoint), executed_tcp_w_m=executed)

    @staticmethod
    def layers() -> list[Layer]:
        """The 3D view's overlay layers and where a script reads the data behind each."""
        return [
            Layer(name="depth cloud", href="/api/layers/depth-cloud",
                  description="the D435i depth cloud now, in W (downsampled by stride)"),
            Layer(name="IRM heat map", href="/api/irm/map",
                  description="the last IRM search cell by cell, in C and (after PERCEIVE) in W; PNG at "
                              "/api/irm/map.png"),
            Layer(name="planned path", href="/api/layers/paths", description="INSERT's verified TCP path, in W"),
            Layer(name="executed path", href="/api/layers/paths",
                  description="the TCP path INSERT executed, sampled, in W; the whole run: /api/runs/{id}/trajectory"),
        ]
