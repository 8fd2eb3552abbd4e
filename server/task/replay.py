"""A past run's replay: its recorded trajectory on one time axis, with the run's events
marked on it, and the robot at any one sample.

The trajectory is sampled in simulated time (``TrajectorySample.t_s``), the log's events in
wall time; an event is placed by the phase it happened in (a phase's start at its first
sample, a hold, stop or fault at the last sample of the phase it ended), which is where the
operator saw it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import BaseModel, Field

from manway.server.runlog import LogRow
from manway.server.task.models import RunTrajectory
from manway.twin.errors import InvalidInputError

MarkKind = Literal["phase", "hold", "decision", "stop", "fault", "recovery", "end"]
STOPS = {"ESTOP": "stop", "STOPPED": "stop", "FAULT": "fault", "HOLD": "hold"}


class TimelineMark(BaseModel):
    sample: int = Field(description="the trajectory sample it is drawn at")
    t_s: float = Field(description="replay time of that sample [s]")
    kind: MarkKind
    label: str


class RunTimeline(BaseModel):
    """A run's replay axis: its samples' times from 0 and the events on them."""

    run_id: int
    t_s: list[float] = Field(description="each sample's replay time [s]: simulated time from the run's first "
                                         "sample, never going back")
    phases: list[str] = Field(description="each sample's phase")
    marks: list[TimelineMark]


def replay_axis(traj: RunTrajectory) -> list[float]:
    """The samples' simulated times from 0, made monotone (a scene reset restarts the
    twin's clock: the axis goes on by one period) [s]."""
    out, t, prev = [], 0.0, None
    for s in traj.samples:
        if prev is not None:
            dt = s.t_s - prev
            t += dt if 0 < dt < 10 * traj.period_s else traj.period_s
        out.append(round(t, 3))
        prev = s.t_s
    return out


def timeline(traj: RunTrajectory, rows: list[LogRow]) -> RunTimeline:
    """The run's replay axis and its events (``rows``: the run's log rows, in order)."""
    axis = replay_axis(traj)
    phases = [str(s.phase) for s in traj.samples]
    marks: list[TimelineMark] = []
    n = len(phases)

    def mark(i: int, kind: MarkKind, label: str) -> None:
        if n:
            i = min(max(i, 0), n - 1)
            marks.append(TimelineMark(sample=i, t_s=axis[i], kind=kind, label=label))

    cursor = 0
    for r in rows:
        if r.kind == "state":
            to = str(r.payload.get("to"))
            if to in phases[cursor:]:
                cursor = phases.index(to, cursor)
                mark(cursor, "phase", to)
            elif to in STOPS or to in ("DONE", "INTERRUPTED"):
                end = cursor
                while end + 1 < n and phases[end + 1] == phases[cursor]:
                    end += 1
                kind: MarkKind = STOPS.get(to, "end")  # type: ignore[assignment]
                reason = r.payload.get("reason")
                mark(end, kind, f"{to}: {reason}" if reason else to)
        elif r.kind == "event" and r.name in ("decision", "recovery"):
            what = (f"{r.payload.get('decision')} ({r.payload.get('point')})" if r.name == "decision"
                    else f"recovery: {r.payload.get('action')}")
            end = cursor
            while end + 1 < n and phases[end + 1] == phases[cursor]:
                end += 1
            mark(end, "decision" if r.name == "decision" else "recovery", what)
    return RunTimeline(run_id=traj.run_id, t_s=axis, phases=phases, marks=marks)


@dataclass(frozen=True)
class Moment:
    """The robot at one sample of a run: ``qpos`` parts (``base`` (3,) [m, m, rad], ``arm``
    (6,) [rad]), the TCP (3,) and the TCP path up to it (K, 3), in W [m]."""

    sample: int
    t_s: float
    phase: str
    qpos: dict[str, np.ndarray]
    tcp_w: np.ndarray
    path_w: np.ndarray


def moment(traj: RunTrajectory, sample: int) -> Moment:
    """The robot at ``sample`` (its replay time on :func:`replay_axis`).

    Raises InvalidInputError naming the valid range when ``sample`` is outside it."""
    n = len(traj.samples)
    if not 0 <= sample < n:
        raise InvalidInputError(f"sample must be in [0, {n - 1}] for run {traj.run_id}, got {sample}")
    s = traj.samples[sample]
    path = np.array([x.tcp_w_m for x in traj.samples[: sample + 1]], float)
    return Moment(sample=sample, t_s=replay_axis(traj)[sample], phase=str(s.phase),
                  qpos={"base": s.base_w.array(), "arm": np.asarray(s.q, float)},
                  tcp_w=np.asarray(s.tcp_w_m, float), path_w=path)
