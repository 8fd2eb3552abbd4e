"""The removal's phases: a segment locked on its seat taken out to its stand (last in,
first out), along the ways it went in (:meth:`TaskMachine.remove` hands them to the run as
``scratch["way_in"]``: its run's INSERT path and PICK plan, where ATTACH let go of it).

- ``REACH``: the empty arm to the passage's start (a verified joint move), then the INSERT
  path forward (:func:`retract_legs` reversed: its last part, onto the face, checked without
  the segment and no margin) and onto where ATTACH let go of it;
- ``DETACH``: the vacuum on, the cups must seal on the installed face (refused in words
  otherwise, the lock stays on), then the seat unlocked;
- ``EXTRACT``: the held segment carried out along the INSERT path reversed;
- ``PLACE``: PICK's carry and lift reversed onto the stand, the vacuum off, the dam checked
  on its stand, then PICK's descent and approach reversed and home.

Every leg is verified again on the current plant model (the other seated segments in it)
before the first of a phase moves (:meth:`server.task.motion.Motion.run_legs`); a refusal
raises with the reason (the run goes to FAULT, nothing of that phase moved). Resumed after
a stop, each goes on from where the arm stands along the rest of its legs.
"""

from __future__ import annotations

import numpy as np

from manway.server.task.context import PhaseContext
from manway.server.task.models import DetachResult, ExtractResult, LegsRun, PlaceResult, ReachResult
from manway.server.task.paths import Leg, remaining
from manway.server.task.phases.common import MOVE_SPEED, at_home, keyframe_q, move_and_wait
from manway.server.task.phases.retract import retract_legs
from manway.twin.errors import StateError, VerificationError

SEAL_WAIT_S = 0.2  # simulated time the cups are given to seal and pull the vacuum
SETTLE_S = 0.3  # simulated time the released dam is given to settle on its stand


def _way(ctx: PhaseContext) -> dict:
    way = ctx.scratch.get("way_in")
    if way is None:
        raise StateError("this run has no way in of a segment to take out (TaskMachine.remove starts a removal)")
    return way


def _q(ctx: PhaseContext) -> np.ndarray:
    with ctx.sim.access() as twin:
        return twin.state().q.copy()


def _run(ctx: PhaseContext, legs: list[Leg]) -> LegsRun:
    """The rest of ``legs`` from where the arm stands, verified, then run."""
    legs = remaining(legs, _q(ctx))
    ctx.check_cancel()
    if not legs:
        return LegsRun(legs=0, points=0, duration_s=0.0, min_clearance_m=None)
    ran = ctx.motion.run_legs(legs, ctx.cancel, ctx.compartment_w)
    return LegsRun(legs=ran["legs"], points=ran["points"], duration_s=ran["duration_s"],
                   min_clearance_m=ran["min_clearance_m"])


def reach_legs(way: dict, margin_m: float) -> list[Leg]:
    """The INSERT path forward with the empty arm (RETRACT's legs reversed), then onto where
    ATTACH let go of the segment (the cups on its face: no margin, the segment left out)."""
    legs = [Leg(leg.qs[::-1], leg.margin_m, leg.speed, leg.ignore_free_dam,
                "onto the face" if leg.ignore_free_dam else "into the man-way")
            for leg in reversed(retract_legs(way["insert_q"], margin_m))]
    end, lock = way["insert_q"][-1], way["lock_q"]
    if float(np.max(np.abs(lock - end))) > 1e-6:
        legs.append(Leg(np.array([end, lock]), 0.0, MOVE_SPEED, ignore_free_dam=True, label="where ATTACH let go"))
    return legs


def reach(ctx: PhaseContext) -> ReachResult:
    way = _way(ctx)
    with ctx.sim.access() as twin:
        dam = twin.dam_state()
        if twin.vacuum_on and not twin.state().sealed:
            twin.gripper_off()
    if dam != "attached":
        raise VerificationError(f"REACH needs the segment locked on its seat; the dam is {dam}")
    legs = reach_legs(way, ctx.motion.margin_m)
    # from home (or anywhere off the way in) first to the passage's start; resumed on the
    # way in, along the rest of it
    to_start = None if _on(legs, _q(ctx)) and not at_home(ctx) else move_and_wait(ctx, way["insert_q"][0])
    return ReachResult(slot=int(way["slot"]), to_start=to_start, way_in=_run(ctx, legs))


def _on(legs: list[Leg], q: np.ndarray) -> bool:
    try:
        remaining(legs, q)
        return True
    except StateError:
        return False


def detach(ctx: PhaseContext) -> DetachResult:
    _way(ctx)
    ctx.check_cancel()
    with ctx.sim.access() as twin:
        dam = twin.dam_state()
        if dam == "held":  # resumed after the seat let go: the cups hold it already
            ok, gap, tilt = twin.seal_check()
            return DetachResult(seal_gap_m=gap, seal_tilt_deg=tilt, vacuum_kpa=twin.state().vacuum_kpa,
                                dam_state=dam)
        if dam != "attached":
            raise VerificationError(f"DETACH needs the segment locked on its seat; the dam is {dam}")
        twin.gripper_on()
        t0 = twin.time
    ctx.sim.wait_until(lambda t: t.time - t0 >= SEAL_WAIT_S, SEAL_WAIT_S + 1.0, ctx.cancel)
    with ctx.sim.access() as twin:
        ok, gap, tilt = twin.seal_check()
        st = twin.state()
        if not st.sealed:
            twin.gripper_off()
            where = f"worst cup gap {gap * 1000:.1f} mm, tilt {tilt:.1f} deg" if np.isfinite(gap) else \
                "the cups are off its face"
            raise VerificationError(f"the cups did not seal on the segment's installed face ({where}); the seat "
                                    "lock stays on, the vacuum off")
        twin.unlock_seat()
        kpa = st.vacuum_kpa
    ctx.emit("detached", seal_gap_m=gap, seal_tilt_deg=tilt, vacuum_kpa=kpa)
    with ctx.sim.access() as twin:
        dam = twin.dam_state()
    if dam != "held":
        raise VerificationError(f"the seat let go, but the gripper does not hold the segment; it is {dam}")
    return DetachResult(seal_gap_m=gap, seal_tilt_deg=tilt, vacuum_kpa=kpa, dam_state=dam)


