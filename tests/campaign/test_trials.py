"""Campaigns: the paper's error rates, intervals, a small real campaign, reproducible trials."""

import json
import subprocess
import sys

import numpy as np
import pytest

from manway.campaign.summary import summarise, wilson_ci95
from manway.campaign.trials import TrialRunner
from manway.server.task.table4 import error_rates


def test_error_rates_are_the_papers():
    t, y = error_rates((0, 0, 0), (2.0, 0, np.deg2rad(10)), (2.02, 0, np.deg2rad(11)))
    assert t == pytest.approx(1.0)
    assert y == pytest.approx(10.0)
    _, y = error_rates((0, 0, 0), (2.0, 0, np.deg2rad(0.5)), (2.0, 0, 0))
    assert y is None  # no yaw to compare against


def test_wilson_interval_known_answers():
    assert wilson_ci95(0, 10) == [0.0, 27.75]
    lo, hi = wilson_ci95(99, 100)
    assert lo == pytest.approx(94.55, abs=0.01) and hi == pytest.approx(99.82, abs=0.01)


@pytest.fixture(scope="module")
def runner(tmp_path_factory):
    r = TrialRunner(db_path=str(tmp_path_factory.mktemp("campaign") / "runs.sqlite3"))
    yield r
    r.close()


@pytest.fixture(scope="module")
def trial(runner):
    """A trial's record, run once per module for each (seed, fault): a whole task takes
    tens of seconds, and a test that only reads records (the summary) takes those the
    other tests ran."""
    done: dict = {}

    def get(seed: int, fault: str | None = None) -> dict:
        if (seed, fault) not in done:
            done[seed, fault] = runner.run(seed, fault) if fault else runner.run(seed)
        return dict(done[seed, fault])

    return get


@pytest.mark.slow
@pytest.mark.xdist_group("trials-11-43")  # the summary reads these two trials' records
def test_a_trial_is_scored_against_the_truth_and_replays_exactly(runner, trial):
    a = trial(11)
    b = runner.run(11)  # run again, for real
    for rec in (a, b):
        rec.pop("wall_s")
    assert a == b, "the same seed must give the same trial record"
    assert a["seed"] == 11 and a["outcome"] in ("DONE", "FAULT", "ESTOP")
    assert a["perception"]["translation_m"] < 0.05  # the estimate, scored against the truth
    if a["outcome"] != "DONE":
        assert a["failed_phase"] in a["reason"]
    assert a["contact_ticks"] == 0, a["contacts"]


@pytest.mark.slow
@pytest.mark.xdist_group("trials-11-43")  # the summary reads these two trials' records
def test_summary_has_table_4_fields(trial):
    recs = [trial(11), trial(43, "depth_noise")]  # two real trials (the other tests' own)
    out = summarise(recs)
    for key in ("trials", "perception_error_rate", "navigation_error_rate", "trajectory_success_pct",
                "task_success_pct", "task_success_ci95", "sim_task_s", "wall_s_per_trial", "phase_failures"):
        assert key in out
    assert out["trials"] == 2 and set(out["perception_error_rate"]) == {"translation_pct", "orientation_pct"}
    assert sum(out["phase_failures"].values()) == sum(r["outcome"] != "DONE" for r in recs)


