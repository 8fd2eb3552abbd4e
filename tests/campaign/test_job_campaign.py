"""``manway evaluate --job install``: a short real campaign of whole jobs on the two-segment
testbed (twin/sites/testbed_two.toml), one worker: each job's record (every segment scored
on the truth, contacts, stops, times) and Table 4 per job; the refusals in words."""

import json
import sqlite3
import subprocess
import sys

import pytest

from manway.campaign.evaluate import evaluate
from manway.campaign.jobs import summarise_jobs, table4_job
from manway.twin import constants as c
from manway.twin.errors import InvalidInputError


def test_a_job_campaign_refuses_what_it_cannot_run_in_words():
    with pytest.raises(InvalidInputError, match="only 'install' jobs run yet"):
        evaluate(trials=1, job="remove")
    with pytest.raises(InvalidInputError, match=r"job must be one of \['install', 'remove', 'full'\]"):
        evaluate(trials=1, job="dance")
    with pytest.raises(InvalidInputError, match="injects no fault yet"):
        evaluate(trials=1, job="install", fault="estop")


@pytest.mark.slow
def test_two_install_jobs_of_testbed_two_are_scored_per_segment_and_summed_up_as_table_4(tmp_path):
    db = tmp_path / "runs.sqlite3"
    out = subprocess.run([sys.executable, "-m", "manway.cli", "evaluate", "--job", "install", "--site", "testbed_two",
                          "--trials", "2", "--seed", "3", "--workers", "1", "--db", str(db), "--json"],
                         capture_output=True, text=True, timeout=1500)
    assert out.returncode == 0, out.stderr[-3000:]
    lines = [ln for ln in out.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1
    res = json.loads(lines[0])
    recs = res["records"]
    print("jobs:", [(r["seed"], r["job_state"], r["segments"], r["job_sim_s"], r["job_wall_s"]) for r in recs])
    assert res["jobs"] == 2 and res["seeds"] == [3, 4] and res["site"]["name"] == "testbed_two"
    assert [r["seed"] for r in recs] == [3, 4] and [r["job_id"] for r in recs] == [1, 2]
    for r in recs:
        assert r["job"] == "install" and r["steps"] == 11 and [s["segment"] for s in r["segments"]] == [0, 1]
        for s in r["segments"]:  # scored on the truth: seated means within the tolerance of its own seat
            if s["seated"]:
                assert s["seating_error_m"] <= c.ATTACH_TOL_M and s["seating_error_deg"] <= c.ATTACH_TOL_DEG, s
        assert r["job_success"] == (r["job_state"] == "done" and all(s["seated"] for s in r["segments"])
                                    and r["contact_ticks"] == 0)
        assert r["operator_stops"] == 0  # nobody stopped these jobs
        assert r["job_sim_s"] > 0 and r["job_wall_s"] > 0
        if r["job_state"] != "done":  # a job that did not finish says where and why, and it is not a success
            assert r["stopped_at"] and r["job_reason"] and r["other_stops"] >= 1 and not r["job_success"], r
            assert r["steps_done"] < 11
        else:
            assert r["steps_done"] == 11 and r["stopped_at"] is None
    # the summary is the records' (Table 4 per job)
    seated = [s for r in recs for s in r["segments"] if s["seated"]]
    assert res["segments"] == 4 and res["segment_success_pct"] == round(100 * len(seated) / 4, 2)
    assert res["job_success_pct"] == round(100 * sum(r["job_success"] for r in recs) / 2, 2)
    assert res["seating_error_m"]["n"] == sum(s["seating_error_m"] is not None for r in recs for s in r["segments"])
    assert res["contacts"] == sum(1 for r in recs if r["contact_ticks"]) and res["harness_errors"] == 0
    assert res["other_stops"] == sum(r["other_stops"] for r in recs) and res["operator_stops"] == 0
    assert res["perception_error_rate"]["translation_pct"] is not None and res["job_wall_s"]["median"] > 0
    assert summarise_jobs(recs) == {k: v for k, v in res.items() if k not in ("records", "seeds", "versions", "site")}
    assert all(r["segments"][0]["seated"] for r in recs)  # segment 1 seated on the truth in both (seeds 3, 4)
    table = table4_job(res)
    print(table)
    assert f"| job success | {res['job_success_pct']} % (95 % CI" in table
    assert f"| segments seated within tolerance | {res['segment_success_pct']} % of 4 |" in table
    # every job in the run log, and the campaign's summary
    rows = sqlite3.connect(db).execute("SELECT name, payload FROM log WHERE name IN ('trial', 'campaign')").fetchall()
    logged = [json.loads(p) for n, p in rows if n == "trial"]
    assert sorted(r["seed"] for r in logged) == [3, 4] and all("segments" in r for r in logged)
    assert any(n == "campaign" and json.loads(p)["jobs"] == 2 for n, p in rows)
