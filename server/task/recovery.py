"""After a stop: where the robot is, and the verified ways on or back that fit.

:func:`situation` reads where the arm is (inside the man-way or outside, at home or not) and
where the dam is (held, on its stand, on the seat, dropped). :class:`Recovery` proposes the
recoveries that fit the interrupted phase and that situation, each checked before it is
offered (the paths verified against the live scene now; a phase that re-plans verifies its
own plan when it starts), and runs the two that are not phases:

- ``resume``: the interrupted phase again, re-planned from the current state (INSERT and
  PICK go on along the rest of their verified paths), then the rest of the run;
- ``retract``: the arm back along the reversed verified path it followed in the phase
  (:func:`server.task.paths.back_along`), then home;
- ``put_back``: the held dam onto its stand, the vacuum off, the arm home
  (:meth:`server.task.phases.pick.Pick.put_back`).

Nothing here moves anything unverified: every leg goes through
:meth:`server.task.motion.Motion.run_legs`, which verifies all legs before the first moves.
"""

from __future__ import annotations

import numpy as np

from manway.server.task.context import PhaseContext
from manway.server.task.models import Phase
from manway.server.task.motion import Motion
from manway.server.task.paths import Leg, back_along, distance_rad
from manway.server.task.sim import SimLoop
from manway.twin.errors import ManwayError, StateError

PHASES = ("PERCEIVE", "PLAN_BASE", "NAVIGATE", "PICK", "INSERT", "ATTACH", "RETRACT")
REMOVAL = ("REACH", "DETACH", "EXTRACT", "PLACE")  # a removal's run (TaskMachine.remove)
DAM_WORDS = {"held": "held by the gripper", "on_stand": "on its stand", "attached": "on the seat",
             "loose": "dropped"}
HOME_TOL_RAD = 0.01
RECOVERY_SPEED = 0.25  # fraction of the velocity limits for the way back: slower than any phase


def situation(sim: SimLoop, compartment_w=None) -> dict:
    """Where the arm and the dam are now (cheap: no collision query). The man-way's front
    face is the compartment's plane x = 0 (C); the arm is *in the man-way* when the TCP,
    the gripper or, when held, any corner of the dam is past it. Uses the compartment
    where the robot believes it is (``compartment_w``: x [m], y [m], yaw [rad] in W,
    perceived), else the twin's own pose."""
    from manway.twin import constants as c
    from manway.twin.transforms import planar

    believed = compartment_w
    with sim.access() as twin:
        t_wc = planar(*believed) if believed is not None else twin.compartment_transform()
        d, ids = twin.data, twin.ids
        st = twin.state()
        dam = twin.dam_state()
        pts = [st.tcp_pos, d.xpos[ids.gripper_body].copy()]
        if dam == "held":
            half = np.array(c.DAM_SIZE_M) / 2
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
            pts += list(d.xpos[ids.dam_body] + corners @ d.xmat[ids.dam_body].reshape(3, 3).T)
        home = twin.keyframe_arm_q("home")
        q = st.q.copy()
        vacuum, sealed, stopped = st.vacuum_on, st.sealed, st.stopped
    x_c = (np.array(pts) - t_wc[:3, 3]) @ t_wc[:3, 0]
    past = float(np.max(x_c))
    inside = past > 0.0
    at_home = bool(np.max(np.abs(q - home)) <= HOME_TOL_RAD)
    where = "in the man-way" if inside else ("at home" if at_home else "outside the man-way")
    return {"arm": where, "arm_in_manway": inside, "arm_home": at_home, "past_front_face_m": round(past, 4),
            "dam": dam, "dam_text": DAM_WORDS.get(dam, dam), "vacuum_on": bool(vacuum), "sealed": bool(sealed),
            "stopped": bool(stopped), "q": q.round(4).tolist(),
            "text": f"arm {where}, dam {DAM_WORDS.get(dam, dam)}" + (", vacuum on" if vacuum else "")}


