"""The whole job as a procedure: the ordered steps an operator reads and the machine runs.

A nozzle dam is ``site.segments.count`` segments per nozzle, segment ``k`` on seat ``k`` of
the man-way's nozzle (the site file lists the seats in their order on the nozzle ring) and
on slot ``k`` of the staging rack while it is outside. A job is built from the site and
what the operator asks for (:func:`build_procedure`):

- ``install`` on the chosen man-ways, in the order given: at each man-way the base goes
  there and measures it (``PERCEIVE``, ``PLAN_BASE``, ``NAVIGATE``), then per segment
  ``0..N-1``: ``PICK`` it from its rack slot, ``INSERT`` it through the man-way, ``ATTACH``
  it on its seat (seat, re-measure, lock), ``RETRACT`` the empty arm;
- ``remove`` in reverse: the man-ways in reverse order, at each the same three steps, then
  per segment ``N-1..0`` (the last one in is the first one out, since a later segment can
  overlap an earlier one on the ring): ``REACH`` through the man-way to the seated segment,
  ``DETACH`` it (grip its installed face, the cups must seal, then unlock), ``EXTRACT`` it
  through the man-way, ``PLACE`` it on its rack slot;
- ``full``: the install, then the removal (the end of the outage), one procedure.

The paper's task is the ``install`` job with the testbed's one segment: the seven phases
of today's console (``PERCEIVE`` .. ``RETRACT``) in that order.

:class:`JobProgress` is the procedure's state, one record per step, kept in the run log
so that a stop, a recovery or a restart of the service goes on from the step it was at.
"""

from __future__ import annotations

from enum import StrEnum

from pydantic import Field

from manway.server.task.models import Frozen
from manway.twin.errors import InvalidInputError, StateError, UnknownNameError
from manway.twin.site import Site


class JobKind(StrEnum):
    INSTALL = "install"
    REMOVE = "remove"
    FULL = "full"


class Action(StrEnum):
    """What a step does. The first seven are the task machine's phases."""

    PERCEIVE = "PERCEIVE"    # measure the compartment at this man-way (pose, as-built)
    PLAN_BASE = "PLAN_BASE"  # the base pose from the IRM on the measured plant
    NAVIGATE = "NAVIGATE"    # drive the base there and localise it
    PICK = "PICK"            # a segment from its rack slot
    INSERT = "INSERT"        # carry it through the man-way to its attach pose
    ATTACH = "ATTACH"        # seat it, re-measure, lock, release
    RETRACT = "RETRACT"      # the empty arm out through the man-way
    REACH = "REACH"          # the empty arm in through the man-way to a seated segment
    DETACH = "DETACH"        # grip its installed face (the cups sealed), unlock
    EXTRACT = "EXTRACT"      # carry it out through the man-way
    PLACE = "PLACE"          # put it on its rack slot, release


AT_MANWAY = (Action.PERCEIVE, Action.PLAN_BASE, Action.NAVIGATE)
INSTALL_SEGMENT = (Action.PICK, Action.INSERT, Action.ATTACH, Action.RETRACT)
REMOVE_SEGMENT = (Action.REACH, Action.DETACH, Action.EXTRACT, Action.PLACE)

_TEXT = {
    Action.PERCEIVE: "measure the compartment at man-way {m}",
    Action.PLAN_BASE: "plan the base pose for man-way {m}",
    Action.NAVIGATE: "drive the base to man-way {m} and localise it",
    Action.PICK: "pick segment {n} of {of} from rack slot {n}",
    Action.INSERT: "carry segment {n} of {of} through man-way {m}",
    Action.ATTACH: "seat and lock segment {n} of {of} on seat {n} of {nozzle}",
    Action.RETRACT: "retract the empty arm from man-way {m}",
    Action.REACH: "reach through man-way {m} to segment {n} of {of} on seat {n}",
    Action.DETACH: "grip segment {n} of {of} on its installed face and unlock it",
    Action.EXTRACT: "carry segment {n} of {of} out through man-way {m}",
    Action.PLACE: "place segment {n} of {of} on rack slot {n}",
}


