"""Over REST, on the real console: the segment a run locked is handed to its slot and the
next segment lies on the staging rack; the next run picks it, and every verification of that
run (the PICK, the passage INSERT plans onto the seat) accounts for the segment in place."""

import pytest

from manway.twin import constants as c
from manway.twin.plant_model import PlantModel, SeatedSegment
from tests.server.conftest import HOME_Q, cmd, wait_state, wait_still
from tests.server.conftest import run_phase as phase


@pytest.mark.slow
def test_a_locked_segment_goes_to_its_slot_and_the_next_run_picks_the_next_one_around_it(client):
    refused = client.post("/api/task/segment/hand-over", headers=cmd())
    assert refused.status_code == 409 and "expected DONE" in refused.json()["detail"], refused.text
    r = client.post("/api/task/run", params={"wait": True}, headers=cmd("first-segment"))
    assert r.status_code == 200, r.text
    t = wait_state(client, lambda t: not t["busy"], timeout_s=600)
    assert t["state"] == "DONE", t["fault_reason"]
    att = t["results"]["ATTACH"]
    assert att["locked"] and att["position_error_m"] <= c.ATTACH_TOL_M and att["angle_error_deg"] <= c.ATTACH_TOL_DEG
    seated = att["seated"]
    assert seated["slot"] == 0 and seated["seat"] == "hot seat 0"
    assert seated["source"] == f"measured in run {t['run_id']}"
    assert t["seated"] == []  # locked, not yet handed over

    first = t
    # the next segment appears on the rack: refused unless the arm is home, where RETRACT left it
    off_home = list(HOME_Q)
    off_home[0] += 0.1
    for key, q in (("off-home", off_home), ("home-again", HOME_Q)):
        r = client.post("/api/arm/move", json={"q": q, "speed": 0.5}, headers=cmd(key))
        assert r.status_code == 200, r.text
        wait_still(client)
        if key == "off-home":
            away = client.post("/api/task/segment/hand-over", headers=cmd())
            assert away.status_code == 409 and "5.7 deg from home" in away.json()["detail"], away.text
            assert client.get("/api/state").json()["dam_state"] == "attached"
    r = client.post("/api/task/segment/hand-over", headers=cmd())
    assert r.status_code == 200, r.text
    t = r.json()
    assert t["seated"] == [seated]
    assert client.get("/api/state").json()["dam_state"] == "on_stand"  # the next segment on the rack
    # the next segment's run: the man-way's measurements kept, from PICK on
    assert t["state"] == "NAVIGATE" and t["next_phase"] == "PICK" and t["run_id"] == first["run_id"] + 1
    assert sorted(t["results"]) == ["NAVIGATE", "PERCEIVE", "PLAN_BASE"]
    assert t["results"]["PERCEIVE"] == first["results"]["PERCEIVE"]
    runs = {r["run_id"]: r for r in client.get("/api/runs").json()}
    assert runs[first["run_id"]]["last_state"] == "DONE"  # the first segment's run keeps its outcome
    ev = [e for e in client.get("/api/events").json()["events"] if e.get("name") == "segment_seated"]
    assert len(ev) == 1 and ev[0]["data"]["slot"] == 0
    # the run's knowledge of the segment (the pose chain at the lock) against the twin's truth
    print("segment 1 in the plant model vs the twin:", ev[0]["data"])
    assert ev[0]["data"]["error_vs_twin_m"] < 0.003 and ev[0]["data"]["error_vs_twin_deg"] < 1.0, ev[0]
    again = client.post("/api/task/segment/hand-over", headers=cmd())
    assert again.status_code == 409 and "expected DONE" in again.json()["detail"], again.text

    t = phase(client, "PICK", "second-pick")
    assert t["state"] == "PICK", t["fault_reason"]
    assert t["seated"] == [seated]
    assert client.get("/api/state").json()["dam_state"] == "held"  # the second segment, off the rack
    per = PlantModel.model_validate(t["results"]["PERCEIVE"]["plant_model"])
    assert per.seated == ()  # PERCEIVE measured the compartment; the segment is the console's record
    with_it = per.with_seated(SeatedSegment.model_validate(seated))
    assert t["results"]["PICK"]["plant_model_id"] == with_it.id != per.id  # PICK verified around segment 1

    # the passage onto the seat segment 1 occupies: refused, nothing released
    t = phase(client, "INSERT", "second-insert")
    print("second INSERT:", t["state"], t["fault_reason"])
    assert t["state"] == "FAULT" and "segment_slot_0" in t["fault_reason"], t["fault_reason"]
    assert client.get("/api/state").json()["dam_state"] == "held"

    # put the second segment back on the rack: the recovery is verified around segment 1 too
    wait_state(client, lambda t: not t["recoveries_planning"] and t["recoveries"] is not None, timeout_s=120)
    r = client.post("/api/task/recover", json={"action": "put_back"}, headers=cmd())
    assert r.status_code == 200, r.text
    t = wait_state(client, lambda t: not t["busy"], timeout_s=300)
    assert t["state"] == "STOPPED" and t["recovered"][-1]["ok"], t["recovered"]
    assert t["recovered"][-1]["plant_model_id"] == with_it.id
    assert client.get("/api/state").json()["dam_state"] == "on_stand"
    # a scene reset parks the slots: nothing is in place any more
    r = client.post("/api/scene/reset", json={"seed": None}, headers=cmd())
    assert r.status_code == 200, r.text
    assert client.get("/api/task").json()["seated"] == []