def reset_refusal(sit: dict) -> str | None:
    """Why Reset (which ends the run and moves nothing) may not leave the robot as it is."""
    if sit["arm_in_manway"]:
        held = " with the dam held" if sit["dam"] == "held" else ""
        return (f"the arm is in the man-way{held} ({sit['past_front_face_m'] * 1000:.0f} mm past its front "
                "face); retract it first (Recover: retract)")
    if sit["dam"] == "held":
        return "the dam is held by the gripper; put it back on its stand first (Recover: put back)"
    return None


def resume_from(interrupted: dict, sit: dict, scratch: dict) -> tuple[list[str] | None, str | None]:
    """The phases a resume runs: from the interrupted one (re-planned from here) to the last
    one its run would have run, or None and why not. A dam put back on its stand is taken
    again (from PICK); a dropped dam ends the task."""
    rest = [p for p in (interrupted.get("remaining") or []) if p in PHASES + REMOVAL]
    if not rest:
        return None, "the run has no phase left to run"
    first, last = rest[0], rest[-1]
    dam = sit["dam"]
    if first in REMOVAL:
        return _resume_removal(first, last, dam, scratch)
    if dam == "loose" and first != "RETRACT":
        return None, "the dam was dropped: the task cannot go on (retract the arm, then start a new scene)"
    if first in ("INSERT", "ATTACH") and dam == "on_stand":
        first = "PICK"
    if first == "PICK" and dam == "held" and "pick_plan" not in scratch:
        return None, "the dam is held, but by no pick of this run; put it back on its stand first"
    if first in ("PERCEIVE", "PLAN_BASE", "NAVIGATE") and (sit["arm_in_manway"] or dam == "held"):
        return None, f"{first} needs the arm out of the man-way and the dam on its stand"
    if first in ("INSERT", "ATTACH") and dam != "held":
        return None, f"{first} needs the dam held; it is {DAM_WORDS.get(dam, dam)}"
    return list(PHASES[PHASES.index(first): PHASES.index(last) + 1]), None


def _resume_removal(first: str, last: str, dam: str, scratch: dict) -> tuple[list[str] | None, str | None]:
    """A removal's resume: REACH and DETACH with the segment on its seat (DETACH again once
    the cups hold it: it finds the seat let go), EXTRACT with it held, PLACE held or
    released on its stand; never with it dropped."""
    if "way_in" not in scratch:
        return None, "the removal's way in is not known to this console (restarted); retract and start anew"
    if dam == "loose":
        return None, "the segment was dropped: the removal cannot go on (retract the arm)"
    if first == "REACH" and dam == "held":
        first = "DETACH"
    need = {"REACH": ("attached",), "DETACH": ("attached", "held"), "EXTRACT": ("held",), "PLACE": ("held", "on_stand")}
    if dam not in need[first]:
        return None, f"{first} needs the segment {' or '.join(DAM_WORDS[d] for d in need[first])}; it is " \
                     f"{DAM_WORDS.get(dam, dam)}"
    return list(REMOVAL[REMOVAL.index(first): REMOVAL.index(last) + 1]), None


