"""The task state machine of the paper's Fig. 7.

IDLE -> PERCEIVE -> PLAN_BASE -> NAVIGATE -> PICK -> INSERT -> ATTACH -> RETRACT -> DONE,
plus FAULT and ESTOP. ``state`` is the phase running now (``busy``) or the last phase that
finished; each phase is a handler function in one table (``server/task/phases/``) that takes
a :class:`PhaseContext` and returns its result (the phase's model in
:mod:`server.task.models`), or raises. Rules:

- ``step``/``run_phase`` start the next phase; ``run`` runs every remaining phase. Only
  from IDLE or a finished phase, never while busy, FAULT, ESTOP or DONE.
- A phase that raises sends the machine to FAULT with the reason; motion halts.
- ``abort`` (while busy) halts motion and goes to FAULT ("aborted by the operator").
- ``estop`` works from every state: zero-velocity commands to the joints and the base
  first, then ESTOP; motion is refused until ``reset``.
- ``reset`` (not while busy) goes to IDLE; it never starts motion.
- A command the state does not allow raises StateError (HTTP 409) and changes nothing.
- Operator holds (``set_holds``): in a multi-phase run, the worker can stop after PERCEIVE
  (to check the pose) and before INSERT (to check the pick and the plan) until the
  operator approves (the run goes on) or refuses (FAULT). While on hold the task is busy:
  e-stop and abort work, other commands get 409.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from server.runlog import RunLog
from server.task.context import Handler, PhaseContext
from server.task.models import PHASES, RESULT_TYPES, Hold, Holds, Phase, TaskState, TaskStatus
from server.task.motion import Motion
from server.task.sim import SimLoop
from twin.errors import StateError, UnknownNameError


class TaskMachine:
    """Runs phase handlers in a worker thread; every transition goes to the run log."""

    def __init__(self, sim: SimLoop, motion: Motion, log: RunLog, handlers: dict[Phase, Handler],
                 on_event: Callable[[dict], None] | None = None, extras: dict | None = None,
                 guard=None):
        missing = [p for p in PHASES if p not in handlers]
        if missing:
            raise UnknownNameError(f"handlers missing for phases {missing}")
        self.sim, self.motion, self.log, self.handlers = sim, motion, log, handlers
        self.extras = extras or {}
        self.guard = guard  # the man-way guard, handed to the phases
        self._on_event = on_event or (lambda e: None)
        self._lock = threading.RLock()
        self._worker: threading.Thread | None = None
        self._cancel = threading.Event()
        self.results: dict[Phase, object] = {}  # this run's results, the phases' models
        self.fault_reason: str | None = None
        self.phase_started: float | None = None
        self.run_id: int | None = None
        self.holds = Holds(after_perceive=False, before_insert=False)
        self.hold: Hold | None = None  # while waiting for the operator
        self._decision: str | None = None
        self._decided = threading.Event()
        self._next_run = log.max_run_id() + 1
        # a restart comes up safe: IDLE after a clean end, FAULT if the log ends mid-task
        last = log.last("state")
        prev = last.payload.get("to") if last else None
        self.state = TaskState.IDLE
        if prev not in (None, "IDLE", "DONE"):
            self.state = TaskState.FAULT
            self.fault_reason = f"restarted after the service stopped in {prev}; the run's results are lost"
        log.append("state", "restart", {"from": prev, "to": self.state.value, "reason": self.fault_reason})

    # --- inspection ---------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        return self._worker is not None and self._worker.is_alive()

    def next_phase(self) -> Phase | None:
        with self._lock:
            if self.busy or self.state in (TaskState.FAULT, TaskState.ESTOP, TaskState.DONE):
                return None
            if self.state == TaskState.IDLE:
                return PHASES[0]
            i = PHASES.index(Phase(self.state.value))
            return PHASES[i + 1] if i + 1 < len(PHASES) else None

    def compartment_w(self) -> tuple[float, float, float] | None:
        """Where this run perceived the compartment (x [m], y [m], yaw [rad] in W), or
        None before PERCEIVE (manual commands then verify against the twin's pose)."""
        with self._lock:
            per = self.results.get(Phase.PERCEIVE)
            return None if per is None else per.compartment_w.array()

    def snapshot(self) -> TaskStatus:
        with self._lock:
            return TaskStatus(state=self.state, busy=self.busy, next_phase=self.next_phase(),
                              fault_reason=self.fault_reason, run_id=self.run_id, phase_started=self.phase_started,
                              results=dict(self.results), hold=self.hold, holds=self.holds)

    # --- transitions --------------------------------------------------------------------
    def _set_state(self, to: TaskState, reason: str | None = None) -> None:
        frm = self.state
        self.state = to
        self.log.append("state", "transition", {"from": frm.value, "to": to.value, "reason": reason},
                        run_id=self.run_id)
        self._on_event({"type": "state", "from": frm.value, "to": to.value, "reason": reason})

    def _refuse_if_busy(self, what: str) -> None:
        if self.busy:
            raise StateError(f"cannot {what}: phase {self.state.value} is running; abort or e-stop first")

    def _start(self, phases: list[Phase]) -> TaskStatus:
        if self.state == TaskState.IDLE:
            self.run_id = self._next_run
            self._next_run += 1
            self.results = {}
        self._cancel = threading.Event()
        self._worker = threading.Thread(target=self._work, args=(phases, self._cancel),
                                        name="manway-task", daemon=True)
        # mark the first phase before returning, so the caller sees it running
        self._set_state(TaskState(phases[0]))
        self.phase_started = time.time()
        self._worker.start()
        return self.snapshot()

    def _allowed_next(self, what: str) -> Phase:
        self._refuse_if_busy(what)
        if self.motion.occupied_by is not None:
            raise StateError(f"cannot {what}: the robot is busy {self.motion.occupied_by}")
        nxt = self.next_phase()
        if nxt is None:
            raise StateError(f"cannot {what} in state {self.state.value}"
                             + ("; reset first" if self.state != TaskState.IDLE else ""))
        return nxt

    def step(self) -> TaskStatus:
        """Start the next phase alone."""
        with self._lock:
            return self._start([self._allowed_next("step")])

    def run_phase(self, name: str) -> TaskStatus:
        """Start phase ``name`` alone; it must be the next one."""
        if name not in PHASES:
            raise UnknownNameError(f"no phase named {name!r}; valid: {[p.value for p in PHASES]}")
        name = Phase(name)
        with self._lock:
            nxt = self._allowed_next(f"run {name}")
            if name != nxt:
                raise StateError(f"cannot run {name} in state {self.state.value}: the next phase is {nxt}")
            return self._start([name])

    def run(self) -> TaskStatus:
        """Start every remaining phase, one after another, up to DONE."""
        with self._lock:
            nxt = self._allowed_next("run the task")
            return self._start(list(PHASES[PHASES.index(nxt):]))

    def set_holds(self, after_perceive: bool | None = None, before_insert: bool | None = None) -> TaskStatus:
        """Where a multi-phase run waits for the operator (any time; nothing moves): each
        hold given is set, a hold left None keeps its value."""
        with self._lock:
            change = {k: bool(v) for k, v in (("after_perceive", after_perceive), ("before_insert", before_insert))
                      if v is not None}
            self.holds = self.holds.model_copy(update=change)
            self.log.append("event", "holds", self.holds.model_dump(), run_id=self.run_id)
            return self.snapshot()

    def decide(self, approve: bool) -> TaskStatus:
        """The operator's answer to the current hold: go on, or FAULT."""
        with self._lock:
            if self.hold is None:
                raise StateError(f"nothing is on hold (state {self.state.value})")
            self._decision = "approve" if approve else "refuse"
            self._decided.set()
        self.wait_decided()
        return self.snapshot()

    def wait_decided(self, timeout_s: float = 2.0) -> None:
        """Until the worker has taken the decision in (the hold is cleared)."""
        import time as _t

        t0 = _t.perf_counter()
        while self.hold is not None and _t.perf_counter() - t0 < timeout_s:
            _t.sleep(0.002)

    def _wait_for_operator(self, point: str, summary: str, cancel: threading.Event) -> bool:
        """In the worker: hold at ``point``; True to go on, False when refused or cancelled."""
        with self._lock:
            if cancel.is_set():
                return False
            self._decided.clear()
            self._decision = None
            self.hold = Hold(point=point, summary=summary)
            self.log.append("event", "hold", self.hold.model_dump(), run_id=self.run_id)
            self._on_event({"type": "hold", "point": point, "summary": summary})
        while not self._decided.wait(0.05):
            if cancel.is_set():
                with self._lock:
                    self.hold = None
                return False
        with self._lock:
            decision, self.hold = self._decision, None
            self.log.append("event", "decision", {"point": point, "decision": decision}, run_id=self.run_id)
            self._on_event({"type": "decision", "point": point, "decision": decision})
            if cancel.is_set():
                return False
            if decision != "approve":
                cancel.set()
                self.fault_reason = f"refused by the operator {point}"
                self._set_state(TaskState.FAULT, self.fault_reason)
                return False
        return True

    def abort(self) -> TaskStatus:
        with self._lock:
            if not self.busy:
                raise StateError(f"cannot abort in state {self.state.value}: no phase is running")
            self._cancel.set()
            with self.sim.access():
                self.sim.halt()
            self.fault_reason = f"{self.state.value}: aborted by the operator"
            self._set_state(TaskState.FAULT, self.fault_reason)
            return self.snapshot()

    def halt(self, reason: str) -> None:
        """Halt motion now (no latch); a running phase goes to FAULT with ``reason``."""
        with self._lock:
            if self.busy:
                self._cancel.set()
                self.fault_reason = f"{self.state.value}: {reason}"
                with self.sim.access():
                    self.sim.halt()
                self._set_state(TaskState.FAULT, self.fault_reason)
            else:
                with self.sim.access():
                    self.sim.halt()

    def estop(self, t_received: float) -> dict:
        """Zero-velocity commands now, then ESTOP; returns the stop's ``latency_ms``
        (receipt to command) and ``steps_after`` (physics steps run in between)."""
        stop = self.sim.request_stop(t_received)
        self._cancel.set()
        with self._lock:
            if self.state != TaskState.ESTOP:
                self._set_state(TaskState.ESTOP, "e-stop")
        return stop

    def reset(self) -> TaskStatus:
        """Back to IDLE from any state but a running phase; releases the e-stop latch
        without moving anything."""
        with self._lock:
            if self.busy and self._cancel.is_set():  # a stopped phase winding down
                self._worker.join(timeout=2.0)
            self._refuse_if_busy("reset")
            with self.sim.access() as twin:
                self.sim.set_base_deadline(None)
                if twin.stopped:
                    twin.release_stop()
                else:
                    self.sim.halt()
                self.sim.clear_alarm()
            self.results, self.fault_reason, self.phase_started, self.run_id = {}, None, None, None
            self._set_state(TaskState.IDLE, "reset")  # ends the run: its last state stays its outcome
            return self.snapshot()

    def require_manual(self, what: str) -> None:
        """Raise StateError unless manual commands are allowed now (not busy, not e-stopped)."""
        with self._lock:
            self._refuse_if_busy(what)
            if self.state == TaskState.ESTOP:
                raise StateError(f"cannot {what}: the console is e-stopped; reset first")

    def scene_reset(self, apply: Callable[[], dict]) -> dict:
        """Run ``apply`` (which resets the twin) and go to IDLE; not while busy or e-stopped."""
        with self._lock:
            self.require_manual("reset the scene")
            out = apply()
            self.results, self.fault_reason, self.phase_started, self.run_id = {}, None, None, None
            self._set_state(TaskState.IDLE, "scene reset")
            return out

    def wait(self, timeout_s: float) -> bool:
        """Wait for the worker to finish; True when it did."""
        w = self._worker
        if w is not None:
            w.join(timeout=timeout_s)
        return not self.busy

    def wait_settled(self, timeout_s: float) -> bool:
        """Wait until the worker has finished or the run waits on a hold (a new one, not
        one the operator has just answered); True when either happened in time."""
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            if not self.busy or (self.hold is not None and not self._decided.is_set()):
                return True
            time.sleep(0.005)
        return False

    # --- the worker ---------------------------------------------------------------------
    def _work(self, phases: list[Phase], cancel: threading.Event) -> None:
        for k, name in enumerate(phases):
            if name == Phase.INSERT and k > 0 and self.holds.before_insert:
                pick = self.results.get(Phase.PICK)
                summary = f"PICK done (dam {getattr(pick, 'dam_state', '?')}); approve to run the insertion"
                if not self._wait_for_operator("before INSERT", summary, cancel):
                    return
            with self._lock:
                if cancel.is_set():
                    return
                if k > 0:
                    self._set_state(TaskState(name))
                    self.phase_started = time.time()
                ctx = PhaseContext(self.sim, self.motion, dict(self.results), cancel, self._emit, self.extras,
                                   self.guard)
            t0 = time.perf_counter()
            try:
                result = self.handlers[name](ctx)
                if not isinstance(result, RESULT_TYPES[name]):
                    raise TypeError(f"phase {name} returned {type(result).__name__}, not {RESULT_TYPES[name].__name__}")
            except Exception as e:  # every failure of a phase is a FAULT with its reason
                with self._lock:
                    if cancel.is_set():
                        return  # e-stop or abort has already set the state
                    cancel.set()
                    with self.sim.access():
                        self.sim.halt()
                    self.fault_reason = f"{name}: {e}"
                    self.log.append("result", name, {"ok": False, "error": str(e), "type": type(e).__name__,
                                                     "wall_s": time.perf_counter() - t0}, run_id=self.run_id)
                    self._set_state(TaskState.FAULT, self.fault_reason)
                return
            with self._lock:
                if cancel.is_set():
                    return
                result = result.model_copy(update={"wall_s": time.perf_counter() - t0})
                self.results[name] = result
                self.log.append("result", name, {"ok": True, **result.model_dump(mode="json")}, run_id=self.run_id)
                self._on_event({"type": "result", "phase": name, "ok": True})
                if name == PHASES[-1]:
                    self._set_state(TaskState.DONE)
            if name == Phase.PERCEIVE and k + 1 < len(phases) and self.holds.after_perceive:
                p = result.compartment_w
                summary = f"compartment at x {p.x_m:.3f} m, y {p.y_m:.3f} m, yaw {p.yaw_deg:.2f} deg (W)"
                if not self._wait_for_operator("after PERCEIVE", summary, cancel):
                    return

    def _emit(self, name: str, **payload) -> None:
        self.log.append("event", name, payload, run_id=self.run_id)
        self._on_event({"type": "event", "name": name, **payload})
