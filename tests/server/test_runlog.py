"""The run log: hash chain, durability across kill -9, a safe restart with history intact."""

import os
import signal
import sqlite3

import httpx
import pytest

from server.api.main import create_app
from server.runlog import RunLog
from tests.server.conftest import AUTH, STILL, client_for, cmd, settings, start_server


def test_hash_chain_detects_an_edited_row(tmp_path):
    log = RunLog(tmp_path / "a.sqlite3")
    for k in range(5):
        log.append("command", "gripper", {"on": k % 2 == 0})
    assert log.verify() == {"ok": True, "rows": 5, "first_bad_id": None}
    log.close()
    db = sqlite3.connect(tmp_path / "a.sqlite3")
    db.execute("UPDATE log SET payload = '{\"on\":false}' WHERE id = 3")
    db.commit()
    db.close()
    assert RunLog(tmp_path / "a.sqlite3").verify() == {"ok": False, "rows": 3, "first_bad_id": 3}


def test_hash_chain_detects_a_deleted_row(tmp_path):
    log = RunLog(tmp_path / "b.sqlite3")
    for _ in range(4):
        log.append("event", "x")
    log._db.execute("DELETE FROM log WHERE id = 2")
    assert log.verify()["first_bad_id"] == 3


def test_wal_and_full_sync(tmp_path):
    log = RunLog(tmp_path / "c.sqlite3")
    assert log._db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert log._db.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL


@pytest.mark.parametrize("last, state", [("PICK", "FAULT"), ("ESTOP", "FAULT"), ("DONE", "IDLE"), ("IDLE", "IDLE")])
def test_restart_comes_up_safe(tmp_path, last, state):
    log = RunLog(tmp_path / "runs.sqlite3")
    log.append("state", "transition", {"from": "X", "to": last}, run_id=4)
    log.close()
    from tests.server.sweep import SWEEP  # restart rules are the machine's, whatever the phases

    with client_for(create_app(settings(tmp_path), handlers=SWEEP)) as c:
        t = c.get("/api/task").json()
        assert t["state"] == state and not t["busy"]
        if state == "FAULT":
            assert t["fault_reason"] == f"restarted after the service stopped in {last}; the run's results are lost"
            assert c.post("/api/task/step", headers=cmd("k")).status_code == 409
            assert c.post("/api/reset", headers=AUTH).json()["state"] == "IDLE"
        s = c.get("/api/state").json()
        assert not s["arm_moving"] and s["base_twist"] == STILL
        assert c.get("/api/log/verify").json()["ok"]
        # the next run gets a new id
        c.post("/api/task/step", params={"wait": True}, headers=cmd("n"))
        assert c.get("/api/task").json()["run_id"] == 5


def test_kill_9_loses_no_acknowledged_command(tmp_path):
    proc, url = start_server(tmp_path, MANWAY_REALTIME_FACTOR=1)
    acked = []
    try:
        with httpx.Client(base_url=url, headers=AUTH, timeout=10) as c:
            c.post("/api/arm/move", json={"q": [1.0, -0.3, 2.3, 0.1, -0.4, -1.5], "speed": 0.05},
                   headers={"Idempotency-Key": "slow"}).raise_for_status()
            for k in range(12):
                r = c.post("/api/gripper", json={"on": k % 2 == 0}, headers={"Idempotency-Key": f"g{k}"})
                if r.status_code == 200:
                    acked.append(k)
            assert c.get("/api/state").json()["arm_moving"]  # killed mid-motion
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    assert len(acked) == 12
    proc, url = start_server(tmp_path)
    try:
        with httpx.Client(base_url=url, headers=AUTH, timeout=10) as c:
            rows = c.get("/api/log", params={"kind": "command", "limit": 1000}).json()
            gripper = [r["payload"]["on"] for r in rows if r["name"] == "gripper"]
            assert gripper == [k % 2 == 0 for k in acked]
            assert c.get("/api/log/verify").json()["ok"]
            s = c.get("/api/state").json()
            assert not s["arm_moving"] and s["task"]["state"] in ("IDLE", "FAULT")
            # a retry of an acknowledged command after the crash replays, it does not run again
            r = c.post("/api/gripper", json={"on": True}, headers={"Idempotency-Key": "g0"})
            assert r.headers["idempotency-replayed"] == "true"
    finally:
        proc.terminate()
        proc.wait(10)
