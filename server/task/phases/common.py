"""Helpers every phase uses: its component, keyframes, verified moves and waits."""

from __future__ import annotations

import numpy as np

from manway.server.task.context import PhaseContext
from manway.server.task.models import JointMoveResult
from manway.twin.errors import UnavailableError

MOVE_SPEED = 0.5  # fraction of the velocity limits for the phases' joint moves


def component(ctx: PhaseContext, name: str):
    comp = ctx.extras.get("components")
    if comp is None:
        raise UnavailableError(f"{name} not available: no components loaded")
    return comp.get(name)


def keyframe_q(ctx: PhaseContext, key: str) -> np.ndarray:
    """The arm's joint positions (6,) [rad] of the MJCF keyframe ``key``."""
    with ctx.sim.access() as twin:
        return twin.keyframe_arm_q(key)


def move_and_wait(ctx: PhaseContext, q, speed: float = MOVE_SPEED) -> JointMoveResult:
    """A verified joint move, then wait (cancellable) until the arm is at rest."""
    ctx.check_cancel()
    res = ctx.motion.move_joints(q, speed, compartment_w=ctx.compartment_w)
    ctx.motion.wait_idle(res.duration_s + 5.0, ctx.cancel)
    with ctx.sim.access() as twin:
        return res.model_copy(update={"q_reached": twin.state().q.tolist()})


def calibrated_frame(ctx: PhaseContext, close: bool = False):
    """A D435i frame corrected with this run's camera check (PERCEIVE's: the mounting and the
    depth bias and scale it measured hold for the run); uncorrected before PERCEIVE.
    ``close``: in the camera's close-range mode (480 x 270, depth from 0.12 m)."""
    from manway.perception.camcheck import Calibration, apply_calibration
    from manway.server.task.models import Phase

    frame = ctx.sim.render_close() if close else ctx.sim.render_rgbd()
    per = ctx.results.get(Phase.PERCEIVE)
    cal = None if per is None or per.camera_check is None else Calibration.from_dict(per.camera_check.model_dump())
    return frame if cal is None else apply_calibration(frame, cal)


def run_verified(ctx: PhaseContext, traj, speed: float = MOVE_SPEED, ignore_free_dam: bool = False,
                 label: str = "") -> float:
    """Hand a verified trajectory to the twin (recorded as a leg of the phase, with the
    ``speed`` and free-dam rule it was verified under) and wait (cancellable) until it is done."""
    ctx.check_cancel()
    dur = ctx.motion.execute(traj, speed=speed, ignore_free_dam=ignore_free_dam, label=label)
    ctx.motion.wait_idle(dur + 5.0, ctx.cancel)
    return dur


def at_home(ctx: PhaseContext, tol_rad: float = 0.01) -> bool:
    """Whether the arm stands at the ``home`` keyframe (every joint within ``tol_rad``)."""
    home = keyframe_q(ctx, "home")
    with ctx.sim.access() as twin:
        return bool(np.max(np.abs(twin.state().q - home)) <= tol_rad)


def run_seat(ctx: PhaseContext):
    """The seat this run's segment goes on (:class:`RunSeat`): the first of the job's
    nozzle's seats (in slot order, :func:`twin.assets_gen.job_seats`) no segment handed
    over in this scene holds (``ctx.seated``), else the job's seat (slot 0: a second segment
    onto it is refused by the verification, the seated one in the collision model)."""
    from manway.twin.assets_gen import job_seats

    site = ctx.sim.twin.site
    seats = job_seats(site)
    taken = {s.slot for s in ctx.seated}
    slot = next((k for k in range(len(seats)) if k not in taken), 0)
    shift = seats[slot][1] @ np.linalg.inv(seats[0][1])  # seat k's face from the job's seat's, in C
    manway = "hot" if site is None else site.job.manway
    return RunSeat(slot=slot, index=seats[slot][0], name=f"{manway} seat {seats[slot][0]}",
                   shift_c=np.eye(4) if slot == 0 else shift)


class RunSeat:
    """The seat a run places its segment on: its slot, its index on the nozzle, its name and
    ``shift_c`` (4 x 4): its face's pose in C from the job's seat's (identity for the job's
    seat), which carries the job seat's attach target, design pose and passage onto it."""

    def __init__(self, slot: int, index: int, name: str, shift_c: np.ndarray):
        self.slot, self.index, self.name, self.shift_c = slot, index, name, np.asarray(shift_c, float)

    def turn_deg(self) -> float:
        r = self.shift_c[:3, :3]
        return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))

    def point(self, p_c) -> np.ndarray:
        """(3,) a point [m] at the job's seat carried to this seat, in C."""
        return self.shift_c[:3, :3] @ np.asarray(p_c, float) + self.shift_c[:3, 3]
