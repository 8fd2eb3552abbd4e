"""Past runs: filtered, their replay axis with the events on it, and the report (JSON, HTML
and PDF) with the holds, decisions, stops, figures and the log's verification head; real
runs of the sweep phase table (real verified moves, the real run log)."""

import time

from tests.server.conftest import AUTH, wait_state

DESK = {**AUTH, "X-Manway-Station": "desk 7", "X-Manway-Client": "page"}


def test_past_runs_filtered_replay_axis_and_report(sweep_client):
    c = sweep_client
    c.post("/api/command/claim", headers=DESK).raise_for_status()
    c.post("/api/task/holds", json={"after_perceive": True}, headers=DESK).raise_for_status()
    c.post("/api/task/run", headers={**DESK, "Idempotency-Key": "hist-1"}).raise_for_status()
    wait_state(c, lambda t: t["hold"] is not None)
    c.post("/api/task/approve", json={"reason": "pose as drawn"}, headers=DESK).raise_for_status()
    done = wait_state(c, lambda t: t["state"] == "DONE" and not t["busy"], 60)
    first = done["run_id"]
    c.post("/api/reset", headers=DESK).raise_for_status()
    c.post("/api/task/holds", json={"after_perceive": False}, headers=DESK).raise_for_status()
    c.post("/api/task/step", params={"wait": True}, headers={**DESK, "Idempotency-Key": "hist-2"}).raise_for_status()
    c.post("/api/estop", headers=DESK).raise_for_status()
    second = c.get("/api/task").json()["run_id"]
    # the stop's alarm is logged a moment after the stop (the alarm list's own pass): the log
    # is quiet from then on, so the report's head read twice below is the same head
    t0 = time.time()
    while not any(r["name"] == "alarm_raised" for r in c.get("/api/log", params={"limit": 1000}).json()):
        assert time.time() - t0 < 30, "the e-stop's alarm never reached the log"
        time.sleep(0.02)

    runs = c.get("/api/runs").json()
    one = next(r for r in runs if r["run_id"] == first)
    assert one["last_state"] == "DONE" and one["station"] == "desk 7" and one["client"] == "page"
    assert one["site"] == "testbed" and one["manway"] == "hot"
    assert [r["run_id"] for r in c.get("/api/runs", params={"outcome": "DONE"}).json()] == [first]
    assert [r["run_id"] for r in c.get("/api/runs", params={"outcome": "ESTOP"}).json()] == [second]
    assert c.get("/api/runs", params={"station": "desk 8"}).json() == []
    assert len(c.get("/api/runs", params={"site": "testbed", "since": time.time() - 3600}).json()) == 2
    assert c.get("/api/runs", params={"until": 1000.0}).json() == []
    bad = c.get("/api/runs", params={"outcome": "WON"})
    assert bad.status_code == 422 and bad.json()["errors"][0]["loc"] == ["query", "outcome"]

    tl = c.get(f"/api/runs/{first}/timeline").json()
    n = len(tl["t_s"])
    assert n > 20 and tl["t_s"][0] == 0 and all(b >= a for a, b in zip(tl["t_s"], tl["t_s"][1:], strict=False))
    kinds = [(m["kind"], m["label"].split(":")[0]) for m in tl["marks"]]
    assert ("phase", "PERCEIVE") in kinds and ("phase", "RETRACT") in kinds and ("hold", "HOLD") in kinds
    assert ("decision", "approve (after PERCEIVE)") in kinds and kinds[-1] == ("end", "DONE")
    labels = [m["label"] for m in tl["marks"] if m["kind"] == "decision"]
    assert labels == ["approve (after PERCEIVE): pose as drawn"]  # the decision with the operator's reason
    hold = next(m for m in tl["marks"] if m["kind"] == "hold")
    assert tl["phases"][hold["sample"]] == "PERCEIVE"  # placed in the phase it held after
    assert all(0 <= m["sample"] < n for m in tl["marks"])

    rep = c.get(f"/api/runs/{first}/report.json").json()
    assert rep["outcome"] == "DONE" and rep["started_by"] == "desk 7 (page)" and rep["site"] == "testbed (man-way hot)"
    assert [(h["point"], h["decision"], h["reason"], h["by"]) for h in rep["holds"]] == [
        ("after PERCEIVE", "approve", "pose as drawn", "desk 7 (page)")]
    assert [p["phase"] for p in rep["phases"]] == ["PERCEIVE", "PLAN_BASE", "NAVIGATE", "PICK", "INSERT", "ATTACH",
                                                   "RETRACT"]
    assert any(f["label"] == "seating error" and f["unit"] == "mm" for f in rep["figures"])
    head = c.get("/api/log/head").json()
    assert rep["head"]["chain_ok"] and rep["head"]["rows"] <= head["rows"] and len(rep["head"]["signature"]) == 64
    stopped = c.get(f"/api/runs/{second}/report.json").json()
    assert stopped["outcome"] == "ESTOP" and [(s["kind"], s["by"]) for s in stopped["stops"]] == [
        ("ESTOP", "desk 7 (page)")]

    page = c.get(f"/api/runs/{first}/report")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert f"Manway run {first} report: DONE" in page.text and "@media print" in page.text
    assert "pose as drawn" in page.text and rep["head"]["head_hash"] in page.text
    pdf = c.get(f"/api/runs/{second}/report.pdf")
    assert pdf.status_code == 200 and pdf.headers["content-type"] == "application/pdf"
    assert pdf.content.startswith(b"%PDF-") and f"Manway run {second} report: ESTOP".encode() in pdf.content
    for path in (f"/api/runs/{second + 5}/report", f"/api/runs/{second + 5}/report.pdf",
                 f"/api/runs/{second + 5}/timeline"):
        nf = c.get(path)
        assert nf.status_code == 404 and nf.json()["detail"] == f"no run with id {second + 5}"


def test_replay_needs_the_3d_view_and_a_token(sweep_client):
    c = sweep_client  # the test app runs without its 3D view
    no_token = c.post("/api/runs/1/replay", json={"sample": 0})
    assert no_token.status_code == 401
    r = c.post("/api/runs/1/replay", json={"sample": 0}, headers=AUTH)
    assert r.status_code == 404
    assert r.json()["detail"] == "the console runs without its 3D view (viewer off): nothing to replay in"
    assert c.post("/api/runs/1/replay", json={"sample": -1}, headers=AUTH).status_code == 422
