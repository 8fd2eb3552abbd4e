"""The task state machine: transitions, 409s, FAULT, ESTOP from every phase, idempotency.

The product phase table is used where its components exist (PERCEIVE without a perception
model ends in FAULT). The transition rules are exercised with a table whose every phase is
a real verified joint move of the twin (``tests/server/sweep.py``), so e-stops land in real motion.
"""

from concurrent.futures import ThreadPoolExecutor

import pytest

from manway.perception import train
from manway.perception.train import DEFAULT_CHECKPOINT
from manway.server.api.main import create_app
from manway.server.task.machine import PHASES
from tests.server.conftest import (
    AUTH,
    HOME_Q,
    client_for,
    cmd,
    err,
    settings,
    task_record,
    wait_state,
    wait_still,
)
from tests.server.sweep import SPEED


def test_product_table_perceive_faults_with_the_missing_component(tmp_path, monkeypatch):
    # the product's components, loaded for real, where the network was never trained: the
    # checkpoint is looked for in an empty folder (the committed one stays untouched)
    monkeypatch.setattr(train, "DEFAULT_CHECKPOINT", tmp_path / "models" / "dope_compartment.pt")
    with client_for(create_app(settings(tmp_path))) as client:
        _perceive_faults_without_the_network(client)
    assert DEFAULT_CHECKPOINT.exists()  # the trained network is still where the product finds it


def _perceive_faults_without_the_network(client):
    comp = client.get("/api/components").json()
    assert comp["perception"]["available"] is False and comp["policy"]["available"] is True
    r = client.post("/api/task/step", params={"wait": True}, headers=cmd("s1"))
    assert r.status_code == 200
    t = r.json()
    assert t["state"] == "FAULT" and t["results"] == {}
    assert t["fault_reason"] == ("PERCEIVE: perception model not available (hybrid): dope_compartment.pt "
                                 "has not been trained yet (manway train pose)")
    again = client.post("/api/task/step", headers=cmd("s2"))
    assert again.status_code == 409 and again.json() == err(409, "state", "cannot step in state FAULT; reset first")
    run = client.get(f"/api/runs/{t['run_id']}").json()
    assert run["results"] == {} and run["failures"]["PERCEIVE"]["type"] == "UnavailableError"
    assert "has not been trained yet" in run["failures"]["PERCEIVE"]["error"]
    assert [x["to_state"] for x in run["transitions"]] == ["PERCEIVE", "FAULT"]


def test_step_through_every_phase_keeps_results(sweep_client):
    c = sweep_client
    seen = []
    for k, phase in enumerate(PHASES):
        t = c.post(f"/api/task/phases/{phase}", params={"wait": True}, headers=cmd(f"p{k}")).json()
        seen.append(t["state"])
        assert set(t["results"]) == set(PHASES[: k + 1])
        assert t["results"][phase]["phase"] == phase  # each phase's own result model
    assert seen == [*PHASES[:-1], "DONE"]
    assert t["results"]["RETRACT"]["home"]["q_reached"] == pytest.approx(HOME_Q, abs=5e-3)
    runs = c.get("/api/runs").json()
    assert runs[-1]["last_state"] == "DONE"
    assert c.post("/api/task/step", headers=cmd("after")).status_code == 409


def test_wrong_phase_is_409_and_changes_nothing(sweep_client):
    c = sweep_client
    before = task_record(c)
    r = c.post("/api/task/phases/PICK", headers=cmd("w1"))
    assert r.status_code == 409
    assert r.json() == err(409, "state", "cannot run PICK in state IDLE: the next phase is PERCEIVE")
    nf = c.post("/api/task/phases/FLY", headers=cmd("w2"))
    assert nf.status_code == 422 and nf.json()["errors"][0]["loc"] == ["path", "name"]
    assert nf.json()["detail"].startswith("path.name: Input should be 'PERCEIVE', 'PLAN_BASE',")
    assert task_record(c) == before
    assert c.post("/api/task/abort", headers=AUTH).status_code == 409


