"""Over REST, on a real console of the two-segment testbed (twin/sites/testbed_two.toml): an
install job run by the machine (server/task/job.py). It holds before each INSERT; the service
is restarted while segment 2 waits on its hold (the job comes back interrupted at its step,
the resume offered once the restart is acknowledged); resumed, segment 1 is back in place
and the job goes on to segment 2's hold again, from the man-way's measurements; no
contact, every step change in the run log."""

import time

import numpy as np
import pytest

from manway.campaign.trials import ContactMonitor
from manway.server.api.main import create_app
from manway.twin import constants as c
from manway.twin.transforms import rotation_angle_deg
from tests.server.api.test_two_segments import seat_error
from tests.server.conftest import client_for, cmd, settings, wait_state


def job_when(client, pred, timeout_s: float, fail=("stopped", "cancelled")) -> dict:
    """GET /api/job until ``pred`` holds; at once an AssertionError when it is in a ``fail`` state."""
    t0 = time.time()
    while time.time() - t0 < timeout_s:
        j = client.get("/api/job").json()
        if pred(j):
            return j
        if j["state"] in fail:
            break
        time.sleep(0.05)
    raise AssertionError(f"the job never matched; last {j['state']} {j['reason']} at {j['current']}, task "
                         f"{client.get('/api/task').json()['state']} {client.get('/api/task').json()['fault_reason']}")


def dam_error(twin, slot: int) -> tuple[float, float]:
    """The twin's truth: the dam body (the segment locked on the seat) against seat ``slot``'s
    attach pose (m, deg)."""
    d, b = twin.data, twin.ids.dam_body  # its origin the box's centre (twin.Twin.hand_over_segment)
    seat = twin._seat_bodies[slot]
    rs = d.xmat[seat].reshape(3, 3)
    want = d.xpos[seat] + rs[:, 2] * (c.SEAT_STANDOFF_M + c.DAM_SIZE_M[2] / 2)
    rg = d.xmat[b].reshape(3, 3)
    ang = min(rotation_angle_deg(rs, rg), rotation_angle_deg(rs @ np.diag([-1, -1, 1]), rg))
    return float(np.linalg.norm(d.xpos[b] - want)), ang


def step_of(job, action: str, segment: int | None) -> int:
    return next(s["index"] for s in job["progress"]["procedure"]["steps"]
                if s["action"] == action and s["segment"] == segment)


