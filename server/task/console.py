"""The console service: one object the routes call, one method per command or query.

It owns the simulation loop, verified motion, the task state machine and the run log (the
app adds the idempotency store of the REST commands, :mod:`server.api.idempotency`). Every
command is logged (``command`` rows) before it is acknowledged; state changes and results
are logged by the machine.
"""

from __future__ import annotations

import statistics
import threading
import time
from collections import deque

import numpy as np

from server.runlog import RunLog
from server.settings import Settings
from server.task import table4
from server.task.components import Components
from server.task.machine import TaskMachine
from server.task.motion import Motion
from server.task.phases import HANDLERS
from server.task.sim import SimLoop
from server.task.watchdogs import DropWatch, ManwayGuard
from twin.errors import NotFoundError
from twin.twin import Twin


def _phase_times(results) -> dict:
    """Mean wall time [s] per phase over the logged results that carry one."""
    out: dict[str, list[float]] = {}
    for r in results:
        if "wall_s" in r.payload:
            out.setdefault(r.name, []).append(r.payload["wall_s"])
    return {k: {"n": len(v), "mean": statistics.fmean(v)} for k, v in out.items()}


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
        twin = Twin()
        twin.reset(seed=settings.seed)
        self.sim = SimLoop(twin, settings.realtime_factor, lockstep=settings.lockstep)
        self.motion = Motion(self.sim, settings.collision_margin_m)
        self.sim.on_step.append(DropWatch(self.sim))
        self.log = RunLog(settings.db_path)
        self.events: deque[dict] = deque(maxlen=64)
        self.listeners: list = []  # callables(event) told of every event
        self._event_seq = 0
        self._event_lock = threading.Lock()
        self.machine = TaskMachine(self.sim, self.motion, self.log, handlers or HANDLERS,
                                   on_event=self.push_event, extras={"components": components})
        self.guard = ManwayGuard(self.sim, lambda: self.machine.state.value == "INSERT",
                                 lambda: self.motion.checker.assumed_compartment)
        self.sim.on_step.append(self.guard)
        self.estop_latency_ms: deque[float] = deque(maxlen=10_000)
        self.estop_steps_after: deque[int] = deque(maxlen=10_000)
        self.rest_latency_ms: deque[float] = deque(maxlen=10_000)
        self.started = time.time()

    def start(self) -> None:
        self.sim.start()

    def close(self) -> None:
        self.machine._cancel.set()
        with self.sim.access():
            self.sim.halt()
        self.sim.stop()
        self.machine.wait(2.0)
        self.sim.twin.close()
        self.log.close()

    # --- events (telemetry) -------------------------------------------------------------
    def push_event(self, event: dict) -> None:
        with self._event_lock:
            self._event_seq += 1
            self.events.append({"seq": self._event_seq, "t": time.time(), **event})
        for listener in self.listeners:  # e.g. the 3D view; must return at once
            listener(event)

    def _command(self, name: str, payload: dict | None = None) -> None:
        self.log.append("command", name, payload or {}, run_id=self.machine.run_id)

    # --- queries ------------------------------------------------------------------------
    def state(self) -> dict:
        with self.sim.access() as twin:
            s = twin.state().to_dict()
            s["odometry"] = twin.odometry().tolist()
            s["scenario_seed"] = twin.scenario.seed
        t = self.machine.snapshot()
        return {**s, "task": {k: t[k] for k in ("state", "busy", "next_phase", "fault_reason", "run_id")}}

    def task(self) -> dict:
        return self.machine.snapshot()

    def telemetry_frame(self) -> dict:
        with self.sim.access() as twin:
            s = twin.state()
        m = self.machine
        with self._event_lock:
            events = list(self.events)[-16:]
        return {
            "type": "telemetry", "time_s": s.time_s, "wall_t": time.time(),
            "q": s.q.tolist(), "qdot": s.qdot.tolist(), "base_pose": s.base_pose.tolist(),
            "base_twist": s.base_twist.tolist(), "tcp_pos": s.tcp_pos.tolist(), "tcp_quat": s.tcp_quat.tolist(),
            "gripper": {"vacuum_on": s.vacuum_on, "sealed": s.sealed, "vacuum_kpa": s.vacuum_kpa},
            "dam": {"state": s.dam_state, "pos": s.dam_pos.tolist(), "quat": s.dam_quat.tolist()},
            "arm_moving": s.arm_moving, "stopped": s.stopped,
            "task": {"state": m.state.value, "busy": m.busy, "fault_reason": m.fault_reason, "run_id": m.run_id},
            "events": events,
        }

    def runs(self) -> list[dict]:
        return self.log.runs()

    def run(self, run_id: int) -> dict:
        rows = self.log.rows(run_id=run_id, limit=100_000)
        if not rows:
            raise NotFoundError(f"no run with id {run_id}")
        results = {r.name: r.payload for r in rows if r.kind == "result"}
        states = [r.payload for r in rows if r.kind == "state"]
        return {"run_id": run_id, "results": results, "transitions": states,
                "commands": [{"id": r.id, "ts": r.ts, "name": r.name, "payload": r.payload}
                             for r in rows if r.kind == "command"]}

    def log_rows(self, after: int, limit: int, kind: str | None) -> list[dict]:
        return [r.to_dict() for r in self.log.rows(after=after, limit=limit, kind=kind)]

    def verify_log(self) -> dict:
        return self.log.verify()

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
                                     {r["run_id"]: r["last_state"] for r in runs}),
        }

    # --- commands -----------------------------------------------------------------------
    def reset_scene(self, seed: int | None) -> dict:
        self._command("scene_reset", {"seed": seed})

        def apply() -> dict:
            with self.sim.access() as twin:
                self.sim.set_base_deadline(None)
                self.sim.clear_alarm()
                self.motion.checker.assumed_compartment = None
                sc = twin.reset(seed=seed)
                return {"scenario": sc.to_dict()}
        return self.machine.scene_reset(apply)

    def gripper(self, on: bool) -> dict:
        self._command("gripper", {"on": on})
        self.machine.require_manual("switch the gripper")
        with self.sim.access() as twin:
            twin.gripper_on() if on else twin.gripper_off()
            s = twin.state()
        return {"vacuum_on": s.vacuum_on, "sealed": s.sealed, "dam_state": s.dam_state}

    def move_joints(self, q: list[float], speed: float) -> dict:
        self._command("move_joints", {"q": q, "speed": speed})
        self.machine.require_manual("move the arm")
        return self.motion.move_joints(np.asarray(q, float), speed)

    def move_base(self, v: float, omega: float, duration_s: float) -> dict:
        self._command("move_base", {"v": v, "omega": omega, "duration_s": duration_s})
        self.machine.require_manual("move the base")
        return self.motion.move_base(v, omega, duration_s)

    def policy_execute(self, target_c: list[float] | None, speed: float) -> dict:
        self._command("policy_execute", {"target_c": target_c, "speed": speed})
        self.machine.require_manual("run the policy")
        return self.components.get("policy").execute(self.motion, target_c, speed)

    def estop(self, t_received: float) -> dict:
        stop = self.machine.estop(t_received)  # the stop first, the log after
        self.estop_latency_ms.append(stop["latency_ms"])
        self.estop_steps_after.append(stop["steps_after"])
        self._command("estop", stop)
        return {"state": self.machine.state.value, **stop}

    def link_lost(self, reason: str) -> None:
        """The operator link that commanded motion dropped: halt (no latch); a running
        phase goes to FAULT."""
        self._command("link_lost", {"reason": reason})
        self.push_event({"type": "event", "name": "link_lost", "reason": reason})
        self.machine.halt(f"operator link lost: {reason}")

    def reset(self) -> dict:
        self._command("reset")
        return self.machine.reset()

    def task_step(self, wait: bool) -> dict:
        self._command("task_step", {"wait": wait})
        return self._maybe_wait(self.machine.step(), wait)

    def task_run(self, wait: bool) -> dict:
        self._command("task_run", {"wait": wait})
        return self._maybe_wait(self.machine.run(), wait)

    def task_phase(self, name: str, wait: bool) -> dict:
        self._command("task_phase", {"phase": name, "wait": wait})
        return self._maybe_wait(self.machine.run_phase(name), wait)

    def task_holds(self, after_perceive: bool, before_insert: bool) -> dict:
        self._command("task_holds", {"after_perceive": after_perceive, "before_insert": before_insert})
        return self.machine.set_holds(after_perceive, before_insert)

    def task_decide(self, approve: bool) -> dict:
        self._command("task_approve" if approve else "task_refuse")
        return self.machine.decide(approve)

    def task_abort(self) -> dict:
        self._command("task_abort")
        return self.machine.abort()

    def _maybe_wait(self, snap: dict, wait: bool) -> dict:
        if wait:
            self.machine.wait(600.0)
            return self.machine.snapshot()
        return snap
