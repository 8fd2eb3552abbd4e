"""The job runner: a procedure (server/task/procedure.py) run on the task machine.

The runner drives the machine through its commands only, and follows it through the events
it announces (:meth:`TaskMachine.add_listener`):

- it starts the machine's run for the job's first segment (``run``: the seven phases, the
  man-way's PERCEIVE, PLAN_BASE, NAVIGATE and the segment's PICK, INSERT, ATTACH, RETRACT);
  when that run is DONE it hands the segment over (``hand_over_segment``: the segment to its
  slot, the next one on the rack, a run opened with this man-way's measurements) and runs
  the next segment's PICK .. RETRACT, up to the last segment, which stays locked on its seat
  (the machine DONE, as the paper's task leaves it);
- each phase the machine starts, finishes or stops in moves the job's step for that phase
  and segment (:class:`JobProgress`): running, done, stopped (an operator's stop, a refused
  hold, an e-stop) or failed (a fault), with its reason. The machine's holds hold the job
  (a hold before INSERT marks that INSERT running: the job waits in it);
- a stop leaves the job stopped at its step; the machine's recoveries are the operator's
  (``/api/task/recover``), and the job goes on when the machine does. ``resume`` here is
  the machine's ``resume`` recovery where it is offered, or, from IDLE (the run reset, or
  the service restarted), the step's segment again from the man-way's measurements;
- every change of the progress is written to the run log (an ``event`` row ``job``, under
  no run: a job spans runs); a service that restarts mid-job reads it back, the step that
  was running stopped "interrupted", and offers the resume once the operator has
  acknowledged the restart (``reset``).

A removal (``remove``, or the second half of ``full``) takes the segments out last in,
first out: each segment's REACH, DETACH, EXTRACT, PLACE is one run of the machine
(:meth:`TaskMachine.remove`, from DONE: the segment locked on its seat, else the last one
handed to its slot taken back onto its seat). The removal's PERCEIVE, PLAN_BASE and
NAVIGATE at the man-way are the machine's measurements there, kept (the base has not
moved since the installation: the step is marked done with that reason), as the next
segments of an installation keep them. A ``remove`` job therefore starts where an
installation at the man-way left the machine (DONE); from IDLE (a reset, a restart: the
ways in are lost) it is refused in words, as is a resume of a removal's step from IDLE.

The job works at the site's job man-way (the machine's phases work there); another
man-way is refused in words.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from enum import StrEnum
from typing import Annotated, Literal

from pydantic import Field

from manway.server.task.models import ALL_PHASES, Frozen, Phase, TaskState
from manway.server.task.procedure import (
    AT_MANWAY,
    REMOVE_SEGMENT,
    JobKind,
    JobProgress,
    Procedure,
    StepState,
    build_procedure,
)
from manway.twin.errors import InvalidInputError, StateError
from manway.twin.plant_model import SeatedSegment
from manway.twin.records import n_array

LOG_NAME = "job"  # the run log's event rows of the job's progress


class JobState(StrEnum):
    NONE = "none"                # no job since this log began
    RUNNING = "running"          # the machine runs one of its steps
    HOLDING = "holding"          # ... and waits there for the operator's decision
    STOPPED = "stopped"          # at a step, after a stop or a fault: recover, then go on
    INTERRUPTED = "interrupted"  # the service stopped mid-job (read back after the restart)
    DONE = "done"
    CANCELLED = "cancelled"


class SegmentInPlace(Frozen):
    """A segment the job has put in place and handed to its slot (the plant holds it)."""

    manway: str
    segment: int = Field(ge=0)
    seated: SeatedSegment = Field(description="the segment as ATTACH knew it")
    plant_center_c: Annotated[tuple[float, float, float], n_array(3)] = Field(
        description="where the simulated plant (the twin) holds it, centre in C [m]: a restarted "
                    "simulation has lost it, the real plant would not, so the resume puts it back there")
    plant_quat_c: Annotated[tuple[float, float, float, float], n_array(4)] = Field(
        description="... its orientation in C (wxyz)")


class JobStatus(Frozen):
    """Where the job stands: its progress (each step's state, times, attempts, reason) and
    what the operator can do about it."""

    job_id: int = Field(ge=0, description="0: no job yet")
    state: JobState
    reason: str = Field("", description="why it stopped, was interrupted or cancelled")
    current: int | None = Field(None, description="the step running or to run next; None when done")
    stopped_at: int | None = Field(None, description="the step where the job stopped (stopped, interrupted)")
    segments_in_place: list[SegmentInPlace] = Field(default_factory=list)
    resume: Literal["recover", "restart_segment"] | None = Field(
        None, description="how POST /api/job/resume goes on: 'recover' (the machine's resume recovery), "
                          "'restart_segment' (the step's segment again from the man-way's measurements); "
                          "None: not now")
    resume_why_not: str | None = Field(None, description="why the resume is not offered now")
    progress: JobProgress | None = None
    started_s: float | None = None
    ended_s: float | None = None


class JobRunner:
    """Runs one job at a time on ``machine`` (a :class:`TaskMachine`)."""

    def __init__(self, machine, log, site_fn):
        self.machine, self.log, self._site = machine, log, site_fn
        # the machine's own lock: the machine tells its events under it, and the runner's
        # commands call the machine's under it, so one lock orders both (no lock-order inversion)
        self._lock = machine._lock
        self.progress: JobProgress | None = None
        self.job_id = 0
        self.state = JobState.NONE
        self.reason = ""
        self.segment: int | None = None  # the segment the machine's current run handles
        self.in_place: list[SegmentInPlace] = []
        self.started_s: float | None = None
        self.ended_s: float | None = None
        self._go = threading.Event()  # the machine's run is DONE: hand over and go on (the runner's thread)
        self._closed = False
        self._restore()
        machine.add_listener(self._on_event)
        self._thread = threading.Thread(target=self._loop, name="manway-job", daemon=True)
        self._thread.start()

    # --- the record ---------------------------------------------------------------------
    def _record(self) -> None:
        """The progress to the run log (under the lock): every step change."""
        self.log.record("event", LOG_NAME, {
            "job_id": self.job_id, "state": self.state.value, "reason": self.reason, "segment": self.segment,
            "in_place": [s.model_dump(mode="json") for s in self.in_place], "started_s": self.started_s,
            "ended_s": self.ended_s,
            "progress": None if self.progress is None else self.progress.model_dump(mode="json")})

    def _restore(self) -> None:
        """After a restart: the last job as the log has it; one that had not ended is
        interrupted at its recorded step (a running step stopped, "interrupted")."""
        row = self.log.last("event", LOG_NAME)
        if row is None:
            return
        p = row.payload
        try:
            self.job_id = int(p["job_id"])
            self.progress = None if p.get("progress") is None else JobProgress.model_validate(p["progress"])
            self.in_place = [SegmentInPlace.model_validate(s) for s in p.get("in_place") or []]
            self.state, self.reason = JobState(p["state"]), p.get("reason", "")
            self.segment, self.started_s, self.ended_s = p.get("segment"), p.get("started_s"), p.get("ended_s")
        except Exception as e:  # noqa: BLE001 - a record this version cannot read: no job, said once
            self.progress, self.state = None, JobState.NONE
            self.reason = f"the last job's record could not be read ({e})"
            return
        if self.state in (JobState.DONE, JobState.CANCELLED, JobState.NONE) or self.progress is None:
            return
        cur = self.progress.current
        when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime())
        self.reason = f"interrupted: the service stopped during the job (restarted at {when})"
        if cur is not None and self.progress.steps[cur].state == StepState.RUNNING:
            self.progress = self.progress.mark(cur, StepState.STOPPED, time.time(), self.reason)
        self.state = JobState.INTERRUPTED
        self._record()

    # --- queries ------------------------------------------------------------------------
    def status(self) -> JobStatus:
        with self._lock:
            how, why = self._resume_how()
            cur = None if self.progress is None else self.progress.current
            stopped = cur if self.state in (JobState.STOPPED, JobState.INTERRUPTED) else None
            return JobStatus(job_id=self.job_id, state=self.state, reason=self.reason, current=cur,
                             stopped_at=stopped, segments_in_place=list(self.in_place), resume=how,
                             resume_why_not=why, progress=self.progress, started_s=self.started_s,
                             ended_s=self.ended_s)

    def _resume_how(self) -> tuple[str | None, str | None]:
        if self.state not in (JobState.STOPPED, JobState.INTERRUPTED):
            return None, f"the job is {self.state.value}: nothing to resume"
        m = self.machine
        if m.busy:
            return None, "the machine is busy (a recovery runs): wait for it"
        if m.unacknowledged_restart is not None:
            return None, "the console restarted mid-task: acknowledge with a reset first (POST /api/task/reset)"
        st = m.state
        if st == TaskState.ESTOP:
            return None, "the console is e-stopped: release the stop first (POST /api/task/reset)"
        if st == TaskState.IDLE:
            if self._current_is_removal():
                return None, ("a removal's step goes on only within the machine's run (the segment's way in is "
                              "lost with a reset or a restart); the segments stay where they are")
            return "restart_segment", None
        if st in (TaskState.STOPPED, TaskState.FAULT):
            offer = next((o for o in (m.offers.get("offers") or []) if o["action"] == "resume"), None)
            if offer is None:
                return None, ("the recoveries are being checked" if m.offers.get("planning")
                              else "the machine offers no resume now")
            if not offer["available"]:
                return None, f"the machine cannot resume: {offer['why']} (recover otherwise, or reset)"
            return "recover", None
        if st == TaskState.DONE:
            return "recover", None  # the segment's run finished while the job was stopped: go on
        return None, f"the machine is in {st.value}"

    def _current_is_removal(self) -> bool:
        p = self.progress
        cur = None if p is None else p.current
        return cur is not None and p.procedure.steps[cur].removal

    # --- commands -----------------------------------------------------------------------
    def start(self, kind: str, manways: list[str] | None) -> JobStatus:
        """Start a ``kind`` job on ``manways`` (None: the site's job man-way): the machine's
        first run at once. Refused (nothing moves) while a job has not ended (cancel it
        first), for a man-way other than the site's job man-way, and unless the machine is
        IDLE with no segment in place (``install``, ``full``) or DONE with the segments an
        installation there put in place (``remove``: the last one locked on its seat)."""
        site = self._site()
        proc: Procedure = build_procedure(site, kind, manways)  # names what is wrong
        if list(proc.manways) != [site.job.manway]:
            raise InvalidInputError(f"manways: the machine works at the site's job man-way only, expected "
                                    f"[{site.job.manway!r}], got {list(proc.manways)}")
        if proc.kind == JobKind.REMOVE:
            return self._start_removal(proc)
        with self._lock:
            self._refuse_unended()
            m = self.machine
            if m.state != TaskState.IDLE or m.busy:
                raise StateError(f"a job starts from IDLE; the task is {m.state.value} (reset first)")
            if m.seated:
                raise StateError(f"{len(m.seated)} segment(s) are in place already: a job installs onto empty "
                                 "seats (reset the scene first)")
            self._begin(proc, 0, [], m.run)
        return self.status()

    def _start_removal(self, proc: Procedure) -> JobStatus:
        with self._lock:
            self._refuse_unended()
            m = self.machine
            with m.sim.access() as twin:
                locked = twin.dam_state() == "attached"
            n_in = len(m.seated) + (1 if locked else 0)
            if m.state != TaskState.DONE or m.busy or n_in != proc.segments:
                raise StateError(f"a removal starts where an installation at this man-way left the machine: DONE "
                                 f"with the dam's {proc.segments} segment(s) in place (the last locked on its "
                                 f"seat); the task is {m.state.value} with {n_in} in place")
            in_place = list(self.in_place) if self.state == JobState.DONE else []
            self._begin(proc, None, in_place, self._next_removal)
        return self.status()

    def _refuse_unended(self) -> None:
        """StateError while a job has not ended (it must be resumed or cancelled first). Under the lock."""
        if self.state in (JobState.RUNNING, JobState.HOLDING, JobState.STOPPED, JobState.INTERRUPTED):
            raise StateError(f"job {self.job_id} is {self.state.value}: resume or cancel it first")

    def _begin(self, proc: Procedure, segment: int | None, in_place: list, first: Callable[[], object]) -> None:
        """A new job on ``proc``, recorded, its first command given (``first``); a refusal of
        that command cancels the job (recorded, with the reason) and is raised. Under the lock."""
        self.job_id += 1
        self.progress = JobProgress.start(proc)
        self.state, self.reason, self.segment, self.in_place = JobState.RUNNING, "", segment, in_place
        self.started_s, self.ended_s = time.time(), None
        self._record()
        try:
            first()
        except Exception as e:
            self.state, self.reason = JobState.CANCELLED, f"the machine refused to start: {e}"
            self.ended_s = time.time()
            self._record()
            raise

    def _keep_manway_steps(self) -> None:
        """The removal's PERCEIVE, PLAN_BASE, NAVIGATE at the man-way: the machine's
        measurements there, kept (marked done with that reason)."""
        p = self.progress
        m = self.machine
        while p.current is not None and p.procedure.steps[p.current].removal \
                and p.procedure.steps[p.current].action in AT_MANWAY:
            step = p.procedure.steps[p.current]
            res = m.results.get(Phase(step.action.value))
            if res is None:
                raise StateError(f"step {step.index} ({step.text}): the machine has no {step.action.value} result "
                                 "at this man-way to keep")
            now = time.time()
            p = p.mark(step.index, StepState.RUNNING, now)
            p = p.mark(step.index, StepState.DONE, now, f"kept: the machine's {step.action.value} at man-way "
                                                        f"{step.manway} (run {m.run_id}); the base has not moved")
        self.progress = p
        self._record()

    def _next_removal(self) -> None:
        """The removal's next segment (under the lock): its run on the machine (REACH ..
        PLACE), the segment out of :attr:`in_place`."""
        self._keep_manway_steps()
        p = self.progress
        nxt = p.procedure.steps[p.current]
        if nxt.action != REMOVE_SEGMENT[0]:
            raise StateError(f"step {nxt.index} ({nxt.text}) is not a removal's REACH")
        self.segment = nxt.segment
        self.in_place = [s for s in self.in_place if s.segment != nxt.segment]
        self._record()
        self.machine.remove()

    def resume(self) -> JobStatus:
        """Go on from the step where the job stopped (see :attr:`JobStatus.resume`)."""
        with self._lock:
            how, why = self._resume_how()
            if how is None:
                raise StateError(f"cannot resume job {self.job_id}: {why}")
            m = self.machine
            seg = self._segment_of_current()
            self.state, self.reason, self.segment = JobState.RUNNING, "", seg
            self._record()
            try:
                if how == "recover" and m.state == TaskState.DONE:
                    self._go.set()
                elif how == "recover":
                    m.recover("resume")
                else:
                    self._put_back_in_place()
                    m.run()
            except Exception as e:
                self.state, self.reason = JobState.STOPPED, f"the resume was refused: {e}"
                self._record()
                raise
        return self.status()

    def cancel(self) -> JobStatus:
        """End the job where it stands (nothing moves; the machine is left as it is)."""
        with self._lock:
            if self.state not in (JobState.RUNNING, JobState.HOLDING, JobState.STOPPED, JobState.INTERRUPTED):
                raise StateError(f"no job to cancel: the job is {self.state.value}")
            if self.machine.busy:
                raise StateError("cannot cancel the job while the machine runs: stop it first")
            self.state, self.reason, self.ended_s = JobState.CANCELLED, "cancelled by the operator", time.time()
            self._record()
        return self.status()

    def _segment_of_current(self) -> int:
        p = self.progress
        cur = p.current
        steps = p.procedure.steps
        return next((s.segment for s in steps[cur:] if s.segment is not None), self.segment or 0)

    def _put_back_in_place(self) -> None:
        """Before a resume from IDLE: the segments the job put in place, back in the
        simulated plant where a restart lost them, and in the machine's collision model."""
        missing = [s for s in self.in_place if s.segment not in {x.slot for x in self.machine.seated}]
        if missing:
            self.machine.restore_seated([(s.seated.model_dump(), s.plant_center_c, s.plant_quat_c) for s in missing])

    # --- following the machine ----------------------------------------------------------
    def _index(self, phase: str) -> int | None:
        """The step of ``phase`` in the machine's current run (the segment's or the man-way's)."""
        p = self.progress
        try:
            action = Phase(phase)
        except ValueError:
            return None
        seg = None if action in AT_MANWAY else self.segment
        mid = p.procedure.manways[0]
        removal = action.value in REMOVE_SEGMENT
        return next((s.index for s in p.procedure.steps if s.action.value == action.value and s.manway == mid
                     and s.segment == seg and s.removal == removal), None)

    def _mark(self, idx: int | None, state: StepState, reason: str = "") -> None:
        p = self.progress
        if idx is None or idx != p.current:
            return  # a step done already (measured again after a restart) or none of the job's
        if p.steps[idx].state not in _FROM[state]:
            return
        self.progress = p.mark(idx, state, time.time(), reason)
        self._record()

    def _on_event(self, e: dict) -> None:
        """Told by the machine of every event, under its lock: move the steps (never waits,
        never raises into the machine: a defect here stops the job with its reason)."""
        try:
            self._follow(e)
        except Exception as exc:  # noqa: BLE001
            self.state, self.reason = JobState.STOPPED, f"the job lost track of the machine: {exc!r}"
            self._record()

    def _follow(self, e: dict) -> None:
        with self._lock:
            kind = e.get("type")
            if self.progress is None:
                return
            if self.state == JobState.STOPPED and kind == "state" and e.get("trigger") == "resume":
                self.state, self.reason = JobState.RUNNING, ""  # the operator resumed the machine's run
            if kind == "state" and e.get("trigger") == "scene_reset" and self.state in (
                    JobState.RUNNING, JobState.HOLDING, JobState.STOPPED, JobState.INTERRUPTED):
                self.state, self.ended_s = JobState.CANCELLED, time.time()
                self.reason = "cancelled: the scene was reset (the segments in place are gone)"
                self._record()
                return
            if self.state not in (JobState.RUNNING, JobState.HOLDING):
                return
            if kind == "result" and e.get("ok", True):
                self._mark(self._index(e["phase"]), StepState.DONE)
            elif kind == "state":
                to, trig = e.get("to"), e.get("trigger")
                if to in ALL_PHASES and trig in ("start", "advance", "resume"):
                    self._mark(self._index(to), StepState.RUNNING)
                    if self.state == JobState.HOLDING:
                        self.state = JobState.RUNNING
                        self._record()
                elif to == "HOLD":
                    self._mark(self._index(e.get("phase") or ""), StepState.RUNNING)  # held at its start
                    self.state = JobState.HOLDING
                    self._record()
                elif trig == "approve":
                    self.state = JobState.RUNNING
                    self._record()
                elif to in ("FAULT", "STOPPED", "ESTOP"):
                    why = self.machine.fault_reason or e.get("reason") or to
                    cur = self.progress.current
                    self._mark(cur, StepState.FAILED if to == "FAULT" else StepState.STOPPED, why)
                    self.state, self.reason = JobState.STOPPED, why
                    self._record()
                elif to == "IDLE":
                    self.state = JobState.STOPPED
                    self.reason = (f"the run was ended ({e.get('reason') or 'reset'}): resume does segment "
                                   f"{self._segment_of_current() + 1} again from the man-way's measurements")
                    cur = self.progress.current
                    if cur is not None and self.progress.steps[cur].state == StepState.RUNNING:
                        self._mark(cur, StepState.STOPPED, self.reason)
                    self._record()
                elif to == "DONE":
                    self._go.set()

    def _loop(self) -> None:
        """The runner's thread: when the machine's run is DONE, hand the segment over and
        start the next one's run, or end the job."""
        while not self._closed:
            if not self._go.wait(0.5):
                continue
            self._go.clear()
            self.machine.wait(30.0)  # the worker that announced DONE winds down first (not busy)
            with self._lock:
                if self.state != JobState.RUNNING or self.progress is None:
                    continue
                try:
                    self._next_segment()
                except Exception as e:  # noqa: BLE001 - the job stops with the reason, nothing moves
                    self.state, self.reason = JobState.STOPPED, f"going on to the next segment failed: {e}"
                    self._record()

    def _next_segment(self) -> None:
        p = self.progress
        if p.done:
            self.state, self.ended_s = JobState.DONE, time.time()
            self._record()
            return
        nxt = p.procedure.steps[p.current]
        if nxt.removal:  # the installation's end (a full job), or a segment out: the next one out
            self._next_removal()
            return
        if nxt.segment is None or nxt.segment == self.segment:
            raise StateError(f"the machine's run is DONE but step {nxt.index} ({nxt.text}) is not")
        m = self.machine
        slot = m.results[Phase.ATTACH].seated.slot
        m.hand_over_segment()
        with m.sim.access() as twin:
            centre, quat = twin.slot_pose(slot)
        seat = m.seated[-1]
        self.in_place.append(SegmentInPlace(manway=nxt.manway, segment=self.segment,
                                            seated=seat,
                                            plant_center_c=tuple(centre), plant_quat_c=tuple(quat)))
        self.segment = nxt.segment
        self._record()
        m.run()

    def close(self) -> None:
        self._closed = True


# a step moves only forward; a stop of a step not yet started marks it where the job stopped
_FROM = {
    StepState.RUNNING: {StepState.PENDING, StepState.STOPPED, StepState.FAILED},
    StepState.DONE: {StepState.RUNNING},
    StepState.STOPPED: {StepState.RUNNING, StepState.PENDING},
    StepState.FAILED: {StepState.RUNNING, StepState.PENDING},
}
