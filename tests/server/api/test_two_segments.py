"""Over REST, on a real console of the two-segment testbed (twin/sites/testbed_two.toml): the
first segment seated on seat 0 by the paper's task, handed over; the second picked from the
rack, carried through the man-way to seat 1 (its attach target, the fallbacks' where it lies
outside the policy's region), looked at, locked on seat 1 and handed over: both within the
seating tolerance of their seats on the twin's truth, the second run's verifications around
segment 1, no contact all along."""

import pytest

from manway.campaign.jobs import segment_seat_error as seat_error  # the truth, as the job campaign scores it
from manway.campaign.trials import ContactMonitor
from manway.server.api.main import create_app
from manway.twin import constants as c
from manway.twin.plant_model import PlantModel, SeatedSegment
from tests.server.conftest import client_for, cmd, settings, wait_state


@pytest.mark.slow
def test_two_segments_each_seated_on_its_own_seat(tmp_path):
    with client_for(create_app(settings(tmp_path, site="testbed_two"))) as client:
        console = client.app.state.console
        monitor = ContactMonitor()
        console.sim.on_step.append(monitor)
        r = client.post("/api/task/run", params={"wait": True}, headers=cmd("first-segment"))
        assert r.status_code == 200, r.text
        t = wait_state(client, lambda t: not t["busy"], timeout_s=600)
        assert t["state"] == "DONE", t["fault_reason"]
        first = t["results"]["ATTACH"]["seated"]
        assert first["slot"] == 0 and first["seat"] == "hot seat 0"
        r = client.post("/api/task/segment/hand-over", headers=cmd())
        assert r.status_code == 200, r.text
        assert r.json()["seated"] == [first] and r.json()["next_phase"] == "PICK"

        r = client.post("/api/task/run", params={"wait": True}, headers=cmd("second-segment"))  # PICK on
        assert r.status_code == 200, r.text
        t = wait_state(client, lambda t: not t["busy"], timeout_s=900)
        print("second run:", t["state"], t["fault_reason"], {k: t["results"].get("INSERT", {}).get(k) for k in (
            "method_used", "target_c", "attach_error_m", "attach_error_deg", "fallback_tries")})
        assert t["state"] == "DONE", t["fault_reason"]
        ins = t["results"]["INSERT"]
        ev = [e for e in client.get("/api/events").json()["events"] if e.get("name") == "insert_target"]
        assert ev and ev[-1]["data"]["seat"] == "hot seat 1" and ev[-1]["data"]["slot"] == 1, ev
        assert not ev[-1]["data"]["in_policy_region"] and ins["method_used"] != "policy"  # 0.29 m from seat 0
        per = PlantModel.model_validate(t["results"]["PERCEIVE"]["plant_model"])
        with_first = per.with_seated(SeatedSegment.model_validate(first))
        assert [s.slot for s in with_first.seated] == [0]
        assert ins["verification"]["plant_model_id"] == with_first.id != per.id  # verified around segment 1
        att = t["results"]["ATTACH"]
        print("second ATTACH:", {k: att[k] for k in ("position_error_m", "angle_error_deg", "estimated_error_m")})
        assert att["locked"] and att["position_error_m"] <= c.ATTACH_TOL_M
        assert att["angle_error_deg"] <= c.ATTACH_TOL_DEG
        assert att["seated"]["slot"] == 1 and att["seated"]["seat"] == "hot seat 1"
        r = client.post("/api/task/segment/hand-over", headers=cmd())
        assert r.status_code == 200, r.text
        assert [s["slot"] for s in r.json()["seated"]] == [0, 1]
        with console.sim.access() as twin:
            errs = [seat_error(twin, k) for k in (0, 1)]
        print("both segments against their seats on the truth (m, deg):", errs)
        for e_m, e_deg in errs:
            assert e_m <= c.ATTACH_TOL_M and e_deg <= c.ATTACH_TOL_DEG, errs
        assert monitor.ticks == 0, monitor.first


@pytest.mark.slow
def test_a_second_seat_turned_from_the_first_is_refused_in_words_before_anything_moves_in(tmp_path):
    from manway.twin.site import SITES_DIR

    text = (SITES_DIR / "testbed_two.toml").read_text()
    old = "face_center_m = [0.3975, -0.17, 0.7697]\ntilt_deg = 30.0\nyaw_deg = 0.0"
    assert text.count(old) == 1
    path = tmp_path / "turned.toml"
    path.write_text(text.replace(old, old.replace("yaw_deg = 0.0", "yaw_deg = 10.0")).replace(
        'name = "testbed_two"', 'name = "turned"'))
    with client_for(create_app(settings(tmp_path, site=str(path)))) as client:
        r = client.post("/api/task/run", params={"wait": True}, headers=cmd("first-segment"))
        assert r.status_code == 200, r.text
        t = wait_state(client, lambda t: not t["busy"], timeout_s=600)
        assert t["state"] == "DONE", t["fault_reason"]
        assert client.post("/api/task/segment/hand-over", headers=cmd()).status_code == 200
        r = client.post("/api/task/run", params={"wait": True}, headers=cmd("second-segment"))
        assert r.status_code == 200, r.text
        t = wait_state(client, lambda t: not t["busy"], timeout_s=600)
        assert t["state"] == "FAULT" and t["phase"] == "INSERT", (t["state"], t["fault_reason"])
        assert "hot seat 1 is turned 10.0 deg from the job's seat" in t["fault_reason"], t["fault_reason"]
        assert "nothing moved" in t["fault_reason"]
        assert client.get("/api/state").json()["dam_state"] == "held"  # still held, outside the man-way