class Step(Frozen):
    """One step of a job: what it does, at which man-way, with which segment."""

    index: int = Field(ge=0, description="the step's place in the procedure (0-based)")
    action: Action
    manway: str = Field(description="the id of the man-way the step works at (the site's)")
    segment: int | None = Field(None, ge=0, description="the segment (0-based; None for the steps at a "
                                                        "man-way); it goes on seat `segment` of the nozzle "
                                                        "and on rack slot `segment`")
    removal: bool = Field(description="part of the removal (False: the installation)")
    text: str = Field(description="the step as the operator reads it")


class Procedure(Frozen):
    """A job's steps, in order, built from a site (:func:`build_procedure`)."""

    kind: JobKind
    site: str = Field(description="the site's name")
    site_sha256: str = Field(description="the site file's sha256 ('' for a site made in code)")
    manways: tuple[str, ...] = Field(description="the man-ways, in the order the installation visits them")
    segments: int = Field(ge=1, description="segments per nozzle")
    steps: tuple[Step, ...]

    def of_segment(self, manway: str, segment: int) -> tuple[Step, ...]:
        """The steps that handle ``segment`` at ``manway`` (installation and removal)."""
        return tuple(s for s in self.steps if s.manway == manway and s.segment == segment)


def build_procedure(site: Site, kind: JobKind | str = JobKind.INSTALL,
                    manways: list[str] | tuple[str, ...] | None = None) -> Procedure:
    """The procedure of a ``kind`` job at ``site`` on ``manways`` (their ids, in the order the
    installation visits them; None: the site's job man-way alone).

    Raises :class:`UnknownNameError` for a kind or a man-way the site does not have (naming
    the valid ones) and :class:`InvalidInputError` for a man-way asked twice or a nozzle with
    fewer seats than the dam has segments."""
    try:
        kind = JobKind(kind)
    except ValueError:
        raise UnknownNameError(f"no job kind {kind!r}; valid: {[k.value for k in JobKind]}") from None
    ids = [m.id for m in site.manways]
    chosen = [site.job.manway] if manways is None else list(manways)
    if not chosen:
        raise InvalidInputError(f"manways: expected at least one of {ids}, got none")
    unknown = [m for m in chosen if m not in ids]
    if unknown:
        raise UnknownNameError(f"manways: site {site.name!r} has no man-way {unknown}; it has {ids}")
    twice = sorted({m for m in chosen if chosen.count(m) > 1})
    if twice:
        raise InvalidInputError(f"manways: each man-way once, got {twice} more than once in {chosen}")
    n = site.segments.count
    for mid in chosen:
        seats = site.manway(mid).nozzle.seats
        if len(seats) < n:
            raise InvalidInputError(f"manways[{ids.index(mid)}].nozzle.seats: the dam has {n} segments "
                                    f"(segments.count), man-way {mid!r}'s nozzle has {len(seats)} seat(s); "
                                    f"expected one seat per segment")

    steps: list[Step] = []

    def add(action: Action, mid: str, segment: int | None, removal: bool) -> None:
        nozzle = site.manway(mid).nozzle.id
        text = _TEXT[action].format(m=mid, n=(segment or 0) + 1, of=n, nozzle=nozzle)
        steps.append(Step(index=len(steps), action=action, manway=mid, segment=segment, removal=removal,
                          text=text))

    if kind in (JobKind.INSTALL, JobKind.FULL):
        for mid in chosen:
            for a in AT_MANWAY:
                add(a, mid, None, False)
            for k in range(n):
                for a in INSTALL_SEGMENT:
                    add(a, mid, k, False)
    if kind in (JobKind.REMOVE, JobKind.FULL):
        for mid in reversed(chosen):
            for a in AT_MANWAY:
                add(a, mid, None, True)
            for k in reversed(range(n)):
                for a in REMOVE_SEGMENT:
                    add(a, mid, k, True)
    return Procedure(kind=kind, site=site.name, site_sha256=site.sha256, manways=tuple(chosen), segments=n,
                     steps=tuple(steps))


