"""Campaigns: the whole task over many randomised scenes, scored against the twin's truth.

Each trial runs headless through the same :class:`server.console.Console` and task state
machine the operator console uses, in lockstep simulation (time advances only while the
task waits), so a trial's record is reproduced exactly from its seed. The phases act on
their own estimates; the twin's ground truth is read here for scoring only. Trials run in
worker processes on the local cores, or on a Ray cluster.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from server.table4 import error_rates
from server.task import PHASES
from twin import constants as c
from twin.transforms import wrap_angle

PAPER = {"perception_translation_pct": 4.66, "perception_orientation_pct": 2.16,
         "navigation_translation_pct": 0.95, "navigation_orientation_pct": 4.49,
         "trajectory_success_pct": 100.0, "task_success_pct": 92.0}
TRIAL_TIMEOUT_S = 900.0
SETTLE_S = 1.0  # simulated time stepped after the task ends, before scoring


def wilson_ci95(k: int, n: int) -> list[float]:
    """95 % Wilson score interval of a success rate k / n, in percent."""
    if n == 0:
        return [0.0, 100.0]
    z = 1.959963984540054
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return [round(100 * max(0.0, mid - half), 2), round(100 * min(1.0, mid + half), 2)]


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

    def __init__(self, db_path: str | None = None, perception_method: str = "hybrid"):
        os.environ.setdefault("MUJOCO_GL", "egl")
        from server.components import load_components
        from server.console import Console
        from server.settings import Settings

        db = db_path or str(Path(tempfile.mkdtemp(prefix="manway-trial-")) / "runs.sqlite3")
        self.settings = Settings(realtime_factor=0.0, lockstep=True, viewer=False, db_path=db,
                                 token="campaign-" + os.urandom(8).hex(), perception_method=perception_method)
        self.console = Console(self.settings, load_components(perception_method))
        self.console.start()
        self.monitor = ContactMonitor()
        self.console.sim.on_step.append(self.monitor)

    def run(self, seed: int, fault: str = "none") -> dict:
        from server.faults import FaultInjector, judge

        con = self.console
        if con.machine.state.value != "IDLE":
            con.reset()
        con.reset_scene(int(seed))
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
        rec["fault_outcome"] = judge(rec)
        return rec

    def close(self) -> None:
        self.console.close()


def score_trial(seed, task, truth_c, start, base_final, dam_state, attach_err, sim_s, wall_s,
                contact_ticks, contacts, finished) -> dict:
    """The trial record: outcome, failed phase, errors against the truth, times."""
    from planning import irm

    res = task["results"]
    state = task["state"]
    failed = None if state == "DONE" else next((p for p in PHASES if p not in res), None)
    rec = {"seed": int(seed), "outcome": state, "reason": task.get("fault_reason"), "failed_phase": failed,
           "finished": bool(finished), "sim_task_s": round(float(sim_s), 3), "wall_s": round(float(wall_s), 3),
           "contact_ticks": int(contact_ticks), "contacts": contacts, "dam_state": dam_state,
           "attach_error_m": round(float(attach_err[0]), 5), "attach_error_deg": round(float(attach_err[1]), 4)}
    per = res.get("PERCEIVE")
    if per:
        est = np.array(per["compartment_w"])
        t_rate, y_rate = error_rates(start, truth_c, est)
        rec["perception"] = {"translation_m": round(float(np.hypot(*(est[:2] - truth_c[:2]))), 5),
                             "yaw_deg": round(abs(np.degrees(float(wrap_angle(est[2] - truth_c[2])))), 4),
                             "translation_pct": round(t_rate, 4),
                             "orientation_pct": None if y_rate is None else round(y_rate, 4),
                             "fitness": per.get("fitness"), "rmse_m": per.get("rmse_m"),
                             "fused_frames": per.get("fused_frames", 0)}
    nav = res.get("NAVIGATE")
    if nav:
        goal, final = np.array(nav["goal_w"]), np.array(base_final)
        t_rate, y_rate = error_rates(start, goal, final)
        true_goal = irm.world_base_pose(truth_c, np.array(res["PLAN_BASE"]["b_opt_c"]))
        rec["navigation"] = {"translation_m": round(float(np.hypot(*(final[:2] - goal[:2]))), 5),
                             "yaw_deg": round(abs(np.degrees(float(wrap_angle(final[2] - goal[2])))), 4),
                             "translation_pct": round(t_rate, 4),
                             "orientation_pct": None if y_rate is None else round(y_rate, 4),
                             "placement_vs_true_b_opt_m": round(float(np.hypot(*(final[:2] - true_goal[:2]))), 5)}
    rec["trajectory_success"] = "INSERT" in res and contact_ticks == 0
    rec["task_success"] = state == "DONE" and dam_state == "attached" and contact_ticks == 0
    return rec


# --- running many ---------------------------------------------------------------------------
_RUNNER: TrialRunner | None = None


def _init_worker(perception_method: str, fault: str = "none") -> None:
    global _RUNNER
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    _RUNNER = TrialRunner(perception_method=perception_method)
    _RUNNER.fault = fault


def _run_one(seed: int) -> dict:
    assert _RUNNER is not None
    try:
        return _RUNNER.run(seed, getattr(_RUNNER, "fault", "none"))
    except Exception as e:  # a trial that breaks the harness is a failed trial, with its reason
        return {"seed": int(seed), "outcome": "ERROR", "reason": f"{type(e).__name__}: {e}", "failed_phase": None,
                "task_success": False, "trajectory_success": False, "contact_ticks": 0, "sim_task_s": None,
                "wall_s": None}


def run_campaign(seeds: list[int], workers: int = 2, perception_method: str = "hybrid",
                 ray_address: str | None = None, progress=None, fault: str = "none") -> list[dict]:
    """Run the trials of ``seeds``; ``progress(record)`` is called as each one ends."""
    records: list[dict] = []
    if ray_address:
        return _run_ray(seeds, workers, perception_method, ray_address, progress, fault)
    if workers <= 1:
        _init_worker(perception_method, fault)
        for s in seeds:
            records.append(_run_one(s))
            if progress:
                progress(records[-1])
        return records
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # GL contexts and threads do not survive a fork
    with ctx.Pool(workers, initializer=_init_worker, initargs=(perception_method, fault)) as pool:
        for rec in pool.imap_unordered(_run_one, seeds):
            records.append(rec)
            if progress:
                progress(rec)
    return sorted(records, key=lambda r: r["seed"])


def _run_ray(seeds, workers, perception_method, address, progress, fault="none") -> list[dict]:
    import ray

    if address == "local":
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    else:
        ray.init(address=address, log_to_driver=False)

    @ray.remote(num_cpus=1)
    class Worker:
        def __init__(self, method, fault):
            _init_worker(method, fault)

        def run(self, seed):
            return _run_one(seed)

    try:
        actors = [Worker.remote(perception_method, fault) for _ in range(workers)]
        pending = {actors[i % workers].run.remote(s): s for i, s in enumerate(seeds)}
        records = []
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                pending.pop(ref)
                records.append(ray.get(ref))
                if progress:
                    progress(records[-1])
        return sorted(records, key=lambda r: r["seed"])
    finally:
        ray.shutdown()


def _stats(values) -> dict:
    v = [x for x in values if x is not None]
    if not v:
        return {"mean": None, "median": None, "max": None, "n": 0}
    return {"mean": round(float(np.mean(v)), 5), "median": round(float(np.median(v)), 5),
            "max": round(float(np.max(v)), 5), "n": len(v)}


def summarise(records: list[dict]) -> dict:
    """The campaign's JSON: Table 4's rows, absolute errors, failures, times, intervals."""
    n = len(records)
    per = [r["perception"] for r in records if "perception" in r]
    nav = [r["navigation"] for r in records if "navigation" in r]
    traj_k = sum(bool(r.get("trajectory_success")) for r in records)
    before_insert = ("PERCEIVE", "PLAN_BASE", "NAVIGATE", "PICK")
    reached_insert = sum(1 for r in records if r.get("failed_phase") not in before_insert)
    task_k = sum(bool(r.get("task_success")) for r in records)
    failures: dict[str, int] = {p: 0 for p in PHASES}
    for r in records:
        if r.get("failed_phase"):
            failures[r["failed_phase"]] += 1
    failures["harness"] = sum(1 for r in records if r.get("outcome") == "ERROR")
    done = [r for r in records if r.get("outcome") == "DONE"]

    def mean(rows, key):
        v = [x[key] for x in rows if x.get(key) is not None]
        return round(float(np.mean(v)), 4) if v else None

    return {
        "trials": n,
        "perception_error_rate": {"translation_pct": mean(per, "translation_pct"),
                                  "orientation_pct": mean(per, "orientation_pct")},
        "navigation_error_rate": {"translation_pct": mean(nav, "translation_pct"),
                                  "orientation_pct": mean(nav, "orientation_pct")},
        "trajectory_success_pct": round(100 * traj_k / max(reached_insert, 1), 2),
        "task_success_pct": round(100 * task_k / max(n, 1), 2),
        "task_success_ci95": wilson_ci95(task_k, n),
        "trajectory_success_ci95": wilson_ci95(traj_k, reached_insert),
        "sim_task_s": {k: v for k, v in _stats([r["sim_task_s"] for r in done]).items() if k in ("median", "max")},
        "wall_s_per_trial": {k: v for k, v in _stats([r["wall_s"] for r in records]).items()
                             if k in ("median", "max")},
        "phase_failures": failures,
        "absolute_errors": {
            "perception_translation_m": _stats([p["translation_m"] for p in per]),
            "perception_yaw_deg": _stats([p["yaw_deg"] for p in per]),
            "navigation_translation_m": _stats([x["translation_m"] for x in nav]),
            "navigation_yaw_deg": _stats([x["yaw_deg"] for x in nav]),
            "placement_vs_true_b_opt_m": _stats([x["placement_vs_true_b_opt_m"] for x in nav]),
            "attach_error_m": _stats([r.get("attach_error_m") for r in done]),
        },
        "collisions": sum(1 for r in records if r.get("contact_ticks")),
        "fault_outcomes": {k: sum(1 for r in records if r.get("fault_outcome") == k)
                           for k in ("success", "safe_stop", "unsafe")},
        "unnoticed_drops": sum(1 for r in records if r.get("dam_state") == "loose"
                               and "drop" not in str(r.get("reason")) and r.get("outcome") != "ESTOP"),
        "faster_than_real_time": sum(1 for r in records if r.get("wall_s") and r.get("sim_task_s")
                                     and r["wall_s"] < r["sim_task_s"]),
        "paper": PAPER,
    }
