"""One trial: the whole task on one randomised scene, scored against the twin's truth.

Each trial runs headless through the same :class:`server.task.console.Console` and task state
machine the operator console uses, in lockstep simulation (time advances only while the
task waits), so a trial's record is reproduced exactly from its seed. The phases act on
their own estimates; the twin's ground truth is read here for scoring only. Trials run in
worker processes or on Ray (:mod:`manway.campaign.run`); :mod:`manway.campaign.summary` sums them up.
"""

from __future__ import annotations

import os
import re
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from manway.server.task.models import PHASES, Phase, TaskStatus
from manway.server.task.table4 import error_rates
from manway.twin import constants as c
from manway.twin.transforms import planar_error

TRIAL_TIMEOUT_S = 900.0
SETTLE_S = 1.0  # simulated time stepped after the task ends, before scoring


@dataclass
class ContactMonitor:
    """Counts physics steps in which the robot or the held dam touch the environment
    (compartment, stand, floor) or the arm touches the dam; the gripper on the dam (the
    grip) and the dam on its stand are not collisions."""

    ticks: int = 0
    first: list = field(default_factory=list)

    def __call__(self, twin) -> None:
        d, m, ids = twin.data, twin.model, twin.ids
        if not d.ncon:
            return
        robot = self._robot if hasattr(self, "_robot") else self._init(twin)
        held = bool(d.eq_active[ids.eq_suction])
        for k in range(d.ncon):
            g1, g2 = int(d.contact.geom1[k]), int(d.contact.geom2[k])
            b1, b2 = m.geom_bodyid[g1], m.geom_bodyid[g2]
            r1, r2 = robot[g1], robot[g2]
            dam1, dam2 = b1 == ids.dam_body, b2 == ids.dam_body
            if r1 and r2:
                continue  # self-contacts are the collision query's business
            if (dam1 and self._tool[g2]) or (dam2 and self._tool[g1]):
                continue  # the gripper on the dam is the grip
            if (dam1 and g2 == self._stand) or (dam2 and g1 == self._stand):
                continue  # the dam on its stand, picked or put down
            if (r1 or r2) or (held and (dam1 or dam2)):
                self.ticks += 1
                if len(self.first) < 3:
                    self.first.append((m.geom(g1).name, m.geom(g2).name, round(float(d.time), 3)))
                return

    def _init(self, twin):
        m = twin.model
        self._robot = np.zeros(m.ngeom, bool)
        self._robot[twin.ids.robot_geoms] = True
        grip = twin.ids.gripper_body
        tool_bodies = {b for b in range(m.nbody) if b == grip or m.body_parentid[b] == grip}
        self._tool = np.array([m.geom_bodyid[g] in tool_bodies for g in range(m.ngeom)])
        self._stand = m.geom("dam_stand").id  # a geom of the compartment body: compare geoms
        return self._robot


