"""The task state machine of the paper's Fig. 7, with operator holds and recovery from a stop.

IDLE -> PERCEIVE -> PLAN_BASE -> NAVIGATE -> PICK -> INSERT -> ATTACH -> RETRACT -> DONE,
plus HOLD, FAULT, ESTOP, STOPPED and RECOVERY. ``state`` is the phase running now
(``busy``) or the last phase that finished; each phase is a handler function in one table
(``server/task/phases/``) that takes a :class:`PhaseContext` and returns its result as a
dict, or raises. Rules:

- ``step``/``run_phase`` start the next phase; ``run`` runs every remaining phase. Only
  from IDLE or a finished phase, never while busy, on hold or stopped.
- A phase that raises sends the machine to FAULT with the reason; motion halts.
- The e-stop works from every state: zero-velocity commands to the joints and the base
  first, then ESTOP; motion is refused until ``reset``. ``stop_now`` (the stop alone,
  never waiting for a lock or the disk: what the event loop calls) and ``record_stop``
  (the transition and its log row, from a thread) are its two halves (the console's
  ``estop`` calls both).
- ``abort`` (while busy) halts motion; the run is STOPPED, "stopped by the operator".
- Operator holds (``set_holds``): after PERCEIVE (in a multi-phase run) and before INSERT's
  motion (the product INSERT holds on its own verified path; another INSERT handler is
  held before it starts), the run waits in HOLD until the operator approves (it goes on)
  or refuses (STOPPED, "stopped by the operator"); the decision and its reason are logged.
  On hold nothing moves; e-stop and abort work, other commands get 409.
- A stop (e-stop, fault, abort, refusal) records where the run was (``interrupted``: the
  phase, whether it had finished, the phases left); :mod:`server.task.recovery` offers the
  verified recoveries that fit (resume the phase re-planned, retract home along the
  reversed path, put the dam back on its stand) and ``recover`` runs one (in RECOVERY, or
  as the resumed phases), from STOPPED or FAULT.
- ``reset`` (not while busy): from ESTOP it releases the latch, to STOPPED when a run was
  interrupted (nothing moves), else to IDLE; from anywhere else it ends the run (IDLE), but
  is refused while the arm is in the man-way or holds the dam, with the reason.
- A run ends at its first terminal state (DONE, FAULT, ESTOP, or STOPPED by the operator)
  and that outcome is never rewritten: whatever happens later (a recovery, a resume to
  DONE, an e-stop after DONE, a reset) is logged as the console's own event, under no run.
- A restart comes up IDLE after a clean end, else FAULT: the run the service stopped in
  is marked INTERRUPTED in the log with the reason, and nothing moves (arm, base,
  gripper, policy, scene) until an operator acknowledges with ``reset``: after a crash the
  robot may stand anywhere (inside the man-way, holding the dam). Acknowledged operator
  holds are restored from the log.
- A command the state does not allow raises StateError (HTTP 409) and changes nothing.
- Every change of state names its trigger and is held to the transition table
  (:mod:`server.task.transitions`); the waits are woken by the changes, never polled.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy as np

from manway.server.runlog import RunLog
from manway.server.task.context import Handler, PhaseContext
from manway.server.task.models import (
    PHASES,
    REMOVAL_PHASES,
    RESULT_TYPES,
    Hold,
    Holds,
    Interrupted,
    Offer,
    Phase,
    RecoveryDone,
    Resumed,
    Situation,
    TaskState,
    TaskStatus,
    phase_sequence,
)
from manway.server.task.motion import Motion
from manway.server.task.recovery import Recovery, reset_refusal
from manway.server.task.sim import SimLoop
from manway.server.task.transitions import Trigger as T
from manway.server.task.transitions import check
from manway.twin.errors import StateError, UnknownNameError

HOME_TOL_RAD = 0.01  # the arm at home for a hand-over: every joint within this of the keyframe

OPERATOR = "stopped by the operator"  # how every operator stop's reason begins (Table 4 keeps them apart)
REST = (TaskState.FAULT, TaskState.ESTOP, TaskState.STOPPED)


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
        self.recovery = Recovery(sim, motion, self.extras)
        self._told = on_event or (lambda e: None)
        self._listeners: list[Callable[[dict], None]] = []  # add_listener: told of every event after _told
        self._lock = threading.RLock()
        self._changed = threading.Condition(self._lock)  # notified on every change a wait looks for
        self._worker: threading.Thread | None = None
        self._worker_live = False  # the worker has not yet finished its body (see _spawn)
        self._cancel = threading.Event()
        self._busy_at_stop = False  # whether a phase sequence ran when the last e-stop came (stop_now)
        self.results: dict[Phase, object] = {}  # this run's results, the phases' models
        self.fault_reason: str | None = None
        self.phase_started: float | None = None
        self.run_id: int | None = None
        self.phase: Phase | None = None  # the phase running, or the last one started in this run
        self._phase_done = False  # ... and whether it has finished
        self._remaining: list[Phase] = []  # the worker's phases from the current one on
        self._mode = "step"
        self.scratch: dict = {}  # what the run's phases keep for a resume (plans)
        self.interrupted: dict | None = None  # where a stopped run was (see the module)
        self.offers: dict = {"planning": False, "offers": None, "at": None}
        self._manual: str | None = None  # a manual command being verified and started (manual())
        self._offer_gen = 0
        self.recovered: list[RecoveryDone] = []  # the recoveries run in this run, in order
        self.holds = Holds(after_perceive=False, before_insert=False)
        # the segments in place (twin.plant_model.SeatedSegment, as the runs that locked them
        # knew them), each handed to its slot: in every plant model until a scene reset
        self.seated: tuple = ()
        self._ways_in: dict[int, dict] = {}  # per slot handed over: the way its segment went in (remove)
        self.hold: Hold | None = None  # while waiting for the operator
        self._decision: tuple[str, str] | None = None
        self._decided = threading.Event()
        self._held_s = 0.0  # time the current phase spent on hold (left out of its wall_s)
        self._run_open = False  # log rows go under run_id only while its run has no outcome
        self.unacknowledged_restart: str | None = None  # set: nothing moves until reset
        self._next_run = log.max_run_id() + 1
        self.state = TaskState.IDLE
        self._restart()

    def _restart(self) -> None:
        """Come up safe: IDLE after a clean end, FAULT (awaiting the operator) if the log
        ends mid-task, with the interrupted run marked; operator holds as acknowledged."""
        log = self.log
        try:
            last = log.last("state")
            prev = last.payload.get("to") if last else None
            holds = log.last("event", "holds")
            if holds is not None:
                self.holds = Holds(**{k: holds.payload.get(k) is True for k in Holds.model_fields})
        except Exception as e:  # noqa: BLE001 - a damaged log: come up safe, say why
            prev = f"an unreadable log ({e})"
        if prev in (None, "IDLE", "DONE"):
            log.record("state", "restart", {"from": prev, "to": "IDLE", "reason": None})
            return
        self.state = TaskState.FAULT
        self.fault_reason = f"restarted after the service stopped in {prev}; the run's results are lost"
        self.unacknowledged_restart = prev
        run = self._next_run - 1
        if run > 0 and prev in PHASES and log.run_outcome(run) is None:
            when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime())
            log.record("state", "interrupted", {
                "from": prev, "to": "INTERRUPTED",
                "reason": f"interrupted: the service stopped during {prev} (killed, crashed or lost power); "
                          f"restarted at {when}"}, run_id=run)
        log.record("state", "restart", {"from": prev, "to": "FAULT", "reason": self.fault_reason,
                                        "holds": self.holds.model_dump()})

    def _on_event(self, event: dict) -> None:
        self._told(event)
        for listener in self._listeners:
            listener(event)

    def add_listener(self, listener: Callable[[dict], None]) -> None:
        """``listener(event)`` is told of every event the machine announces (its state
        changes with their trigger, the phases' results, holds and decisions), in order,
        under the machine's lock: it must return at once and call none of the machine's
        commands (the job runner, server/task/job.py, hands those to its own thread)."""
        self._listeners.append(listener)

    # --- inspection ---------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        return self._worker is not None and self._worker_live and self._worker.is_alive()

    def _spawn(self, target: Callable, args: tuple, name: str) -> threading.Thread:
        """The worker thread (started by the caller, under the lock): when its body ends,
        it stops counting as busy and the waits are woken, with no polling."""
        def body() -> None:
            try:
                target(*args)
            finally:
                with self._changed:
                    if self._worker is threading.current_thread():
                        self._worker_live = False
                    self._changed.notify_all()
        self._worker = threading.Thread(target=body, name=name, daemon=True)
        self._worker_live = True
        return self._worker

    def _until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        """Wait (not under the lock) until ``done()`` holds, woken by every change; True
        when it held in time."""
        t_end = time.monotonic() + timeout_s
        with self._changed:
            while not done():
                left = t_end - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(left)
            return True

    def next_phase(self) -> str | None:
        with self._lock:
            if self.busy or self.state not in (TaskState.IDLE, *(TaskState(p) for p in PHASES + REMOVAL_PHASES)):
                return None
            if self.state == TaskState.IDLE:
                return PHASES[0]
            seq = phase_sequence(self.state.value)
            i = seq.index(Phase(self.state.value))
            return seq[i + 1] if i + 1 < len(seq) else None

    def plant_model(self):
        """This run's plant model (PERCEIVE's :class:`twin.plant_model.PlantModel`, the
        design at the perceived pose where its result has none), or None before PERCEIVE
        (motions then verify against the design prior). Read without the machine's lock
        (a dict lookup is atomic), so the motion may ask from under its own lock."""
        per = self.results.get(Phase.PERCEIVE)
        if per is None:
            return None
        if per.plant_model is not None:
            return per.plant_model
        from manway.twin.plant_model import PlantModel

        return PlantModel.design_prior(per.compartment_w.array(), self.sim.twin.site)

    def compartment_w(self):
        """Where this run perceived the compartment (x [m], y [m], yaw [rad] in W), or
        None before PERCEIVE (manual commands then verify against the twin's pose)."""
        with self._lock:
            per = self.results.get(Phase.PERCEIVE)
            return None if per is None else per.compartment_w.array()

    def snapshot(self) -> TaskStatus:
        sit = self.recovery.situation(self.compartment_w())  # cheap (no collision query): sim, then machine
        with self._lock:
            self._refresh_offers_if_stale(sit)
            return self._status(sit)

    def _status(self, sit: dict | None) -> TaskStatus:
        """The snapshot (under the lock); ``sit`` None: without the situation (no twin access)."""
        offers = self.offers.get("offers")
        return TaskStatus(
            state=self.state, busy=self.busy, next_phase=self.next_phase(), fault_reason=self.fault_reason,
            run_id=self.run_id, phase=self.phase, phase_started=self.phase_started, results=dict(self.results),
            hold=self.hold, holds=self.holds,
            interrupted=Interrupted(**self.interrupted) if self.interrupted else None,
            situation=Situation(**{k: v for k, v in sit.items() if k != "q"}) if sit else None,
            recoveries=None if offers is None else [Offer(**o) for o in offers],
            recoveries_planning=self.offers["planning"], recovered=list(self.recovered), seated=list(self.seated),
            allowed=None if sit is None else self._allowed(sit), server_time=time.time())

    @property
    def log_run_id(self) -> int | None:
        """The run a log row belongs to: the current run until it has its outcome, then none."""
        return self.run_id if self._run_open else None

    def _allowed(self, sit: dict) -> dict[str, str | None]:
        """Each command: None when the state allows it now, else why not (in words)."""
        busy, st = self.busy, self.state
        running = f"phase {self.phase} is running" if busy and st != TaskState.RECOVERY else "a recovery is running"
        nxt = self.next_phase()
        why_next = None if nxt else (running if busy else self._why_no_next())
        if why_next is None and self.motion.occupied_by is not None:
            why_next = f"the robot is busy {self.motion.occupied_by}"
        offers = {o["action"]: o for o in (self.offers.get("offers") or [])}

        def recover(action):
            if busy:
                return running
            if st == TaskState.ESTOP:
                return "release the e-stop first (Reset)"
            if st not in (TaskState.STOPPED, TaskState.FAULT):
                return "nothing to recover from"
            o = offers.get(action)
            if o is None:
                return "checking the recoveries" if self.offers["planning"] else "not offered"
            return None if o["available"] else o["why"]
        reset_why = running if busy else (None if st == TaskState.ESTOP else reset_refusal(sit))
        manual = running if busy else ("the console is e-stopped; reset first" if st == TaskState.ESTOP else None)
        if manual is None and self.unacknowledged_restart is not None:
            manual = "the console restarted mid-task: acknowledge with a reset first"
        return {"run": why_next, "step": why_next, "phase": why_next,
                "abort": None if busy else "no phase is running",
                "reset": reset_why, "scene_reset": manual, "manual": manual,
                "approve": None if self.hold else "nothing is on hold",
                "refuse": None if self.hold else "nothing is on hold",
                "resume": recover("resume"), "retract": recover("retract"), "put_back": recover("put_back")}

    def _why_no_next(self) -> str:
        st = self.state
        if st == TaskState.DONE:
            return "the task is done; reset for a new run"
        if st == TaskState.ESTOP:
            return "e-stopped; reset first"
        if st in (TaskState.FAULT, TaskState.STOPPED):
            return f"the run is {st.value}; choose a recovery or reset"
        if st == TaskState.HOLD:
            return "the run waits for the operator's decision"
        return f"cannot start a phase in state {st.value}"


    # --- transitions --------------------------------------------------------------------
    def _set_state(self, to: TaskState, reason: str | None, trigger: T,
                   held_from: TaskState | None = None) -> None:
        """The one way the state changes (under the lock): held to the transition table
        (:mod:`server.task.transitions`), logged, announced."""
        frm = self.state
        check(trigger, frm, to, held_from)
        self.state = to
        self.log.record("state", "transition", {"from": frm.value, "to": to.value, "reason": reason},
                        run_id=self.log_run_id)
        if to in (TaskState.DONE, TaskState.FAULT, TaskState.ESTOP, TaskState.STOPPED):
            self._run_open = False  # the run's outcome is written: nothing later is the run's
        self._on_event({"type": "state", "from": frm.value, "to": to.value, "reason": reason,
                        "phase": self.phase, "trigger": trigger.value})
        with self._changed:
            self._changed.notify_all()

    def _refuse_if_busy(self, what: str) -> None:
        if self._manual is not None:
            raise StateError(f"cannot {what}: a manual command ({self._manual}) is being verified and started")
        if self.busy:
            doing = ("a recovery is running" if self.state == TaskState.RECOVERY
                     else f"phase {self.phase or self.state.value} is running")
            raise StateError(f"cannot {what}: {doing}; abort or e-stop first")

    def _start(self, phases: list[Phase], mode: str, resume: bool = False) -> TaskStatus:
        if self.state == TaskState.IDLE:
            self.run_id = self._next_run
            self._next_run += 1
            self._run_open = True
            self.results, self.scratch, self.recovered = {}, {}, []
            from manway.twin.site import site_record

            self.log.record("event", "site", site_record(self.sim.twin.site), run_id=self.run_id)
        self._mode = mode
        self._cancel = threading.Event()
        self._spawn(self._work, (phases, self._cancel, resume), "manway-task")
        # mark the first phase before returning, so the caller sees it running
        self.phase, self._phase_done, self._remaining = phases[0], False, list(phases)
        self._set_state(TaskState(phases[0]), "resume" if resume else None, T.RESUME if resume else T.START)
        self.phase_started = time.time()
        self._worker.start()
        return self._status(None)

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
            self._start([self._allowed_next("step")], "step")
        return self.snapshot()

    def run_phase(self, name: str) -> TaskStatus:
        """Start phase ``name`` alone; it must be the next one."""
        if name not in PHASES:
            raise UnknownNameError(f"no phase named {name!r}; valid: {[p.value for p in PHASES]}")
        name = Phase(name)
        with self._lock:
            nxt = self._allowed_next(f"run {name}")
            if name != nxt:
                raise StateError(f"cannot run {name} in state {self.state.value}: the next phase is {nxt}")
            self._start([name], "step")
        return self.snapshot()

    def run(self) -> TaskStatus:
        """Start every remaining phase, one after another, up to DONE."""
        with self._lock:
            nxt = self._allowed_next("run the task")
            seq = phase_sequence(nxt)
            self._start(list(seq[seq.index(nxt):]), "run")
        return self.snapshot()

    def set_holds(self, after_perceive: bool | None = None, before_insert: bool | None = None) -> TaskStatus:
        """Where a run waits for the operator (any time; nothing moves): each hold given is
        set, a hold left None keeps its value."""
        with self._lock:
            change = {k: bool(v) for k, v in (("after_perceive", after_perceive), ("before_insert", before_insert))
                      if v is not None}
            self.holds = self.holds.model_copy(update=change)
            self.log.record("event", "holds", self.holds.model_dump(), run_id=self.log_run_id)
        return self.snapshot()

    def decide(self, approve: bool, reason: str = "") -> TaskStatus:
        """The operator's answer to the current hold, with its reason: go on, or stop the run."""
        with self._lock:
            if self.hold is None:
                raise StateError(f"nothing is on hold (state {self.state.value})")
            self._decision = ("approve" if approve else "refuse", str(reason or "").strip())
            self._decided.set()
        self.wait_decided()
        return self.snapshot()

    def wait_decided(self, timeout_s: float = 2.0) -> None:
        """Until the worker has taken the decision in (the hold is cleared)."""
        self._until(lambda: self.hold is None, timeout_s)

    def _approve_starts(self, point: str, details: dict) -> dict:
        """What Approve at ``point`` starts and how long it takes (the verified motion's
        duration before INSERT; after PERCEIVE the run history's mean of the phases up to
        the next hold)."""
        rest = [str(getattr(p, "value", p)) for p in (self._remaining or [])]
        if point == "before INSERT":
            after = [p for p in rest if p != "INSERT"]
            return {"approve_starts": "INSERT: the arm carries the dam into the man-way along this verified path"
                                      + (f", then {', '.join(after)}" if after else ""),
                    "approve_duration_s": details.get("duration_s")}
        nxt = [p for p in rest if p != "PERCEIVE"]
        if self.holds.before_insert and "INSERT" in nxt:
            nxt = nxt[:nxt.index("INSERT")]
            until = "up to the hold before INSERT"
        else:
            until = "to the end of the task"
        times: dict[str, list[float]] = {}
        for r in self.log.rows(kind="result", limit=100_000):
            if r.name in nxt and "wall_s" in r.payload and r.payload.get("ok", True):
                times.setdefault(r.name, []).append(r.payload["wall_s"])
        known = all(p in times for p in nxt)
        words = {"PLAN_BASE": "the base's stand is planned", "NAVIGATE": "the base drives there",
                 "PICK": "the arm picks the dam", "INSERT": "carries it into the man-way", "ATTACH": "attaches it",
                 "RETRACT": "and retracts home"}
        what = ", ".join(words.get(p, p) for p in nxt)
        return {"approve_starts": f"{', '.join(nxt)} ({until}): {what}" if nxt else "nothing more",
                "approve_duration_s": round(sum(sum(v) / len(v) for v in times.values()), 1) if known and nxt else None}

    def _hold_enabled(self, point: str) -> bool:
        return self.holds.before_insert if point == "before INSERT" else self.holds.after_perceive

    def _wait_for_operator(self, point: str, summary: str, details: dict, cancel: threading.Event) -> bool:
        """In the worker: hold at ``point`` (state HOLD); True to go on, False when refused or
        cancelled (the run is then stopped)."""
        with self._lock:
            if cancel.is_set():
                return False
            self._decided.clear()
            self._decision = None
            details = {k: v for k, v in {**details, **self._approve_starts(point, details)}.items() if v is not None}
            shown = {k: v for k, v in details.items() if k != "trajectory_q"}
            self.hold = Hold(point=point, summary=summary, details=details, since=time.time())
            self.log.record("event", "hold", {"point": point, "summary": summary, "shown": shown},
                            run_id=self.log_run_id)
            self._on_event({"type": "hold", "point": point, "summary": summary})
            back_to = self.state
            self._set_state(TaskState.HOLD, f"waiting for the operator {point}", T.HOLD)
        t0 = time.perf_counter()
        while not self._decided.wait(0.05):
            if cancel.is_set():
                with self._lock:
                    self.hold = None
                    self._held_s += time.perf_counter() - t0
                    self._changed.notify_all()
                return False
        with self._lock:
            self._held_s += time.perf_counter() - t0
            (decision, reason), self.hold = self._decision, None
            self._changed.notify_all()
            self.log.record("event", "decision", {"point": point, "decision": decision, "reason": reason,
                                                  "shown": shown}, run_id=self.log_run_id)
            self._on_event({"type": "decision", "point": point, "decision": decision, "reason": reason})
            if cancel.is_set():
                return False
            if decision != "approve":
                cancel.set()
                self.fault_reason = f"{OPERATOR}: refused {point}" + (f" ({reason})" if reason else "")
                self._interrupt("operator", self.fault_reason, finished=False)
                self._set_state(TaskState.STOPPED, self.fault_reason, T.REFUSE)
                self._plan_offers_async()
                return False
            self._set_state(back_to, f"approved {point}", T.APPROVE, held_from=back_to)
        return True

    def _interrupt(self, cause: str, reason: str, finished: bool | None = None, busy: bool | None = None) -> None:
        """Record where the run stopped (under the lock). A stop of a stopped run, or of a
        recovery, keeps the first record; a stop between phases records the next ones.
        ``busy``: whether a phase sequence was running when the stop came (default: now; an
        e-stop passes what :meth:`stop_now` saw, as the cancelled worker may already be gone
        and a whole run would otherwise be recorded as one step)."""
        if self.interrupted is not None and self.state in (*REST, TaskState.RECOVERY):
            self.interrupted = {**self.interrupted, "cause": self.interrupted["cause"]}
            return
        if self.phase is None or self.state in (TaskState.IDLE, TaskState.DONE):
            return
        done = self._phase_done if finished is None else finished
        if (self.busy if busy is None else busy) or self.state == TaskState.HOLD:
            rest = list(self._remaining)
            if done and rest and rest[0] == self.phase:
                rest = rest[1:]
        else:  # between steps: the next phase
            seq = phase_sequence(self.phase)
            i = seq.index(self.phase)
            rest = [seq[i + 1]] if done and i + 1 < len(seq) else ([] if done else [self.phase])
        self.interrupted = {"phase": self.phase, "finished": bool(done), "cause": cause, "reason": reason,
                            "remaining": rest, "mode": self._mode, "at": time.time()}

    def abort(self) -> TaskStatus:
        with self._lock:
            if not self.busy:
                raise StateError(f"cannot abort in state {self.state.value}: no phase is running")
            self._cancel.set()
            with self.sim.access():
                self.sim.halt()
            what = "the recovery" if self.state == TaskState.RECOVERY else self.phase
            self.fault_reason = f"{OPERATOR}: aborted during {what}"
            self._interrupt("operator", self.fault_reason, finished=False if self.state == TaskState.HOLD else None)
            self._set_state(TaskState.STOPPED, self.fault_reason, T.ABORT)
            self._plan_offers_async()
            return self._status(None)

    def halt(self, reason: str) -> None:
        """Halt motion now (no latch); a running phase goes to FAULT with ``reason``."""
        with self._lock:
            if self.busy:
                self._cancel.set()
                self.fault_reason = f"{self.state.value}: {reason}"
                with self.sim.access():
                    self.sim.halt()
                self._interrupt("link", self.fault_reason, finished=False)
                self._set_state(TaskState.FAULT, self.fault_reason, T.FAULT)
                self._plan_offers_async()
            else:
                with self.sim.access():
                    self.sim.halt()

    def stop_now(self, t_received: float) -> None:
        """The stop itself, never waiting: applied at once if the twin is free, else by the
        simulation before its next physics step; running phases are cancelled."""
        self._busy_at_stop = self.busy  # the worker winds down at once: where it was is read now
        self.sim.request_stop(t_received, wait=False)
        self._cancel.set()

    def record_stop(self) -> dict:
        """After :meth:`stop_now` (from a thread, it may wait): ESTOP, logged; the stop's
        ``latency_ms`` and ``steps_after``."""
        stop = self.sim.stop_applied()
        with self._lock:
            if self.state != TaskState.ESTOP:
                busy = self.busy or self._busy_at_stop
                self._busy_at_stop = False
                where = self.phase if busy or self.state == TaskState.HOLD else self.state.value
                self._interrupt("e-stop", f"e-stop during {where}",
                                finished=False if self.state == TaskState.HOLD else None, busy=busy)
                self.fault_reason = f"e-stop during {where}"
                self._set_state(TaskState.ESTOP, "e-stop", T.ESTOP)
        return stop

    def reset(self) -> TaskStatus:
        """From ESTOP: release the latch (STOPPED when a run was interrupted or the robot is
        not at rest safely, else IDLE). From anywhere else: end the run (IDLE), refused
        while the arm is in the man-way or holds the dam. Never moves anything."""
        with self._lock:
            if self.busy and self._cancel.is_set():  # a stopped phase winding down
                self._worker.join(timeout=2.0)
            self._refuse_if_busy("reset")
        sit = self.recovery.situation(self.compartment_w())
        with self._lock:
            self._refuse_if_busy("reset")
            why = reset_refusal(sit)
            if self.state == TaskState.ESTOP:
                with self.sim.access() as twin:
                    self.sim.set_base_deadline(None)
                    self.sim.release_line()  # the stop line's latch too (its stops applied so far)
                    if twin.stopped:
                        twin.release_stop()
                    self.sim.clear_alarm()
                if self.interrupted is not None or why:
                    if self.interrupted is None:
                        self.interrupted = {"phase": None, "finished": True, "cause": "e-stop", "reason": "e-stop",
                                            "remaining": [], "mode": self._mode, "at": time.time()}
                    self.fault_reason = f"{self.fault_reason or 'e-stop'}; the stop is released, nothing moves"
                    self._set_state(TaskState.STOPPED, self.fault_reason, T.RESET)
                    self._plan_offers_async()
                    return self._status(None)
            elif why:
                raise StateError(f"cannot reset: {why}")
            with self.sim.access() as twin:
                self.sim.set_base_deadline(None)
                if twin.stopped:
                    twin.release_stop()
                else:
                    self.sim.halt()
                self.sim.clear_alarm()
            self._end_run()
            self.unacknowledged_restart = None
            self._set_state(TaskState.IDLE, "reset", T.RESET)  # the console's, under no run
            return self._status(None)

    def _end_run(self) -> None:
        self.results, self.fault_reason, self.phase_started, self.run_id = {}, None, None, None
        self.phase, self.interrupted, self.scratch, self.recovered = None, None, {}, []
        self._run_open = False
        self._offer_gen += 1
        self.offers = {"planning": False, "offers": None, "at": None}
        self.motion.trail.clear()

    @contextmanager
    def manual(self, what: str) -> Iterator[None]:
        """A manual command ``what``'s checks (:meth:`require_manual`) and its verification and
        start, as one: while the block runs no run, step or recovery can start (their
        refusal names it), so a run cannot begin between the check and the motion."""
        with self._lock:
            self.require_manual(what)
            self._manual = what
        try:
            yield
        finally:
            with self._lock:
                self._manual = None

    def require_manual(self, what: str) -> None:
        """Raise StateError unless manual commands are allowed now: not busy, no controller
        driving the robot, not e-stopped, no unacknowledged restart (the checks Reset makes
        of the state; what ends a run or lets go of the dam also checks where the robot is)."""
        with self._lock:
            self._refuse_if_busy(what)
            if self.motion.occupied_by is not None:
                raise StateError(f"cannot {what}: the robot is busy {self.motion.occupied_by}")
            if self.state == TaskState.ESTOP:
                raise StateError(f"cannot {what}: the console is e-stopped; reset first")
            if self.unacknowledged_restart is not None:
                raise StateError(f"cannot {what}: the console restarted after the service stopped in "
                                 f"{self.unacknowledged_restart}, so where the robot stands is not known; "
                                 "acknowledge with a reset first")

    def scene_reset(self, apply: Callable[[], dict], new_trial: bool = False) -> dict:
        """Run ``apply`` (which resets the twin) and go to IDLE; not while busy or e-stopped,
        and, as Reset, not while the arm is in the man-way or holds the dam (an interrupted
        run is ended only with the robot out and the dam put down). ``new_trial``: the
        evaluation campaign's next trial, which replaces the whole simulated scene, robot
        and dam included, so where the arm was does not matter (never offered over REST)."""
        with self._lock:
            self.require_manual("reset the scene")
            why = None if new_trial else reset_refusal(self.recovery.situation(self.compartment_w()))
            if why:
                raise StateError(f"cannot reset the scene: {why}")
            out = apply()
            self.seated = ()  # the twin's reset parks its slots: nothing is in place any more
            self._ways_in = {}
            self._end_run()
            self._set_state(TaskState.IDLE, "scene reset", T.SCENE_RESET)
            return out

    def hand_over_segment(self) -> TaskStatus:
        """The segment this run locked handed to its slot and the next one on the rack
        (:meth:`twin.twin.Twin.hand_over_segment`); nothing moves. Only from DONE (ATTACH
        locked it, RETRACT took the arm home), not busy. The segment as ATTACH knew it (its
        ``seated``) joins :attr:`seated`, so every later verification of this console (the
        next PICK's, INSERT's passage, the recoveries, until a scene reset) accounts for it.
        The finished run keeps its outcome; the next segment's run opens at once with this
        man-way's PERCEIVE, PLAN_BASE and NAVIGATE results (one look and one stand per
        man-way, server/task/procedure.py), in state NAVIGATE: its next phase is PICK.
        StateError with the reason otherwise, nothing changed."""
        what = "hand the segment to its slot"
        at_manway = (Phase.PERCEIVE, Phase.PLAN_BASE, Phase.NAVIGATE)
        with self._lock:
            self._refuse_if_busy(what)
            if self.state != TaskState.DONE:
                raise StateError(f"cannot {what} in state {self.state.value}: expected DONE (the segment locked on "
                                 "its seat, the arm retracted home)")
            seg = getattr(self.results.get(Phase.ATTACH), "seated", None)
            if seg is None:
                raise StateError(f"cannot {what}: this run's ATTACH recorded no segment it locked")
            missing = [p.value for p in at_manway if p not in self.results]
            if missing:
                raise StateError(f"cannot {what}: this run has no {', '.join(missing)} result for the next segment "
                                 "to go on from")
            if any(s.slot == seg.slot for s in self.seated):
                raise StateError(f"cannot {what}: slot {seg.slot} already holds a segment; expected an empty one")
            with self.sim.access() as twin:
                try:
                    self.motion.require_idle(twin)
                except StateError as e:
                    raise StateError(f"cannot {what}: {e}") from None
                off = float(np.max(np.abs(twin.state().q - twin.keyframe_arm_q("home"))))
                if off > HOME_TOL_RAD:  # the next segment appears on the rack: the arm must be clear of it
                    raise StateError(f"cannot {what}: the arm is {np.degrees(off):.1f} deg from home (a joint); "
                                     "expected it home, where RETRACT leaves it")
                truth_c, truth_q = twin.hand_over_segment(seg.slot)  # refuses (nothing changed) unless locked, released
            self.seated = (*self.seated, seg)
            way = self._way_in_of_run()
            if way is not None:
                self._ways_in[seg.slot] = way
            x, y, z = seg.center_c
            payload = {"slot": seg.slot, "seat": seg.seat, "center_x_m": x, "center_y_m": y, "center_z_m": z,
                       "source": seg.source, "run": self.run_id,
                       "error_vs_twin_m": float(np.linalg.norm(np.asarray(seg.center_c) - truth_c)),
                       "error_vs_twin_deg": _box_angle_deg(seg.quat_c, truth_q)}
            self.log.record("event", "segment_seated", payload, run_id=self.log_run_id)
            self._on_event({"type": "event", "name": "segment_seated", **payload})
            # the next segment's run: this man-way's measurements, nothing of the last segment's
            done_run, keep = self.run_id, {p: self.results[p] for p in at_manway}
            self.run_id = self._next_run
            self._next_run += 1
            self._run_open = True
            self.results, self.recovered, self.interrupted, self.fault_reason = keep, [], None, None
            self.scratch = {k: v for k, v in self.scratch.items() if k == "localisations"}
            self.motion.trail.clear()
            from manway.twin.site import site_record

            self.log.record("event", "site", site_record(self.sim.twin.site), run_id=self.run_id)
            self.log.record("event", "next_segment", {"segment": len(self.seated), "after_run": done_run,
                                                      "kept": [p.value for p in at_manway]}, run_id=self.run_id)
            self.phase, self._phase_done, self._remaining = Phase.NAVIGATE, True, []
            self._set_state(TaskState.NAVIGATE, f"segment {len(self.seated) + 1} on the rack", T.NEXT_SEGMENT)
        return self.snapshot()

    def _way_in_of_run(self) -> dict | None:
        """The way this run's segment went in (under the lock), for its removal: INSERT's
        verified joint path, where ATTACH let go of it, PICK's plan (its legs), the seat's
        slot; None without an INSERT path of this run."""
        att = self.results.get(Phase.ATTACH)
        seg = getattr(att, "seated", None)
        plan = self.scratch.get("insert_plan")
        ins = self.results.get(Phase.INSERT)
        path = plan[0].qs if plan is not None else (None if ins is None else np.array(ins.trajectory_q))
        if seg is None or path is None or len(path) < 2:
            return None
        pick = self.scratch.get("pick_plan")
        legs = None if pick is None else {k: (np.asarray(getattr(pick, k).qs, float), float(getattr(pick, k).margin_m))
                                          for k in ("approach", "descend", "lift", "carry")}
        lock_q = self.scratch.get("attach_q")
        margin = plan[0].margin_m if plan is not None else self.motion.margin_m
        return {"slot": seg.slot, "insert_q": np.asarray(path, float), "insert_margin_m": float(margin),
                "lock_q": np.asarray(path[-1] if lock_q is None else lock_q, float), "pick": legs,
                "run": self.run_id}

    def remove(self) -> TaskStatus:
        """Start the removal of the last segment in (last in, first out): REACH, DETACH,
        EXTRACT, PLACE, as a run of its own with this man-way's PERCEIVE, PLAN_BASE and
        NAVIGATE results. Only from DONE, not busy, the arm home: the segment this run locked
        (still on its seat), else the last one handed to its slot, taken back onto its seat
        first (:meth:`twin.twin.Twin.take_back_segment`; the dam body must lie free on its
        stand) and out of :attr:`seated`. Each needs the way it went in (its run's INSERT
        path and PICK plan), which this console keeps until a scene reset or a restart.
        StateError with the reason otherwise, nothing changed."""
        what = "remove a segment"
        at_manway = (Phase.PERCEIVE, Phase.PLAN_BASE, Phase.NAVIGATE)
        missing_handlers = [p.value for p in REMOVAL_PHASES if p not in self.handlers]
        with self._lock:
            self._refuse_if_busy(what)
            if missing_handlers:
                raise StateError(f"cannot {what}: no handler for {', '.join(missing_handlers)}")
            if self.state != TaskState.DONE:
                raise StateError(f"cannot {what} in state {self.state.value}: expected DONE (a segment locked on "
                                 "its seat, the arm home)")
            if self.motion.occupied_by is not None:
                raise StateError(f"cannot {what}: the robot is busy {self.motion.occupied_by}")
            missing = [p.value for p in at_manway if p not in self.results]
            if missing:
                raise StateError(f"cannot {what}: this run has no {', '.join(missing)} result to go on from")
            with self.sim.access() as twin:
                dam = twin.dam_state()
                off = float(np.max(np.abs(twin.state().q - twin.keyframe_arm_q("home"))))
            if off > HOME_TOL_RAD:
                raise StateError(f"cannot {what}: the arm is {np.degrees(off):.1f} deg from home (a joint); "
                                 "expected it home")
            took_back = None
            if dam == "attached":
                way = self._way_in_of_run()
                if way is None:
                    raise StateError(f"cannot {what}: this run locked no segment it knows the way in of (its INSERT "
                                     "path and ATTACH)")
            elif dam == "on_stand" and self.seated:
                seg = self.seated[-1]
                way = self._ways_in.get(seg.slot)
                if way is None:
                    raise StateError(f"cannot {what}: the way segment {seg.slot + 1} went in (slot {seg.slot}) is not "
                                     "known to this console (lost in a restart); it cannot be taken out by its path")
                with self.sim.access() as twin:
                    try:
                        twin.take_back_segment(seg.slot)
                    except (StateError, ValueError) as e:
                        raise StateError(f"cannot {what}: {e}") from None
                took_back = seg
                self.seated = self.seated[:-1]
                self._ways_in.pop(seg.slot, None)
            else:
                raise StateError(f"cannot {what}: no segment is locked on a seat (the dam is {dam}; "
                                 f"{len(self.seated)} handed to their slots)")
            done_run, keep = self.run_id, {p: self.results[p] for p in at_manway}
            self.run_id = self._next_run
            self._next_run += 1
            self._run_open = True
            self.results, self.recovered, self.interrupted, self.fault_reason = keep, [], None, None
            self.scratch = {**{k: v for k, v in self.scratch.items() if k == "localisations"}, "way_in": way}
            self.motion.trail.clear()
            from manway.twin.site import site_record

            self.log.record("event", "site", site_record(self.sim.twin.site), run_id=self.run_id)
            self.log.record("event", "removal", {"slot": way["slot"], "after_run": done_run,
                                                 "installed_in_run": way["run"],
                                                 "taken_back_from_slot": None if took_back is None else took_back.slot,
                                                 "kept": [p.value for p in at_manway]}, run_id=self.run_id)
            self._start(list(REMOVAL_PHASES), "run")
        return self.snapshot()

    def restore_seated(self, segments: list[tuple[dict, tuple, tuple]]) -> TaskStatus:
        """The segments a job had put in place, back after a restart of the service: each
        ``(seated, center_c, quat_c)`` (the segment as ATTACH knew it, a
        :class:`twin.plant_model.SeatedSegment`'s fields, and where the simulated plant held
        it, in C) placed in its slot of the twin (a restarted simulation has lost it; the
        real plant keeps it) and joins :attr:`seated`. Only from IDLE, not busy, each slot
        empty; StateError or InvalidInputError with the reason, nothing changed."""
        from manway.twin.plant_model import SeatedSegment

        what = "put the job's segments back in place"
        with self._lock:
            self._refuse_if_busy(what)
            if self.state != TaskState.IDLE:
                raise StateError(f"cannot {what} in state {self.state.value}: expected IDLE")
            segs = [(SeatedSegment.model_validate(s), c_, q_) for s, c_, q_ in segments]
            slots = [s.slot for s, _, _ in segs]
            taken = {s.slot for s in self.seated}
            if taken & set(slots) or len(set(slots)) != len(slots):
                raise StateError(f"cannot {what}: slot(s) {sorted(taken & set(slots)) or slots} already taken")
            with self.sim.access() as twin:
                held = [k for k in slots if k in twin.seated_slots()]
                if held:
                    raise StateError(f"cannot {what}: the twin's slot(s) {held} hold a segment already")
                import mujoco

                for seg, centre, quat in segs:
                    twin.place_segment(seg.slot, centre, quat)
                mujoco.mj_forward(twin.model, twin.data)
                twin.checker.sync(twin.model, twin.data)
            self.seated = (*self.seated, *(s for s, _, _ in segs))
            self.log.record("event", "segments_restored", {"slots": slots}, run_id=self.log_run_id)
        return self.snapshot()

    def wait_settled(self, timeout_s: float) -> bool:
        """Wait until the worker has finished or the run waits on a hold (a new one, not
        one the operator has just answered); True when either happened in time."""
        return self._until(lambda: not self.busy or (self.hold is not None and not self._decided.is_set()),
                           timeout_s)

    def wait(self, timeout_s: float) -> bool:
        """Wait for the worker to finish; True when it did."""
        w = self._worker
        if w is not None:
            w.join(timeout=timeout_s)
        return not self.busy

    # --- recovery -----------------------------------------------------------------------
    def _plan_offers_async(self) -> None:
        """Check the recoveries in the background (under the lock): the worker may still
        be winding down, and verification takes a moment."""
        self._offer_gen += 1
        gen = self._offer_gen
        self.offers = {"planning": True, "offers": self.offers.get("offers"), "at": None}
        threading.Thread(target=self._plan_offers, args=(gen,), name="manway-recovery-offers", daemon=True).start()

    def _plan_offers(self, gen: int) -> None:
        w = self._worker
        if w is not None and w is not threading.current_thread():
            w.join(timeout=10.0)
        with self._lock:
            interrupted, results, scratch = self.interrupted, dict(self.results), self.scratch
        comp = self.compartment_w()
        try:
            offers = self.recovery.offers(interrupted, results, scratch, comp)
        except Exception as e:  # noqa: BLE001 - shown to the operator, never fatal
            offers = [{"action": a, "label": a, "available": False, "why": f"could not be checked: {e}",
                       "detail": None} for a in ("resume", "retract", "put_back")]
        sit = self.recovery.situation(comp)
        with self._lock:
            if gen == self._offer_gen:
                self.offers = {"planning": False, "offers": offers, "at": time.time(), "q": sit["q"],
                               "dam": sit["dam"]}
                self._changed.notify_all()

    def _refresh_offers_if_stale(self, sit: dict) -> None:
        """Plan the offers again when the robot moved since they were checked (manual
        commands in STOPPED or FAULT), under the lock."""
        o = self.offers
        if self.busy or o["planning"] or o.get("offers") is None or self.state not in REST:
            return
        moved = max(abs(a - b) for a, b in zip(o.get("q") or sit["q"], sit["q"], strict=True)) > 0.01
        if moved or o.get("dam") != sit["dam"]:
            self._plan_offers_async()

    def wait_offers(self, timeout_s: float = 30.0) -> list[dict] | None:
        """Until the recoveries are checked (tests, campaigns); the offers."""
        self._until(lambda: not self.offers["planning"], timeout_s)
        return self.offers.get("offers")

    def recover(self, action: str) -> TaskStatus:
        """Run one of the offered recoveries (checked again now): ``resume``, ``retract`` or
        ``put_back``. Only from STOPPED or FAULT, not while busy; StateError with the reason
        when it does not fit."""
        actions = ("resume", "retract", "put_back")
        if action not in actions:
            raise UnknownNameError(f"no recovery named {action!r}; valid: {list(actions)}")
        with self._lock:
            self._refuse_if_busy(f"{action}")
            if self.state == TaskState.ESTOP:
                raise StateError("cannot recover while e-stopped: Reset releases the stop first (nothing moves)")
            if self.state not in (TaskState.STOPPED, TaskState.FAULT):
                raise StateError(f"nothing to recover from in state {self.state.value}")
            interrupted, results, scratch = self.interrupted, dict(self.results), self.scratch
        offers = {o["action"]: o for o in self.recovery.offers(interrupted, results, scratch, self.compartment_w())}
        offer = offers[action]
        with self._lock:
            self._refuse_if_busy(action)
            if self.state not in (TaskState.STOPPED, TaskState.FAULT):
                raise StateError(f"nothing to recover from in state {self.state.value}")
            if not offer["available"]:
                raise StateError(f"cannot {offer['label'].lower()}: {offer['why']}")
            self.log.record("event", "recovery", {"action": action, "detail": offer.get("detail"),
                                                  "phases": offer.get("phases")}, run_id=self.log_run_id)
            self._on_event({"type": "recovery", "action": action, "label": offer["label"]})
            with self.sim.access():
                self.sim.clear_alarm()  # the operator has seen why it stopped and chosen the way on
            self.fault_reason = None
            self._offer_gen += 1
            self.offers = {"planning": False, "offers": None, "at": None}
            if action == "resume":
                self._start([Phase(p) for p in offer["phases"]], (self.interrupted or {}).get("mode", "run"),
                            resume=True)
            else:
                self._cancel = threading.Event()
                self._spawn(self._work_recovery, (action, offer, self._cancel), "manway-recovery")
                self._set_state(TaskState.RECOVERY, offer["label"], T.RECOVER)
                self.phase_started = time.time()
                self._worker.start()
        return self.snapshot()

    def _work_recovery(self, action: str, offer: dict, cancel: threading.Event) -> None:
        ctx = PhaseContext(self.sim, self.motion, dict(self.results), cancel, self._emit, self.extras, self.guard,
                           scratch=self.scratch, run_id=self.run_id, seated=self.seated)
        plant = self.motion.plant_model(self.compartment_w())
        used = {"plant_model_id": plant.id, "verify_margin_m": self.motion.margin_m}
        t0 = time.perf_counter()
        try:
            out = self.recovery.retract(ctx) if action == "retract" else self.recovery.put_back(ctx)
        except Exception as e:  # noqa: BLE001 - a failed recovery is a FAULT with its reason
            with self._lock:
                if cancel.is_set():
                    return
                cancel.set()
                with self.sim.access():
                    self.sim.halt()
                self.fault_reason = f"recovery ({offer['label'].lower()}) failed: {e}"
                self.recovered.append(RecoveryDone(action=action, ok=False, error=str(e), t=time.time(), **used))
                self.log.record("event", "recovery_result", {"action": action, "ok": False, "error": str(e), **used},
                                run_id=self.log_run_id)
                self._set_state(TaskState.FAULT, self.fault_reason, T.RECOVERED)
                self._plan_offers_async()
            return
        with self._lock:
            if cancel.is_set():
                return
            rec = RecoveryDone(action=action, ok=True, legs=out.get("legs"), duration_s=out.get("duration_s"),
                               min_clearance_m=out.get("min_clearance_m"), dam_state=out.get("dam_state"),
                               wall_s=time.perf_counter() - t0, t=time.time(), **used)
            self.recovered.append(rec)
            self.log.record("event", "recovery_result", rec.model_dump(mode="json"), run_id=self.log_run_id)
            self.motion.trail.clear()  # home: the way back starts here now
            cause = (self.interrupted or {}).get("reason") or "stopped"
            done = {"retract": "the arm retracted home", "put_back": "the dam put back on its stand, the arm home"}
            self.fault_reason = f"{cause}; then {done[action]}"
            self._set_state(TaskState.STOPPED, self.fault_reason, T.RECOVERED)
            self._plan_offers_async()

    # --- the worker ---------------------------------------------------------------------
    def _work(self, phases: list[Phase], cancel: threading.Event, resume: bool = False) -> None:
        for k, name in enumerate(phases):
            handler = self.handlers[name]
            if name == Phase.INSERT and self.holds.before_insert and \
                    "before INSERT" not in getattr(handler, "holds_inside", ()):
                pick = self.results.get(Phase.PICK)
                summary = f"PICK done (dam {getattr(pick, 'dam_state', '?')}); approve to run the insertion"
                with self._lock:
                    self.phase, self._phase_done, self._remaining = name, False, list(phases[k:])
                if not self._wait_for_operator("before INSERT", summary, {}, cancel):
                    return
            with self._lock:
                if cancel.is_set():
                    return
                again = resume and k == 0
                if k > 0:
                    self.phase, self._phase_done, self._remaining = name, False, list(phases[k:])
                    self._set_state(TaskState(name), None, T.ADVANCE)
                    self.phase_started = time.time()
                if not again:
                    self.motion.trail.clear()  # a phase afresh: the way back is its own path
                self._held_s = 0.0

                def hold(point, summary, details, _c=cancel):
                    return self._wait_for_operator(point, summary, details, _c) if self._hold_enabled(point) else True
                ctx = PhaseContext(self.sim, self.motion, dict(self.results), cancel, self._emit, self.extras,
                                   self.guard, scratch=self.scratch, hold=hold, resumed=again, run_id=self.run_id,
                                   seated=self.seated)
                per = self.results.get(Phase.PERCEIVE)
                used = self.motion.plant_model(None if per is None else per.compartment_w.array())
                used = {"plant_model_id": used.id, "plant_model_source": used.source,
                        "verify_margin_m": self.motion.margin_m}
            t0 = time.perf_counter()
            try:
                result = handler(ctx)
                if not isinstance(result, RESULT_TYPES[name]):
                    raise TypeError(f"phase {name} returned {type(result).__name__}, not {RESULT_TYPES[name].__name__}")
            except Exception as e:  # every failure of a phase is a FAULT with its reason
                with self._lock:
                    if cancel.is_set():
                        return  # e-stop, abort or a refusal has already set the state
                    cancel.set()
                    with self.sim.access():
                        stopped = self.sim.stop_pending
                        self.sim.halt()
                    if stopped:  # an e-stop landed before its request reached the machine: not a fault
                        self.fault_reason = f"e-stop during {name}"
                        self._interrupt("e-stop", self.fault_reason, finished=False)
                        self._set_state(TaskState.ESTOP, "e-stop", T.ESTOP)
                        return
                    self.fault_reason = f"{name}: {e}"
                    self.log.record("result", name, {"ok": False, "error": str(e), "type": type(e).__name__,
                                                     "wall_s": time.perf_counter() - t0 - self._held_s, **used},
                                    run_id=self.log_run_id)
                    self._interrupt("fault", self.fault_reason, finished=False)
                    self._set_state(TaskState.FAULT, self.fault_reason, T.FAULT)
                    self._plan_offers_async()
                return
            with self._lock:
                if cancel.is_set():
                    return
                update = {"wall_s": time.perf_counter() - t0 - self._held_s, **used}
                if again:
                    why = (self.interrupted or {}).get("reason")
                    update["resumed"] = (result.resumed or Resumed()).model_copy(update={"after": why})
                result = result.model_copy(update=update)
                self.results[name] = result
                self._phase_done = True
                self.interrupted = None  # a phase finished: the run is on its way again
                self.log.record("result", name, {"ok": True, **result.model_dump(mode="json")},
                                run_id=self.log_run_id)
                self._on_event({"type": "result", "phase": name, "ok": True, "wall_s": result.wall_s})
                if name in (PHASES[-1], REMOVAL_PHASES[-1]):
                    self._set_state(TaskState.DONE, None, T.DONE)
            if name == Phase.PERCEIVE and k + 1 < len(phases) and self.holds.after_perceive:
                if not self._wait_for_operator("after PERCEIVE", *_perceive_hold(result), cancel):
                    return

    def _emit(self, name: str, **payload) -> None:
        self.log.record("event", name, payload, run_id=self.log_run_id)
        self._on_event({"type": "event", "name": name, **payload})


def _box_angle_deg(qa, qb) -> float:
    """The angle [deg] between two orientations (wxyz) of a box, the same box turned 180 deg
    about any of its axes counted as the same."""
    from manway.twin.transforms import quat_to_mat, rotation_angle_deg

    a, b = quat_to_mat(np.asarray(qa, float)), quat_to_mat(np.asarray(qb, float))
    return min(rotation_angle_deg(a @ np.diag(f), b) for f in ((1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1)))


def _perceive_hold(result) -> tuple[str, dict]:
    """What the operator decides on after PERCEIVE (a :class:`PerceiveResult`): the pose
    (m, deg) and the fit against its thresholds."""
    try:
        from manway.perception.estimator import MAX_RMSE_M, MIN_FITNESS
    except ImportError:  # perception not installed: a phase table without it
        MAX_RMSE_M, MIN_FITNESS = None, None  # noqa: N806
    p = getattr(result, "compartment_w", None)
    if p is None:
        return "PERCEIVE done", {}
    from manway.twin import constants as c

    fit, rmse = result.fitness, result.rmse_m
    nx, ny, nyaw = c.COMPARTMENT_NOMINAL_W
    dyaw = (p.yaw_deg - math.degrees(nyaw) + 180.0) % 360.0 - 180.0
    details = {"x_m": p.x_m, "y_m": p.y_m, "yaw_deg": p.yaw_deg, "fitness": fit, "min_fitness": MIN_FITNESS,
               "rmse_m": rmse, "max_rmse_m": MAX_RMSE_M, "method": result.method, "frames": result.frames,
               "fused_frames": result.fused_frames,
               "nominal_x_m": nx, "nominal_y_m": ny, "nominal_yaw_deg": math.degrees(nyaw),
               "deviation_m": math.hypot(p.x_m - nx, p.y_m - ny), "deviation_deg": dyaw,
               "limit_m": float(c.COMPARTMENT_JITTER[0]), "limit_deg": math.degrees(c.COMPARTMENT_JITTER[2])}
    ok = fit is not None and MIN_FITNESS is not None and fit >= MIN_FITNESS
    summary = (f"compartment at x {p.x_m:.3f} m, y {p.y_m:.3f} m, yaw {p.yaw_deg:.1f} deg (W); fitness "
               f"{'n/a' if fit is None else round(fit, 3)} ({'ok' if ok else 'low'}, needs >= {MIN_FITNESS})")
    return summary, details