def test_commands_while_busy_are_409(sweep_client):
    c = sweep_client
    SPEED["PERCEIVE"] = 0.05
    c.post("/api/task/run", headers=cmd("r1"))
    wait_state(c, lambda t: t["busy"])
    for url, body, key in (("/api/arm/move", {"q": HOME_Q}, "b1"), ("/api/gripper", {"on": True}, "b2"),
                           ("/api/task/step", None, "b3"), ("/api/task/run", None, "b4")):
        r = c.post(url, json=body, headers=cmd(key))
        assert r.status_code == 409, url
        assert "is running; abort or e-stop first" in r.json()["detail"]
    assert c.post("/api/reset", headers=AUTH).status_code == 409
    a = c.post("/api/task/abort", headers=AUTH)
    assert a.status_code == 200 and a.json()["state"] == "STOPPED"
    assert a.json()["fault_reason"] == "stopped by the operator: aborted during PERCEIVE"
    wait_still(c)
    assert c.post("/api/reset", headers=AUTH).json()["state"] == "IDLE"


@pytest.mark.parametrize("phase", PHASES)
def test_estop_from_every_phase(sweep_client, phase):
    c = sweep_client
    k = PHASES.index(phase)
    SPEED[phase] = 0.05
    for j in range(k):
        c.post("/api/task/step", params={"wait": True}, headers=cmd(f"pre{j}"))
    c.post("/api/task/step", headers=cmd("go"))
    wait_state(c, lambda t: t["state"] == phase and t["busy"])
    e = c.post("/api/estop", headers=AUTH)
    assert e.status_code == 200 and e.json()["state"] == "ESTOP"
    s = c.get("/api/state").json()
    assert s["stopped"] and not s["arm_moving"]
    t = wait_state(c, lambda t: not t["busy"], 5.0)
    assert t["state"] == "ESTOP" and phase not in t["results"]
    assert c.post("/api/arm/move", json={"q": HOME_Q}, headers=cmd("m")).status_code == 409
    r = c.post("/api/reset", headers=AUTH).json()  # the latch released; the run keeps where it stopped
    assert r["state"] == "STOPPED" and set(r["results"]) == set(PHASES[:k])
    assert r["interrupted"]["phase"] == phase and r["interrupted"]["cause"] == "e-stop"
    r = c.post("/api/reset", headers=AUTH).json()  # the arm is out of the man-way: the run ends
    assert r["state"] == "IDLE" and r["results"] == {}
    s1 = wait_still(c)
    assert not s1["arm_moving"] and not s1["stopped"]


@pytest.mark.parametrize("where", ["IDLE", "STOPPED", "DONE"])
def test_estop_from_rest_states(sweep_client, where):
    c = sweep_client
    if where == "STOPPED":
        SPEED["PERCEIVE"] = 0.05
        c.post("/api/task/run", headers=cmd("f"))
        wait_state(c, lambda t: t["busy"])
        c.post("/api/task/abort", headers=AUTH)
        wait_state(c, lambda t: not t["busy"], 5.0)
        assert c.post("/api/task/step", headers=cmd("f2")).status_code == 409  # recover or reset first
    elif where == "DONE":
        c.post("/api/task/run", params={"wait": True}, headers=cmd("d"))
    assert c.get("/api/task").json()["state"] == where
    assert c.post("/api/estop", headers=AUTH).json()["state"] == "ESTOP"
    after = "STOPPED" if where == "STOPPED" else "IDLE"  # a stopped run stays stopped until it is reset
    assert c.post("/api/reset", headers=AUTH).json()["state"] == after