class StepState(StrEnum):
    PENDING = "pending"
    RUNNING = "running"
    DONE = "done"
    STOPPED = "stopped"  # an operator's stop or a hold refused: goes on from here after a recovery
    FAILED = "failed"    # a fault: goes on from here after a recovery


# what a step may become from each state (a finished step stays finished)
_NEXT = {
    StepState.PENDING: {StepState.RUNNING, StepState.STOPPED, StepState.FAILED},  # stopped before it began
    StepState.RUNNING: {StepState.DONE, StepState.STOPPED, StepState.FAILED},
    StepState.STOPPED: {StepState.RUNNING},
    StepState.FAILED: {StepState.RUNNING},
    StepState.DONE: set(),
}


class StepRecord(Frozen):
    state: StepState = StepState.PENDING
    started_s: float | None = Field(None, description="when it last started (wall clock, epoch s)")
    ended_s: float | None = Field(None, description="when it last ended (wall clock, epoch s)")
    attempts: int = Field(0, ge=0, description="how many times it was started")
    reason: str = Field("", description="why it stopped or failed")


class JobProgress(Frozen):
    """Where a job stands: one record per step of its procedure. Steps run in order; the
    step to run next is the first one not done (:attr:`current`)."""

    procedure: Procedure
    steps: tuple[StepRecord, ...]

    @classmethod
    def start(cls, procedure: Procedure) -> JobProgress:
        return cls(procedure=procedure, steps=tuple(StepRecord() for _ in procedure.steps))

    @property
    def current(self) -> int | None:
        """The index of the step to run (or running) next; None when every step is done."""
        return next((i for i, r in enumerate(self.steps) if r.state != StepState.DONE), None)

    @property
    def done(self) -> bool:
        return self.current is None

    def mark(self, index: int, state: StepState | str, at_s: float, reason: str = "") -> JobProgress:
        """The progress with step ``index`` moved to ``state`` at ``at_s`` (epoch s). Only the
        current step moves, and only along pending -> running -> done | stopped | failed,
        pending -> stopped | failed (the job stopped before the step began: a refused hold
        after PERCEIVE, an e-stop between two steps), stopped | failed -> running; anything
        else raises :class:`StateError` and changes nothing."""
        state = StepState(state)
        cur = self.current
        if cur is None:
            raise StateError("the job is done: no step can change")
        if index != cur:
            raise StateError(f"step {index} cannot become {state.value}: step {cur} "
                             f"({self.procedure.steps[cur].text}) is the current step")
        rec = self.steps[index]
        if state not in _NEXT[rec.state]:
            allowed = sorted(s.value for s in _NEXT[rec.state])
            raise StateError(f"step {index} is {rec.state.value}: it can become {allowed}, not {state.value}")
        if state == StepState.RUNNING:
            new = rec.model_copy(update={"state": state, "started_s": at_s, "ended_s": None,
                                         "attempts": rec.attempts + 1, "reason": ""})
        else:
            new = rec.model_copy(update={"state": state, "ended_s": at_s, "reason": reason})
        return self.model_copy(update={"steps": self.steps[:index] + (new,) + self.steps[index + 1:]})

    def seated(self) -> dict[str, list[int]]:
        """Per man-way, the segments on their seats now (attached and not yet detached)."""
        p = self.procedure
        at_start = list(range(p.segments)) if p.kind == JobKind.REMOVE else []  # a removal finds the dam in
        out: dict[str, list[int]] = {m: list(at_start) for m in p.manways}
        for step, rec in zip(p.steps, self.steps, strict=True):
            if rec.state != StepState.DONE or step.segment is None:
                continue
            if step.action == Action.ATTACH:
                out[step.manway].append(step.segment)
            elif step.action == Action.DETACH:
                out[step.manway].remove(step.segment)
        return {m: sorted(v) for m, v in out.items()}