def extract(ctx: PhaseContext) -> ExtractResult:
    from manway.server.task.phases.insert import INSERT_SPEED

    way = _way(ctx)
    with ctx.sim.access() as twin:
        dam = twin.dam_state()
    if dam != "held":
        raise VerificationError(f"EXTRACT needs the segment held by the gripper; it is {dam}")
    path, lock = way["insert_q"], way["lock_q"]
    legs = []
    if float(np.max(np.abs(lock - path[-1]))) > 1e-6:
        legs.append(Leg(np.array([lock, path[-1]]), 0.0, MOVE_SPEED, label="off the seat"))
    legs.append(Leg(path[::-1], way.get("insert_margin_m", ctx.motion.margin_m), INSERT_SPEED,
                    label="out of the man-way"))
    out = _run(ctx, legs)
    with ctx.sim.access() as twin:
        dam = twin.dam_state()
    if dam != "held":
        raise VerificationError(f"the segment was lost on the way out; it is {dam}")
    return ExtractResult(way_out=out, dam_state=dam)


def lowering(ctx: PhaseContext, down: np.ndarray) -> np.ndarray:
    """PICK's lift reversed (``down`` (K, 6) [rad], the TCP down onto the face), up to where
    the held segment's underside comes within ``PLACE_GAP_M`` of the stand's top (by the
    perceived compartment; the segment hangs in the cups as they sealed on its installed
    face, lower than PICK's seal had it): released there, it settles on the stand."""
    from manway.planning.pick import PLACE_GAP_M, nominal_face_w
    from manway.twin import constants as c
    from manway.twin.kinematics import tcp_pose
    from manway.twin.transforms import make_transform, planar

    top_z = nominal_face_w(planar(*ctx.compartment_w))[2, 3] - c.DAM_SIZE_M[2]
    with ctx.sim.access() as twin:
        t_wa = twin.arm_base_transform()
        tcp = make_transform(*twin.tcp_pose())
        dam = np.eye(4)
        dam[:3, :3] = twin.data.xmat[twin.ids.dam_body].reshape(3, 3)
        dam[:3, 3] = twin.data.xpos[twin.ids.dam_body]
    grasp = np.linalg.inv(tcp) @ dam
    half = np.array(c.DAM_SIZE_M) / 2
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    poses = t_wa @ tcp_pose(down) @ grasp
    under = np.min(np.einsum("kij,nj->kni", poses[:, :3, :3], corners)[..., 2], axis=1) + poses[:, 2, 3] - top_z
    low = np.flatnonzero(under <= PLACE_GAP_M)
    k = int(low[0]) if low.size else len(down) - 1
    return down[: max(k, 1) + 1]


def place(ctx: PhaseContext) -> PlaceResult:
    from manway.planning.pick import APPROACH_SPEED, DESCENT_SPEED

    way = _way(ctx)
    pick = way.get("pick")
    if pick is None:
        raise StateError("PLACE needs the PICK plan its segment was taken with; this run has none")
    with ctx.sim.access() as twin:
        dam = twin.dam_state()
    if dam == "held":
        (carry, m_carry), (lift, m_lift) = pick["carry"], pick["lift"]
        onto = _run(ctx, [Leg(carry[::-1], m_carry, APPROACH_SPEED, label="carry back to the stand"),
                          Leg(lowering(ctx, lift[::-1]), m_lift, DESCENT_SPEED * 3, label="lower onto the stand")])
        with ctx.sim.access() as twin:
            twin.gripper_off()
            t_rel = twin.time
        ctx.sim.wait_until(lambda t: t.time - t_rel >= SETTLE_S, SETTLE_S + 1.0, ctx.cancel)
    elif dam == "on_stand":  # resumed after the release
        onto = LegsRun(legs=0, points=0, duration_s=0.0, min_clearance_m=None)
    else:
        raise VerificationError(f"PLACE needs the segment held (or released on its stand); it is {dam}")
    with ctx.sim.access() as twin:
        dam = twin.dam_state()
    if dam != "on_stand":
        raise VerificationError(f"the released segment does not lie on its stand; it is {dam}")
    ctx.emit("dam_on_stand")
    (descend, m_desc), (approach, m_app) = pick["descend"], pick["approach"]
    legs = [Leg(descend[::-1], m_desc, DESCENT_SPEED * 3, ignore_free_dam=True, label="off the dam"),
            Leg(approach[::-1], m_app, APPROACH_SPEED, label="up from the stand")]
    away = _run(ctx, legs) if _on(legs, _q(ctx)) else LegsRun(legs=0, points=0, duration_s=0.0, min_clearance_m=None)
    home = move_and_wait(ctx, keyframe_q(ctx, "home"))
    return PlaceResult(onto_stand=onto, away=away, home=home, dam_state=dam)