def test_same_key_100_times_concurrently_runs_once(client):
    body = {"q": [0.3, -0.3, 2.3, 0.1, -0.4, -1.5], "speed": 0.5}

    def send(_):
        r = client.post("/api/arm/move", json=body, headers=cmd("same-key"))
        return r.status_code, r.json(), r.headers["idempotency-replayed"]

    with ThreadPoolExecutor(16) as pool:
        out = list(pool.map(send, range(100)))
    assert {o[0] for o in out} == {200}
    assert all(o[1] == out[0][1] for o in out)
    assert sorted(o[2] for o in out).count("false") == 1
    assert client.get("/api/metrics").json()["executions"] == 1
    cmds = client.get("/api/log", params={"kind": "command", "limit": 1000}).json()
    assert [r["name"] for r in cmds].count("move_joints") == 1
    other = client.post("/api/arm/move", json={**body, "speed": 0.4}, headers=cmd("same-key"))
    assert other.status_code == 422 and "was used for a different command" in other.json()["detail"]


def test_failed_command_replays_its_error(client):
    q = list(HOME_Q)
    q[2] = 9.0
    a = client.post("/api/arm/move", json={"q": q}, headers=cmd("bad-once"))
    b = client.post("/api/arm/move", json={"q": q}, headers=cmd("bad-once"))
    assert a.status_code == b.status_code == 422 and a.json() == b.json()
    assert b.headers["idempotency-replayed"] == "true"


def test_operator_holds_approve_and_refuse(sweep_client):
    c = sweep_client
    r = c.post("/api/task/holds", json={"after_perceive": True, "before_insert": True}, headers=AUTH)
    assert r.status_code == 200 and r.json()["holds"] == {"after_perceive": True, "before_insert": True}
    nothing = c.post("/api/task/approve", headers=AUTH)
    assert nothing.status_code == 409 and nothing.json() == err(409, "state", "nothing is on hold (state IDLE)")
    c.post("/api/task/run", headers=cmd("held-run"))
    t = wait_state(c, lambda t: t["hold"] is not None)
    assert t["state"] == "HOLD" and t["phase"] == "PERCEIVE" and t["busy"] and t["hold"]["point"] == "after PERCEIVE"
    assert set(t["results"]) == {"PERCEIVE"}
    assert c.post("/api/task/step", headers=cmd("while-held")).status_code == 409
    assert c.get("/api/state").json()["arm_moving"] is False  # nothing moves while on hold
    a = c.post("/api/task/approve", json={"reason": "the pose matches the drawing"}, headers=AUTH)
    assert a.status_code == 200 and a.json()["hold"] is None
    t = wait_state(c, lambda t: t["hold"] is not None)
    assert t["hold"]["point"] == "before INSERT" and set(t["results"]) == {"PERCEIVE", "PLAN_BASE", "NAVIGATE", "PICK"}
    f = c.post("/api/task/refuse", json={"reason": "the cups look worn"}, headers=AUTH).json()
    assert f["state"] == "STOPPED"
    assert f["fault_reason"] == "stopped by the operator: refused before INSERT (the cups look worn)"
    assert "INSERT" not in f["results"] and f["interrupted"]["remaining"] == ["INSERT", "ATTACH", "RETRACT"]
    events = c.get("/api/log", params={"kind": "event", "limit": 1000}).json()
    decisions = [r["payload"] for r in events if r["name"] == "decision"]
    assert [r["name"] for r in events].count("hold") == 2
    assert [(d["point"], d["decision"], d["reason"]) for d in decisions] == [
        ("after PERCEIVE", "approve", "the pose matches the drawing"),
        ("before INSERT", "refuse", "the cups look worn")]
    table4 = c.get("/api/metrics").json()["table4"]
    assert table4["task_success"] == [0, 0] and table4["operator_stopped"] == 1  # not a failure of the task