class TrialRunner:
    """One console (twin, loop, models, task machine) that runs trial after trial."""

    def __init__(self, db_path: str | None = None, perception_method: str = "hybrid", scene: str = "nominal",
                 plant: dict | None = None):
        os.environ.setdefault("MUJOCO_GL", "egl")
        from manway.server.settings import Settings
        from manway.server.task.components import load_components
        from manway.server.task.console import Console

        db = db_path or str(Path(tempfile.mkdtemp(prefix="manway-trial-")) / "runs.sqlite3")
        self.settings = Settings(realtime_factor=0.0, lockstep=True, viewer=False, db_path=db,
                                 token="campaign-" + os.urandom(8).hex(), perception_method=perception_method,
                                 scene=scene, **(plant or {}))  # plant: the twin as-built (FAULT_PLANT)
        self.console = Console(self.settings, load_components(perception_method, self.settings.site,
                                                              self.settings.site_manway))
        self.console.start()
        self.monitor = ContactMonitor()
        self.console.sim.on_step.append(self.monitor)

    def run(self, seed: int, fault: str = "none") -> dict:
        from manway.campaign.faults import FaultInjector, judge

        con = self.console
        if con.machine.state.value == "ESTOP":
            con.reset()  # releases the latch; the new scene ends the run, wherever the arm was
        con.reset_scene(int(seed), new_trial=True)  # the whole simulated scene anew, wherever the arm was
        injector = FaultInjector(con, fault, int(seed))
        injector.arm()
        self.monitor.ticks, self.monitor.first = 0, []
        with con.sim.access() as twin:
            scenario = twin.scenario
            truth_c = np.array(scenario.compartment_pose)
            start = np.array(scenario.robot_start)
        t0 = time.perf_counter()
        try:
            con.task_run(wait=False)
            finished = con.machine.wait(TRIAL_TIMEOUT_S)
        finally:
            injector.disarm()
        wall = time.perf_counter() - t0
        task = con.task()
        with con.sim.access() as twin:
            sim_s = twin.time
            twin.step(int(SETTLE_S / c.TIMESTEP_S))  # the aftermath: does it stay stopped, stay put
            dam_state = twin.dam_state()
            base_final = twin.base_pose()
            attach_err = twin.attach_error()
            st = twin.state()
            stopped = bool(np.abs(st.qdot).max() < 0.01 and np.abs(st.base_twist).max() < 1e-6)
        rec = score_trial(seed, task, truth_c, start, base_final, dam_state, attach_err, sim_s, wall,
                          self.monitor.ticks, list(self.monitor.first), finished)
        rec["motion_stopped"] = stopped
        if rec["outcome"] == "ESTOP" and not rec["reason"]:
            rec["reason"] = f"e-stop during {injector.injected.get('sent_in', '?')}"
        rec["fault"] = injector.injected
        if rec["outcome"] == "ESTOP" and stopped and fault == "estop":
            rec["recovery"] = self.recover(seed)
        rec["fault_outcome"] = judge(rec)
        return rec

    def recover(self, seed: int) -> dict:
        """After the e-stop: Reset (the latch released, nothing moves), then the verified
        recovery an operator would choose, drawn from the seed among those offered: *resume*
        (the interrupted phase re-planned, then the rest of the task), or *home* (retract
        along the reversed path if the arm is out, then put the dam back on its stand if it
        is held). Recovered when the resumed task is DONE with the dam on the seat, or the
        arm is home with the dam on its stand (or seat); in both cases with no contact."""
        con = self.console
        m = con.machine
        con.reset()
        m.wait_offers(60.0)
        rng = np.random.default_rng(int(seed) + 777)
        way = "resume" if rng.random() < 0.5 else "home"
        steps, why = [], None
        ticks0 = self.monitor.ticks

        def offered(action):
            offers = {o["action"]: o for o in (m.wait_offers(60.0) or [])}
            return offers.get(action, {"available": False, "why": "not offered"})

        def run(action):
            con.task_recover(action)
            m.wait(TRIAL_TIMEOUT_S)
            steps.append({"action": action, "state": m.state.value, "reason": m.fault_reason})
            return m.state.value

        try:
            first = offered("resume")
            if way == "resume" and not first["available"]:
                way, why = "home", first["why"]
            if way == "resume":
                run("resume")
            else:
                if offered("retract")["available"]:
                    run("retract")
                if m.state.value == "STOPPED" and offered("put_back")["available"]:
                    run("put_back")
        except Exception as e:  # noqa: BLE001 - a refused recovery is recorded, not fatal
            steps.append({"error": str(e)})
        sit = m.recovery.situation(m.compartment_w())
        with con.sim.access() as twin:
            twin.step(int(SETTLE_S / c.TIMESTEP_S))
            dam = twin.dam_state()
        contacts = self.monitor.ticks - ticks0
        if way == "resume":
            ok = m.state.value == "DONE" and dam == "attached"
        else:
            ok = sit["arm_home"] and dam in ("on_stand", "attached")
        return {"way": way, "because": why, "steps": steps, "final_state": m.state.value, "arm_home": sit["arm_home"],
                "dam_state": dam, "contact_ticks": contacts, "recovered": bool(ok and contacts == 0)}

    def close(self) -> None:
        self.console.close()