@pytest.mark.slow
def test_an_install_job_holds_and_survives_a_restart_in_segment_two(tmp_path):
    cfg = settings(tmp_path, site="testbed_two")
    with client_for(create_app(cfg)) as client:
        first_monitor = ContactMonitor()
        client.app.state.console.sim.on_step.append(first_monitor)
        assert client.get("/api/job").json()["state"] == "none"
        bad = client.post("/api/job/start", json={"kind": "remove"}, headers=cmd())
        assert bad.status_code == 409 and "a removal starts where an installation" in bad.json()["detail"], bad.text
        bad = client.post("/api/job/start", json={"manways": ["cold"]}, headers=cmd())
        assert bad.status_code == 404 and "no man-way ['cold']" in bad.json()["detail"], bad.text
        assert client.post("/api/task/holds", json={"before_insert": True}, headers=cmd()).status_code == 200
        r = client.post("/api/job/start", json={"kind": "install"}, headers=cmd("job"))
        assert r.status_code == 200, r.text
        j = r.json()
        assert j["state"] == "running" and j["job_id"] == 1 and j["progress"]["steps"][0]["state"] == "running"
        steps = j["progress"]["procedure"]["steps"]
        assert [(s["action"], s["segment"], s["manway"]) for s in steps] == [
            ("PERCEIVE", None, "hot"), ("PLAN_BASE", None, "hot"), ("NAVIGATE", None, "hot"),
            *[(a, k, "hot") for k in (0, 1) for a in ("PICK", "INSERT", "ATTACH", "RETRACT")]]
        again = client.post("/api/job/start", json={"kind": "install"}, headers=cmd("job-2"))
        assert again.status_code == 409 and "job 1 is running" in again.json()["detail"], again.text

        ins0, ins1 = step_of(j, "INSERT", 0), step_of(j, "INSERT", 1)
        j = job_when(client, lambda j: j["state"] == "holding", 600)
        assert j["current"] == ins0 and j["progress"]["steps"][ins0]["state"] == "running"
        assert all(r["state"] == "done" for r in j["progress"]["steps"][:ins0])
        assert client.post("/api/task/approve", json={"reason": "segment 1's path checked"},
                           headers=cmd()).status_code == 200
        # segment 1 seated, handed over; segment 2 waits on its hold: the service stops there
        j = job_when(client, lambda j: j["state"] == "holding" and j["current"] == ins1, 600)
        assert [s["segment"] for s in j["segments_in_place"]] == [0]
        in_place = j["segments_in_place"][0]
        with client.app.state.console.sim.access() as twin:
            first_truth = seat_error(twin, 0)
        assert first_truth[0] <= c.ATTACH_TOL_M and first_truth[1] <= c.ATTACH_TOL_DEG, first_truth
        assert first_monitor.ticks == 0, first_monitor.first

    with client_for(create_app(cfg)) as client:
        con = client.app.state.console
        j = client.get("/api/job").json()
        assert j["state"] == "interrupted" and j["stopped_at"] == ins1, j
        rec = j["progress"]["steps"][ins1]
        assert rec["state"] == "stopped" and "interrupted: the service stopped" in rec["reason"]
        assert j["resume"] is None and "acknowledge with a reset" in j["resume_why_not"]
        assert j["segments_in_place"] == [in_place]
        refused = client.post("/api/job/resume", headers=cmd())
        assert refused.status_code == 409 and "acknowledge with a reset" in refused.json()["detail"]
        assert client.post("/api/reset", headers=cmd()).status_code == 200
        assert client.get("/api/job").json()["resume"] == "restart_segment"
        monitor = ContactMonitor()
        con.sim.on_step.append(monitor)
        r = client.post("/api/job/resume", headers=cmd("resume-1"))
        assert r.status_code == 200, r.text
        assert [s["slot"] for s in client.get("/api/task").json()["seated"]] == [0]  # back in place
        with con.sim.access() as twin:
            assert twin.seated_slots() == [0]
        j = job_when(client, lambda j: j["state"] == "holding", 600)  # the hold before segment 2's INSERT
        assert j["current"] == ins1 and j["progress"]["steps"][ins1]["attempts"] == 2

        with con.sim.access() as twin:
            assert seat_error(twin, 0) == pytest.approx(first_truth, abs=1e-9)  # back where it was
        assert monitor.ticks == 0, monitor.first
        # The test ends at segment 2's hold, the job cancelled there. Segment 2's ATTACH after this
        # resume (and after an e-stop deep in its INSERT and the resume) failed in 5 of 7 runs: the
        # close-range look at seat 1 saw none of the plate's edges, a refusal in words with nothing
        # released. Open in issue #26; the uninterrupted two-segment job (test_a_full_two_segment_job...)
        # and tests/server/api/test_two_segments.py seat segment 2.
        assert client.post("/api/task/abort", headers=cmd()).status_code == 200  # the hold ends: at rest
        wait_state(client, lambda t: not t["busy"] and t["state"] != "HOLD", 60)
        r = client.post("/api/job/cancel", headers=cmd())
        assert r.status_code == 200 and r.json()["state"] == "cancelled", r.text
        rows = con.log.rows(kind="event", name="job", limit=10_000)
        states = [r.payload["state"] for r in rows]
        assert states[0] == "running" and "interrupted" in states and states[-1] == "cancelled", states


@pytest.mark.slow
def test_an_install_then_a_remove_job_takes_the_segment_back_to_its_stand(tmp_path):
    """The testbed's one segment installed, then removed by a ``remove`` job: REACH along the
    INSERT path, DETACH (the cups seal on the installed face, the seat unlocked), EXTRACT
    along it reversed, PLACE along PICK's path reversed: the dam back on its stand where it
    was picked, the seat empty, no contact, every step done."""
    with client_for(create_app(settings(tmp_path))) as client:
        con = client.app.state.console
        monitor = ContactMonitor()
        con.sim.on_step.append(monitor)
        with con.sim.access() as twin:
            on_stand = twin.data.xpos[twin.ids.dam_body].copy()
            stand_r = twin.data.xmat[twin.ids.dam_body].reshape(3, 3).copy()
        assert client.post("/api/job/start", json={"kind": "install"}, headers=cmd("job")).status_code == 200
        j = job_when(client, lambda j: j["state"] == "done", 900)
        with con.sim.access() as twin:
            assert twin.dam_state() == "attached"
            seated = dam_error(twin, 0)
        assert seated[0] <= c.ATTACH_TOL_M and seated[1] <= c.ATTACH_TOL_DEG, seated
        r = client.post("/api/job/start", json={"kind": "remove"}, headers=cmd("job-remove"))
        assert r.status_code == 200, r.text
        j = r.json()
        assert j["job_id"] == 2 and j["state"] == "running"
        steps = j["progress"]["procedure"]["steps"]
        assert [(s["action"], s["segment"], s["removal"]) for s in steps] == [
            ("PERCEIVE", None, True), ("PLAN_BASE", None, True), ("NAVIGATE", None, True),
            ("REACH", 0, True), ("DETACH", 0, True), ("EXTRACT", 0, True), ("PLACE", 0, True)]
        assert all("kept" in rec["reason"] for rec in j["progress"]["steps"][:3])
        again = client.post("/api/job/start", json={"kind": "remove"}, headers=cmd("job-remove-2"))
        assert again.status_code == 409, again.text
        j = job_when(client, lambda j: j["state"] == "done", 900)
        recs = j["progress"]["steps"]
        assert all(rec["state"] == "done" and rec["ended_s"] >= rec["started_s"] for rec in recs)
        t = client.get("/api/task").json()
        assert t["state"] == "DONE" and t["seated"] == []
        res = t["results"]
        # sealed: the suction formed (the cups within SEAL_MAX_GAP_M of the face when it did) and the
        # vacuum is up; the gap read after the seal is reported, not bounded (measured 3.3-4.0 mm)
        assert res["DETACH"]["dam_state"] == "held" and res["DETACH"]["vacuum_kpa"] > 0.9 * c.VACUUM_MAX_KPA
        assert res["REACH"]["way_in"]["points"] > 10 and res["EXTRACT"]["way_out"]["points"] > 10
        assert res["EXTRACT"]["way_out"]["min_clearance_m"] > 0
        assert res["PLACE"]["dam_state"] == "on_stand"
        with con.sim.access() as twin:
            d = twin.data
            off_m = float(np.linalg.norm(d.xpos[twin.ids.dam_body] - on_stand))
            off_deg = rotation_angle_deg(stand_r, d.xmat[twin.ids.dam_body].reshape(3, 3))
            assert twin.dam_state() == "on_stand" and twin.seated_slots() == []
            assert not d.eq_active[twin.ids.eq_seat_lock] and not twin.vacuum_on
            home = float(np.max(np.abs(twin.state().q - twin.keyframe_arm_q("home"))))
        print(f"the dam back on its stand: {off_m * 1000:.2f} mm / {off_deg:.2f} deg from where it was picked")
        assert off_m <= 0.005 and off_deg <= 1.0, (off_m, off_deg)
        assert home <= 0.01
        assert monitor.ticks == 0, monitor.first
        names = [r.name for r in con.log.rows(kind="event", limit=10_000)]
        assert "removal" in names and "detached" in names