class Recovery:
    """Proposes and runs the recoveries of a stopped run (see the module)."""

    def __init__(self, sim: SimLoop, motion: Motion, extras: dict):
        self.sim, self.motion, self.extras = sim, motion, extras

    def situation(self, compartment_w=None) -> dict:
        return situation(self.sim, compartment_w)

    # --- the way back -------------------------------------------------------------------
    def retract_legs(self, q: np.ndarray) -> list[Leg]:
        """Back along the legs the arm followed in the phase (loops cut out), at
        :data:`RECOVERY_SPEED` at most, then a joint move home if that is not where they began."""
        with self.sim.access() as twin:
            home = twin.keyframe_arm_q("home")
        legs = [Leg(leg.qs, leg.margin_m, min(leg.speed, RECOVERY_SPEED), leg.ignore_free_dam, leg.label)
                for leg in back_along(self.motion.trail, q)] if self.motion.trail else []
        end = legs[-1].qs[-1] if legs else np.asarray(q, float)
        if float(distance_rad(end[None], home)[0]) > 1e-4:
            legs.append(Leg(np.array([end, home]), self.motion.margin_m, RECOVERY_SPEED, label="home"))
        return legs

    def _put_back_plan(self, results: dict):
        from manway.twin.transforms import make_transform, planar

        pick = _component(self.extras, "pick")
        per = results.get(Phase.PERCEIVE)
        if per is None:
            raise StateError("putting the dam back needs the perceived compartment (PERCEIVE) of this run")
        comp = per.compartment_w.array()
        m = self.motion
        with m.exclusive(comp) as checker:
            with self.sim.access() as twin:
                t_world_arm, q0 = twin.arm_base_transform(), twin.state().q_ref
                tcp = make_transform(*twin.tcp_pose())
                dam = np.eye(4)
                dam[:3, :3] = twin.data.xmat[twin.ids.dam_body].reshape(3, 3)
                dam[:3, 3] = twin.data.xpos[twin.ids.dam_body]
            from manway.twin.assets_gen import job_stands_c

            return pick.pick.plan_place(checker, t_world_arm, planar(*comp), np.linalg.inv(tcp) @ dam, q0, m.margin_m,
                                        stand=job_stands_c(self.sim.twin.site)[0])

    # --- the offers ---------------------------------------------------------------------
    def offers(self, interrupted: dict | None, results: dict, scratch: dict, compartment_w=None) -> list[dict]:
        """Every recovery, ``available`` or not (with ``why``), checked now against the
        compartment at ``compartment_w`` (the run's perceived): ``{"action", "label",
        "available", "why", "detail", "phases"}``."""
        sit = self.situation(compartment_w)
        out = []
        phases, why = resume_from(interrupted, sit, scratch) if interrupted else (None, "no run was interrupted")
        resume = {"action": "resume", "label": "Resume", "available": phases is not None, "why": why,
                  "detail": None, "phases": phases}
        if phases:
            first = phases[0]
            same = first == (interrupted or {}).get("phase")
            resume["label"] = f"Resume {first}" if same else f"Go on from {first}"
            resume["detail"] = self._resume_detail(first, sit, scratch, results, compartment_w)
            if resume["detail"].get("refused"):
                resume.update(available=False, why=resume["detail"]["refused"])
        out.append(resume)
        retract = {"action": "retract", "label": "Retract home along the path", "available": False,
                   "why": None, "detail": None}
        reaching = (interrupted or {}).get("phase") == "REACH"  # the empty arm on its way in: back along it
        if (sit["dam"] == "attached" and not reaching) or (phases and phases[0] == "RETRACT"):
            retract["why"] = "the dam is on the seat: the way back is the RETRACT phase (Resume)"
        elif sit["arm_home"]:
            retract["why"] = "the arm is at home"
        else:
            try:
                legs = self.retract_legs(np.array(sit["q"]))
                trajs = self.motion.verify_legs(legs, compartment_w)
                retract.update(available=True, detail=_legs_detail(legs, trajs))
            except ManwayError as e:
                retract["why"] = f"no verified way back: {e}"
        out.append(retract)
        put = {"action": "put_back", "label": "Put the dam back on its stand", "available": False,
               "why": None, "detail": None}
        if sit["dam"] != "held":
            put["why"] = f"the dam is {sit['dam_text']}"
        elif sit["arm_in_manway"]:
            put["why"] = "the arm is in the man-way: retract first"
        else:
            try:
                plan = self._put_back_plan(results)
                clear = plan.carry.min_clearance_m if plan.carry is not None else None
                put.update(available=True, detail={"duration_s": round(plan.duration_s, 2),
                                                   "min_clearance_m": None if clear is None else round(clear, 4)})
            except ManwayError as e:
                put["why"] = f"no verified way to the stand: {e}"
        out.append(put)
        recommend(out, sit, interrupted)
        return out

    def _resume_detail(self, first: str, sit: dict, scratch: dict, results: dict, comp=None) -> dict:
        """What a resume of ``first`` would do, the paths it reuses verified now."""
        from manway.server.task.paths import remaining

        q = np.array(sit["q"])
        verify = lambda legs: self.motion.verify_legs(legs, comp)  # noqa: E731
        try:
            if first == "INSERT" and "insert_plan" in scratch and not sit["arm_home"]:
                from manway.server.task.phases.insert import INSERT_SPEED

                traj = scratch["insert_plan"][0]
                legs = remaining([Leg(traj.qs, traj.margin_m, INSERT_SPEED, label="passage")], q)
                trajs = verify(legs) if legs else []
                return {"how": "the rest of the verified passage from here", **_legs_detail(legs, trajs)}
            if first == "PICK" and sit["dam"] == "held":
                from manway.planning.pick import APPROACH_SPEED, DESCENT_SPEED

                plan = scratch["pick_plan"]
                legs = remaining([Leg(plan.lift.qs, plan.lift.margin_m, DESCENT_SPEED * 3, label="lift"),
                                  Leg(plan.carry.qs, plan.carry.margin_m, APPROACH_SPEED, label="carry")], q)
                return {"how": "the rest of the lift and carry from here", **_legs_detail(legs, verify(legs))}
            if first == "RETRACT":
                from manway.server.task.phases.retract import retract_legs

                plan, ins = scratch.get("insert_plan"), results.get(Phase.INSERT)
                path = plan[0].qs if plan is not None else (None if ins is None else np.array(ins.trajectory_q))
                if path is None or sit["arm_home"]:
                    return {"how": "home (a verified joint move)"}
                legs = remaining(retract_legs(path, self.motion.margin_m), q)
                return {"how": "back out along the inserted path from here", **_legs_detail(legs, verify(legs))}
        except ManwayError as e:
            return {"refused": f"no verified way on: {e}"}
        return {"how": f"{first} re-planned from here, verified when it starts"}

    # --- running ------------------------------------------------------------------------
    def retract(self, ctx: PhaseContext) -> dict:
        """Run the way back (see :meth:`retract_legs`); a vacuum left on without a part is
        switched off first."""
        with self.sim.access() as twin:
            if twin.vacuum_on and not twin.state().sealed:
                twin.gripper_off()
            q = twin.state().q
        legs = self.retract_legs(q)
        return self.motion.run_legs(legs, ctx.cancel, ctx.compartment_w)

    def put_back(self, ctx: PhaseContext) -> dict:
        return _component(self.extras, "pick").put_back(ctx)