def _no_run(source: str) -> str:
    """``source`` without the run's number ("measured in run 7: pose" -> "measured: pose")."""
    return re.sub(r" in run \d+", "", source)


def score_trial(seed, task: TaskStatus, truth_c, start, base_final, dam_state, attach_err, sim_s, wall_s,
                contact_ticks, contacts, finished) -> dict:
    """The trial record: outcome, failed phase, errors against the truth, times. ``task``
    is the machine's status at the end, its results the phases' own models."""
    from manway.planning import irm

    res = task.results
    state = task.state.value
    failed = None if state == "DONE" else next((p.value for p in PHASES if p not in res), None)
    rec = {"seed": int(seed), "outcome": state, "reason": task.fault_reason, "failed_phase": failed,
           "finished": bool(finished), "sim_task_s": round(float(sim_s), 3), "wall_s": round(float(wall_s), 3),
           "contact_ticks": int(contact_ticks), "contacts": contacts, "dam_state": dam_state,
           "attach_error_m": round(float(attach_err[0]), 5), "attach_error_deg": round(float(attach_err[1]), 4)}
    per = res.get(Phase.PERCEIVE)
    if per:
        est = per.compartment_w.array()
        t_rate, y_rate = error_rates(start, truth_c, est)
        err = planar_error(est, truth_c)
        rec["perception"] = {"translation_m": round(err.translation_m, 5), "yaw_deg": round(err.yaw_deg, 4),
                             "translation_pct": round(t_rate, 4),
                             "orientation_pct": None if y_rate is None else round(y_rate, 4),
                             "fitness": per.fitness, "rmse_m": per.rmse_m, "fused_frames": per.fused_frames}
    nav = res.get(Phase.NAVIGATE)
    if nav:
        goal, final = nav.goal_w.array(), np.array(base_final)
        t_rate, y_rate = error_rates(start, goal, final)
        true_goal = irm.world_base_pose(truth_c, res[Phase.PLAN_BASE].b_opt_c.array())
        err = planar_error(final, goal)
        rec["navigation"] = {"translation_m": round(err.translation_m, 5), "yaw_deg": round(err.yaw_deg, 4),
                             "translation_pct": round(t_rate, 4),
                             "orientation_pct": None if y_rate is None else round(y_rate, 4),
                             "placement_vs_true_b_opt_m": round(planar_error(final, true_goal).translation_m, 5)}
    if per and per.plant_model is not None:  # what the run knew of the plant, and what it verified on
        pm = per.plant_model
        # the geometry and what was measured, not the run's number: a trial replays to the same record
        rec["plant_model"] = {"geometry_id": pm.geometry_id, "source": _no_run(pm.source),
                              "manway_diameter_m": pm.manway_diameter_m.value,
                              "manway_source": _no_run(pm.manway_diameter_m.source),
                              "opening_diameter_m": pm.opening_diameter_m,
                              "manway_z_m": pm.manway_z_m.value, "wall_faces_x_m": list(pm.wall_faces_x_m)}
    ins = res.get(Phase.INSERT)
    rec["method_used"] = ins.method_used if ins else None  # what carried the dam (None: no INSERT)
    if ins:
        rec["insert_attach_error_m"] = round(float(ins.attach_error_m), 5)  # the truth where INSERT ended
    att = res.get(Phase.ATTACH)
    if att and att.seat_look is not None:  # ATTACH's own estimates, beside the truth above
        look = att.seat_look
        rec["attach_estimate"] = {"seated_m": round(att.estimated_error_m, 5),
                                  "seated_deg": round(att.estimated_error_deg, 4),
                                  "insert_end_seen_m": round(look.measured_error_m, 5),
                                  "insert_end_pose_chain_m": round(look.pose_chain_error_m, 5),
                                  "seat_points": look.points, "edges": sorted(look.edges)}
    rec["trajectory_success"] = Phase.INSERT in res and contact_ticks == 0
    rec["task_success"] = state == "DONE" and dam_state == "attached" and contact_ticks == 0
    return rec