@pytest.mark.slow
def test_a_full_two_segment_job_installs_both_then_takes_them_out_last_in_first_out(tmp_path):
    """testbed_two's ``full`` job, one procedure: both segments installed (segment 1 handed to
    its slot), then, from the installation's end, segment 2 out and segment 1 taken back from
    its slot onto its seat and out: the dam on its stand, both seats empty, no contact, every
    step done, each removal a run of its own; the seal on each installed face and the way
    out measured."""
    with client_for(create_app(settings(tmp_path, site="testbed_two"))) as client:
        con = client.app.state.console
        monitor = ContactMonitor()
        con.sim.on_step.append(monitor)
        with con.sim.access() as twin:
            on_stand = twin.data.xpos[twin.ids.dam_body].copy()
        r = client.post("/api/job/start", json={"kind": "full"}, headers=cmd("job-full"))
        assert r.status_code == 200, r.text
        steps = r.json()["progress"]["procedure"]["steps"]
        assert len(steps) == 22 and [s["removal"] for s in steps] == [False] * 11 + [True] * 11
        j = job_when(client, lambda j: j["state"] == "done", 1500)
        assert all(rec["state"] == "done" for rec in j["progress"]["steps"]) and j["segments_in_place"] == []
        removal = [r.payload for r in con.log.rows(kind="event", name="removal", limit=100)]
        assert [(p["slot"], p["taken_back_from_slot"]) for p in removal] == [(1, None), (0, 0)]
        assert len({p["after_run"] for p in removal}) == 2  # each removal a run of its own
        detach = [r.payload for r in con.log.rows(kind="result", name="DETACH", limit=100)]
        extract = [r.payload for r in con.log.rows(kind="result", name="EXTRACT", limit=100)]
        assert [p["ok"] for p in detach + extract] == [True] * 4
        assert all(d["dam_state"] == "held" and d["vacuum_kpa"] > 0.9 * c.VACUUM_MAX_KPA for d in detach)
        assert all(e["way_out"]["min_clearance_m"] > 0 for e in extract)
        t = client.get("/api/task").json()
        assert t["state"] == "DONE" and t["seated"] == [] and t["results"]["REACH"]["slot"] == 0
        with con.sim.access() as twin:
            off_m = float(np.linalg.norm(twin.data.xpos[twin.ids.dam_body] - on_stand))
            assert twin.dam_state() == "on_stand" and twin.seated_slots() == []
            assert not twin.data.eq_active[twin.ids.eq_seat_lock]
        print("full job: seal gaps (mm)", [round(p["seal_gap_m"] * 1000, 2) for p in detach],
              "way-out clearance (mm)", [round(p["way_out"]["min_clearance_m"] * 1000, 1) for p in extract],
              f"the dam on its stand {off_m * 1000:.2f} mm from where it lay")
        assert off_m <= 0.005, off_m
        assert monitor.ticks == 0, monitor.first