def _legs_detail(legs: list[Leg], trajs: list) -> dict:
    clear = [t.min_clearance_m for leg, t in zip(legs, trajs, strict=True) if leg.margin_m > 0]
    return {"legs": len(legs), "duration_s": round(float(sum(t.duration_s for t in trajs)), 2),
            "min_clearance_m": round(min(clear), 4) if clear else None}


def _component(extras: dict, name: str):
    from manway.twin.errors import UnavailableError

    comps = extras.get("components")
    if comps is None:
        raise UnavailableError(f"{name} not available: no components loaded")
    return comps.get(name)


def recommend(offers: list[dict], sit: dict, interrupted: dict | None) -> None:
    """Mark the one recovery recommended now (``recommended``, ``because``), safest first:
    out of the man-way before anything else; after a fault, the dam back on its stand (the
    cause is not known to be gone); after an operator's stop or a lost link, go on."""
    by = {o["action"]: o for o in offers if o["available"]}
    cause = (interrupted or {}).get("cause")
    if "retract" in by and sit.get("arm_in_manway"):
        pick = "retract", ("the arm is in the man-way: backing out along its verified path leaves it where it was "
                           "before INSERT; resume or put the dam back from there")
    elif "put_back" in by and cause == "fault":
        pick = "put_back", "a fault stopped the run and its cause may remain: put the dam down before trying again"
    elif "resume" in by:
        pick = "resume", "the stop was not a fault: the run goes on from here, every path verified again first"
    elif "put_back" in by:
        pick = "put_back", "the run cannot go on from here: the dam goes back on its stand"
    elif "retract" in by:
        pick = "retract", "the run cannot go on from here: the arm goes home along its verified path"
    else:
        return
    by[pick[0]].update(recommended=True, because=pick[1])