def test_estop_while_on_hold(sweep_client):
    c = sweep_client
    c.post("/api/task/holds", json={"after_perceive": True}, headers=AUTH)
    c.post("/api/task/run", headers=cmd("held-run"))
    wait_state(c, lambda t: t["hold"] is not None)
    assert c.post("/api/estop", headers=AUTH).json()["state"] == "ESTOP"
    t = wait_state(c, lambda t: not t["busy"], 5.0)
    assert t["state"] == "ESTOP" and t["hold"] is None
    assert t["interrupted"]["phase"] == "PERCEIVE" and not t["interrupted"]["finished"]  # never approved
    assert c.post("/api/reset", headers=AUTH).json()["state"] == "STOPPED"
    assert c.post("/api/reset", headers=AUTH).json()["state"] == "IDLE"


def test_holds_are_a_partial_update(sweep_client):
    c = sweep_client
    c.post("/api/task/holds", json={"after_perceive": True}, headers=AUTH)
    r = c.post("/api/task/holds", json={"before_insert": True}, headers=AUTH)
    assert r.status_code == 200 and r.json()["holds"] == {"after_perceive": True, "before_insert": True}
    r = c.post("/api/task/holds", json={"after_perceive": False}, headers=AUTH)
    assert r.json()["holds"] == {"after_perceive": False, "before_insert": True}
    empty = c.post("/api/task/holds", json={}, headers=AUTH)
    assert empty.status_code == 422 and empty.json()["error"] == "validation"
    assert "name at least one hold: after_perceive and/or before_insert" in empty.json()["detail"]
    assert c.get("/api/task").json()["holds"] == {"after_perceive": False, "before_insert": True}


def test_wait_answers_at_a_hold_with_the_hold_then_at_the_end(sweep_client):
    c = sweep_client
    c.post("/api/task/holds", json={"after_perceive": True}, headers=AUTH)
    r = c.post("/api/task/run", params={"wait": True}, headers=AUTH)  # no key: a start may go without one
    t = r.json()
    assert r.status_code == 200 and t["busy"] and t["state"] == "HOLD" and t["phase"] == "PERCEIVE"
    assert t["hold"]["point"] == "after PERCEIVE"
    done = c.post("/api/task/approve", params={"wait": True}, headers=AUTH).json()
    assert done["state"] == "DONE" and not done["busy"] and done["hold"] is None
    assert list(done["results"]) == list(PHASES)


def test_an_estop_after_done_is_its_own_event_and_the_run_stays_done(sweep_client):
    """Run 23 DONE once became ESTOP in the log when the stop came after it finished, and
    Table 4's task success dropped: a finished run's outcome is never rewritten."""
    c = sweep_client
    t = c.post("/api/task/run", params={"wait": True}, headers=cmd("done")).json()
    assert t["state"] == "DONE"
    run = t["run_id"]
    assert c.post("/api/estop", headers=AUTH).json()["state"] == "ESTOP"
    assert c.post("/api/reset", headers=AUTH).json()["state"] == "IDLE"
    summary = next(r for r in c.get("/api/runs").json() if r["run_id"] == run)
    assert summary["last_state"] == "DONE" and summary["reason"] is None
    assert c.get("/api/metrics").json()["table4"]["task_success"] == [1, 1]
    stop_rows = [r for r in c.get("/api/log", params={"after": 0, "limit": 1000}).json()
                 if r["name"] == "estop" or r["payload"].get("to") == "ESTOP"]
    assert len(stop_rows) == 2 and all(r["run_id"] is None for r in stop_rows)
    assert all(x["to_state"] != "ESTOP" for x in c.get(f"/api/runs/{run}").json()["transitions"])


def test_a_run_stopped_mid_phase_keeps_estop_as_its_outcome(sweep_client):
    SPEED["PLAN_BASE"] = 0.05
    c = sweep_client
    c.post("/api/task/run", headers=cmd("stopped"))
    wait_state(c, lambda t: t["state"] == "PLAN_BASE")
    run = c.post("/api/estop", headers=AUTH).json()
    assert run["state"] == "ESTOP"
    c.post("/api/reset", headers=AUTH)
    c.post("/api/estop", headers=AUTH)  # a later stop, at rest: the console's own event
    assert [r["last_state"] for r in c.get("/api/runs").json()] == ["ESTOP"]