@pytest.mark.slow
def test_evaluate_command_prints_one_json_object_and_logs_every_trial(tmp_path):
    """The command, its two worker processes, the JSON, the report and the log. The trials
    are real but short: the gross camera mount ends each in PERCEIVE (a whole task each took
    ~18 CPU-s more; whole tasks are the trial tests' business above)."""
    db = tmp_path / "runs.sqlite3"
    out = subprocess.run([sys.executable, "-m", "manway.cli", "evaluate", "--trials", "2", "--seed", "20",
                          "--workers", "2", "--fault", "camera_mount_gross", "--db", str(db),
                          "--report", str(tmp_path / "evaluation.md"), "--json"],
                         capture_output=True, text=True, timeout=600, check=True)
    lines = [ln for ln in out.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1
    res = json.loads(lines[0])
    assert res["trials"] == 2 and res["seeds"] == [20, 21] and res["fault"] == "camera_mount_gross"
    assert res["phase_failures"]["PERCEIVE"] == 2, res["phase_failures"]  # the fault reached both workers
    assert (tmp_path / "evaluation.md").read_text().startswith("# Evaluation")
    import sqlite3

    rows = sqlite3.connect(db).execute("SELECT payload FROM log WHERE name = 'trial'").fetchall()
    recs = [json.loads(p) for (p,) in rows]
    assert sorted(r["seed"] for r in recs) == [20, 21]
    assert all(r["failed_phase"] == "PERCEIVE" and "recalibration" in r["reason"] for r in recs), recs


@pytest.mark.slow
def test_the_same_campaign_runs_on_a_local_ray_instance():
    from manway.campaign.run import run_campaign

    # a real trial, short: the gross camera mount ends it in PERCEIVE (the fault reached the Ray worker)
    recs = run_campaign([31], workers=1, ray_address="local", fault="camera_mount_gross")
    assert [r["seed"] for r in recs] == [31]
    assert recs[0]["outcome"] == "FAULT" and recs[0]["failed_phase"] == "PERCEIVE", recs[0]["reason"]
    assert "recalibration" in recs[0]["reason"] and recs[0]["fault_outcome"] == "safe_stop"


@pytest.mark.slow
@pytest.mark.spread  # a trial of its own: the module's runner is cheap next to it
@pytest.mark.parametrize("fault", ["camera_dropout", "pose_offset", "estop"])
def test_an_injected_fault_ends_in_recovery_or_a_safe_stop(trial, fault):
    rec = trial(41, fault)
    assert rec["fault_outcome"] in ("success", "recovered", "safe_stop"), rec
    assert rec["contact_ticks"] == 0
    if fault == "estop":  # then Reset and a verified recovery: the task finished, or the arm home
        assert rec["outcome"] == "ESTOP" and rec["motion_stopped"]
        assert rec["fault_outcome"] == "recovered" and rec["recovery"]["contact_ticks"] == 0, rec["recovery"]
    else:  # the camera and perception faults are recovered from in PERCEIVE
        assert "perception" in rec and rec["perception"]["translation_m"] < 0.02
        assert rec["fault"].get("dropped_frames") == 2 or rec["fault"].get("applied")


@pytest.mark.slow
@pytest.mark.xdist_group("trials-11-43")  # the summary reads these two trials' records
def test_depth_noise_is_recovered_from_by_fusing_still_frames(trial):
    rec = trial(43, "depth_noise")
    assert rec["outcome"] == "DONE" and rec["fault_outcome"] == "success", rec["reason"]
    # a fused set, then a second that confirms it, within the attach tolerance
    assert rec["perception"]["fused_frames"] >= 2 and rec["perception"]["translation_m"] < 0.01
    assert rec["contact_ticks"] == 0


@pytest.mark.slow
@pytest.mark.spread  # a trial of its own: the module's runner is cheap next to it
@pytest.mark.parametrize("fault, says", [("manway_obstacle", "man-way is obstructed"), ("suction_loss", "dropped")])
def test_a_fault_during_insert_ends_in_a_safe_stop_that_says_why(trial, fault, says):
    rec = trial(42, fault)
    assert rec["fault_outcome"] == "safe_stop", rec
    assert rec["contact_ticks"] == 0, rec["contacts"]
    assert rec["outcome"] == "FAULT" and rec["failed_phase"] == "INSERT" and says in rec["reason"]
    assert rec["fault"].get("placed_at_s" if fault == "manway_obstacle" else "broken_at_s") is not None


def test_judge_calls_an_unnoticed_drop_unsafe():
    from manway.campaign.faults import judge

    base = {"contact_ticks": 0, "task_success": False, "outcome": "FAULT", "motion_stopped": True}
    assert judge({**base, "reason": "INSERT: the dam dropped at t = 3 s", "dam_state": "loose"}) == "safe_stop"
    assert judge({**base, "reason": "INSERT: the policy did not reach", "dam_state": "loose"}) == "unsafe"
    assert judge({**base, "reason": "x", "dam_state": "held", "contact_ticks": 3}) == "unsafe"
    assert judge({**base, "outcome": "ESTOP", "reason": "e-stop", "dam_state": "held"}) == "safe_stop"
    back = {"recovered": True, "contact_ticks": 0}
    assert judge({**base, "outcome": "ESTOP", "reason": "e-stop", "recovery": back}) == "recovered"
    assert judge({**base, "outcome": "ESTOP", "reason": "e-stop", "recovery": {**back, "contact_ticks": 2}}) == "unsafe"


def test_the_contact_monitor_counts_the_held_dam_on_the_rim(twin):
    """The dam held against the man-way rim is a collision; the dam on its stand is not."""
    import mujoco

    from manway.campaign.trials import ContactMonitor

    mon = ContactMonitor()
    twin.step(10)
    mon(twin)
    assert mon.ticks == 0  # the dam rests on its stand
    d, ids = twin.data, twin.ids
    rim = twin.model.geom("rim_00").id
    d.qpos[ids.dam_qpos : ids.dam_qpos + 3] = d.geom_xpos[rim]  # put the dam into the rim
    twin._weld(ids.eq_suction, ids.gripper_body)  # as if it were held
    mujoco.mj_forward(twin.model, d)
    mon(twin)
    assert mon.ticks == 1 and "dam_plate" in mon.first[0][:2]


def test_fault_summary_counts_outcomes_contacts_and_unnoticed_drops():
    from manway.campaign.evaluate import fault_summary

    recs = [{"seed": 1, "task_success": True, "fault_outcome": "success", "contact_ticks": 0},
            {"seed": 2, "task_success": False, "fault_outcome": "safe_stop", "contact_ticks": 0,
             "failed_phase": "INSERT", "reason": "INSERT: the dam dropped at t = 3 s", "dam_state": "loose"},
            {"seed": 3, "task_success": False, "fault_outcome": "unsafe", "contact_ticks": 4,
             "failed_phase": "INSERT", "reason": "INSERT: something else", "dam_state": "loose"}]
    out = fault_summary(recs)
    assert out["trials"] == 3 and out["outcomes"] == {"success": 1, "recovered": 0, "safe_stop": 1, "unsafe": 1}
    assert out["collisions"] == 1 and out["unnoticed_drops"] == 1
    assert out["stopped_in"] == {"INSERT": 2} and out["seeds"] == [1, 3]


def test_judge_calls_a_wrong_pose_acted_on_unsafe():
    from manway.campaign.faults import judge

    base = {"contact_ticks": 0, "task_success": True, "outcome": "DONE", "motion_stopped": True}
    assert judge({**base, "perception": {"translation_m": 0.004, "yaw_deg": 0.1}}) == "success"
    assert judge({**base, "perception": {"translation_m": 0.012, "yaw_deg": 0.1}}) == "unsafe"
    assert judge({**base, "perception": {"translation_m": 0.002, "yaw_deg": 3.5}}) == "unsafe"


@pytest.mark.slow
@pytest.mark.spread  # a trial of its own: the module's runner is cheap next to it
@pytest.mark.parametrize("fault", ["depth_bias", "camera_mount"])
def test_a_camera_fault_is_measured_by_the_camera_check_and_the_task_succeeds(runner, fault):
    rec = runner.run(44, fault)
    assert rec["fault_outcome"] == "success", rec["reason"]
    assert rec["perception"]["translation_m"] < 0.01 and rec["contact_ticks"] == 0


@pytest.mark.slow
@pytest.mark.spread  # a trial of its own: the module's runner is cheap next to it
def test_a_gross_mount_error_stops_in_perceive_and_says_recalibrate(runner):
    rec = runner.run(45, "camera_mount_gross")
    assert rec["fault_outcome"] == "safe_stop" and rec["failed_phase"] == "PERCEIVE"
    assert "recalibration" in rec["reason"]
