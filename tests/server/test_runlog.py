"""The run log: hash chain, durability across kill -9, a safe restart with history intact."""

import os
import shutil
import signal
import sqlite3
import time

import httpx
import pytest

from manway.server.api.main import create_app
from manway.server.runlog import RunLog
from manway.twin.errors import UnavailableError
from tests.server.conftest import AUTH, HOME_Q, STILL, client_for, cmd, err, settings, start_server, wait_still


def _log(tmp_path, n: int = 8, name: str = "a.sqlite3") -> RunLog:
    log = RunLog(tmp_path / name)
    for k in range(n):
        log.append("command", "gripper", {"on": k % 2 == 0, "k": k})
    return log


def _sql(path, *statements) -> None:
    db = sqlite3.connect(path)
    for st in statements:
        db.execute(*st) if isinstance(st, tuple) else db.execute(st)
    db.commit()
    db.close()


def test_an_intact_log_verifies_and_its_head_matches(tmp_path):
    log = _log(tmp_path)
    head = log.head()
    assert head["rows"] == 8 and len(head["signature"]) == 64
    assert log.verify() == {"ok": True, "rows": 8, "first_bad_id": None, "reason": None, "keyed_from": 1}
    log.append("event", "later")  # a log that grew since the head was recorded still reaches it
    assert log.verify(head)["ok"]


def test_an_edited_payload_is_detected(tmp_path):
    log = _log(tmp_path)
    _sql(log.path, "UPDATE log SET payload = '{\"k\":2,\"on\":false}' WHERE id = 3")
    v = log.verify()
    assert not v["ok"] and v["first_bad_id"] == 3 and v["reason"].startswith("row 3: its HMAC does not match")


def test_an_edited_timestamp_is_detected(tmp_path):
    log = _log(tmp_path)
    _sql(log.path, "UPDATE log SET ts = ts - 3600 WHERE id = 5")
    assert log.verify()["first_bad_id"] == 5


def test_a_deleted_row_is_detected(tmp_path):
    log = _log(tmp_path)
    _sql(log.path, "DELETE FROM log WHERE id = 2")
    v = log.verify()
    assert not v["ok"] and v["first_bad_id"] == 2 and v["reason"] == "row 2 is missing (the next row is 3): rows " \
                                                                      "were deleted"


def test_a_cut_off_tail_is_detected_against_a_recorded_head_and_by_the_writer(tmp_path):
    log = _log(tmp_path, 60)
    head = log.head()  # recorded elsewhere by an auditor
    forged = {**head, "rows": 10, "head_hash": "f" * 64}
    assert "signature is not this console's" in log.verify(forged)["reason"]
    _sql(log.path, "DELETE FROM log WHERE id > 10")
    v = log.verify()
    assert not v["ok"] and v["first_bad_id"] == 11, v
    log.close()
    later = RunLog(log.path)  # after a restart: the head the writer signed knows (it passed before #28)
    assert later.proof == {"ok": False, "rows": 10, "first_bad_id": 11, "keyed_from": 1,
                           "reason": "the log has 10 rows but its signed head had 60: its tail was cut off "
                                     "(row 11 on)"}
    v = later.verify(head)
    assert not v["ok"] and v["rows"] == 10 and v["first_bad_id"] == 11


def test_a_chain_downgraded_to_unkeyed_hashes_is_detected_at_start(tmp_path):
    """The attacker rewrites every row as plain SHA-256 and moves ``keyed_from`` past the
    end: every row then checks as a legacy row. The signed head file still says where the
    keyed chain starts."""
    from manway.server import logchain

    log = _log(tmp_path, 6)
    log.close()
    db = sqlite3.connect(log.path)
    prev = logchain.GENESIS
    for rid, ts, kind, run_id, name, payload in db.execute(
            "SELECT id, ts, kind, run_id, name, payload FROM log ORDER BY id").fetchall():
        payload = payload.replace('"on":true', '"on":false')
        h = logchain.legacy_hash(prev, rid, ts, kind, run_id, name, payload)
        db.execute("UPDATE log SET payload = ?, prev_hash = ?, hash = ? WHERE id = ?", (payload, prev, h, rid))
        prev = h
    db.execute("UPDATE meta SET v = '7' WHERE k = 'keyed_from'")
    db.commit()
    db.close()
    later = RunLog(log.path)
    assert not later.proof["ok"] and later.proof["first_bad_id"] == 1, later.proof
    assert later.proof["reason"] == ("the keyed chain should start at row 1 but the log says 7: rows 1 to 6 were "
                                     "downgraded to unkeyed SHA-256 hashes")
    later.append("event", "next")  # and it stays reported after the server's next row
    assert later.verify()["first_bad_id"] == 1


def test_an_edit_re_hashed_without_the_key_is_detected(tmp_path):
    """The attacker edits row 3 and recomputes every later hash, plain SHA-256 (the old
    chain) or HMAC with a guessed key: the chain verifies its links but not its keys."""
    from manway.server import logchain

    log = _log(tmp_path)
    log.close()
    db = sqlite3.connect(log.path)
    rows = db.execute("SELECT id, ts, kind, run_id, name, payload FROM log ORDER BY id").fetchall()
    for rehash in (logchain.legacy_hash, lambda *a: logchain.row_mac(b"guessed-key", *a)):
        prev = logchain.GENESIS
        for rid, ts, kind, run_id, name, payload in rows:
            if rid == 3:
                payload = '{"k":2,"on":false}'
            h = rehash(prev, rid, ts, kind, run_id, name, payload)
            db.execute("UPDATE log SET payload = ?, prev_hash = ?, hash = ? WHERE id = ?", (payload, prev, h, rid))
            prev = h
        db.commit()
        v = RunLog(log.path).verify()
        assert not v["ok"] and v["first_bad_id"] == 1, v  # every row fails its key
    db.close()


def test_flipped_bytes_are_reported_not_raised(tmp_path):
    """64 bytes flipped in the rows' text (UTF-8 no more), then 64 anywhere in the file:
    verify says ok: false with the reason, it never raises."""
    import random

    log = _log(tmp_path, 40)
    log.close()
    clean = open(log.path, "rb").read()
    bad = tmp_path / "flipped.sqlite3"
    shutil.copy(log.path + ".key", str(bad) + ".key")
    raw = bytearray(clean)
    at = raw.find(b'{"k":20,')
    raw[at + 2:at + 3] = b"\xff"  # inside one row's text: the file is sound, the text is not UTF-8
    bad.write_bytes(raw)
    v = RunLog(bad).verify()
    assert v["first_bad_id"] == 21 and v["reason"] == ("row 21: its payload is not valid UTF-8 (bytes of the file "
                                                        "were altered)")
    raw = bytearray(clean)
    for k in range(64):
        raw[at + k * 3] ^= 0xC0
    bad.write_bytes(raw)
    v = logchain_verify(bad)
    assert not v["ok"] and v["reason"].startswith("the database file is damaged"), v
    for seed in range(6):
        rng = random.Random(seed)
        raw = bytearray(open(log.path, "rb").read())
        for _ in range(64):
            raw[rng.randrange(len(raw))] ^= 1 << rng.randrange(8)
        bad.write_bytes(raw)
        v = logchain_verify(bad)
        assert v["ok"] or v["reason"], v


def logchain_verify(path):
    from manway.server import logchain

    return logchain.verify(str(path), logchain.load_key(str(path), create=False), 1)


def test_the_key_lives_outside_the_database_and_is_never_replaced(tmp_path):
    import stat

    log = _log(tmp_path, 2)
    key_file = tmp_path / "a.sqlite3.key"
    assert stat.S_IMODE(key_file.stat().st_mode) == 0o600 and log.key.decode() in key_file.read_text()
    assert log.key not in open(log.path, "rb").read()
    log.close()
    key_file.unlink()
    with pytest.raises(UnavailableError, match="its key file .* is missing"):
        RunLog(log.path)
    assert RunLog(log.path, key=log.key.decode()).verify()["ok"]  # the key from the settings


def test_a_log_from_before_the_keyed_chain_verifies_and_says_where_the_key_starts(tmp_path):
    from manway.server import logchain

    path = tmp_path / "old.sqlite3"
    db = sqlite3.connect(path)
    db.executescript("CREATE TABLE log (id INTEGER PRIMARY KEY, ts REAL NOT NULL, kind TEXT NOT NULL, run_id INTEGER, "
                     "name TEXT NOT NULL, payload TEXT NOT NULL, prev_hash TEXT NOT NULL, hash TEXT NOT NULL);")
    prev = logchain.GENESIS
    for rid in (1, 2, 3):
        h = logchain.legacy_hash(prev, rid, 1.5 * rid, "event", None, "old", "{}")
        db.execute("INSERT INTO log VALUES (?, ?, 'event', NULL, 'old', '{}', ?, ?)", (rid, 1.5 * rid, prev, h))
        prev = h
    db.commit()
    db.close()
    log = RunLog(path)
    log.append("event", "new")
    v = log.verify()
    assert v["ok"] and v["keyed_from"] == 4 and v["rows"] == 5
    assert log.rows(after=3)[0].name == "chain_keyed"


def test_many_writers_share_commits_and_every_row_is_durable(tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    log = RunLog(tmp_path / "g.sqlite3")
    with ThreadPoolExecutor(16) as pool:
        ids = list(pool.map(lambda k: log.append("event", "burst", {"k": k}), range(400)))
    assert sorted(ids) == list(range(1, 401))
    assert log.commits < 400  # grouped: fewer fsyncs than rows
    assert log.verify()["ok"] and log.count() == {"event": 400}


def test_append_async_commits_without_blocking_the_loop(tmp_path):
    import asyncio

    log = RunLog(tmp_path / "h.sqlite3")

    async def main():
        ids = await asyncio.gather(*(log.append_async("event", "stop", {"k": k}) for k in range(50)))
        return ids

    assert sorted(asyncio.run(main())) == list(range(1, 51))
    assert [r.payload["k"] for r in log.rows(limit=100)] == list(range(50))


def test_a_failed_commit_refuses_every_later_write(tmp_path):
    log = _log(tmp_path, 2)
    _sql(log.path, "CREATE TRIGGER refuse BEFORE INSERT ON log BEGIN SELECT RAISE(ABORT, 'disk full'); END")
    with pytest.raises(UnavailableError, match="could not be written: disk full"):
        log.append("event", "x")
    with pytest.raises(UnavailableError):
        log.append("event", "y")
    assert log.count() == {"command": 2}


def test_wal_and_full_sync(tmp_path):
    log = RunLog(tmp_path / "c.sqlite3")
    assert log._db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert log._db.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL


@pytest.mark.parametrize("last, state", [("PICK", "FAULT"), ("ESTOP", "FAULT"), ("DONE", "IDLE"), ("IDLE", "IDLE")])
def test_restart_comes_up_safe(tmp_path, last, state):
    log = RunLog(tmp_path / "runs.sqlite3")
    log.append("event", "holds", {"after_perceive": False, "before_insert": True}, run_id=4)
    log.append("state", "transition", {"from": "X", "to": last}, run_id=4)
    log.close()
    from tests.server.sweep import SWEEP  # restart rules are the machine's, whatever the phases

    with client_for(create_app(settings(tmp_path), handlers=SWEEP)) as c:
        t = c.get("/api/task").json()
        assert t["state"] == state and not t["busy"]
        assert t["holds"] == {"after_perceive": False, "before_insert": True}  # as acknowledged
        run4 = c.get("/api/runs").json()[0]
        if last == "PICK":  # the run the service stopped in is marked, with the reason
            assert run4["last_state"] == "INTERRUPTED"
            assert run4["reason"].startswith("interrupted: the service stopped during PICK (killed, crashed or "
                                             "lost power); restarted at ")
        else:
            assert run4["last_state"] == last and run4["reason"] is None
        if state == "FAULT":
            assert t["fault_reason"] == f"restarted after the service stopped in {last}; the run's results are lost"
            assert c.post("/api/task/step", headers=cmd("k")).status_code == 409
            # nothing moves before the operator acknowledges: after a crash the robot may be anywhere
            for url, body, what in (("/api/arm/move", {"q": HOME_Q}, "move the arm"),
                                    ("/api/base/move", {"v": 0.1, "omega": 0.0, "duration_s": 1.0}, "move the base"),
                                    ("/api/gripper", {"on": True}, "switch the gripper")):
                r = c.post(url, json=body, headers=cmd(f"before-ack-{url[5:].replace('/', '-')}"))
                assert r.status_code == 409 and r.json() == err(409, "state", (
                    f"cannot {what}: the console restarted after the service stopped in {last}, so where the "
                    "robot stands is not known; acknowledge with a reset first"))
            assert c.post("/api/scene/reset", json={}, headers=AUTH).status_code == 409
            assert c.post("/api/reset", headers=AUTH).json()["state"] == "IDLE"
            assert c.post("/api/arm/move", json={"q": HOME_Q}, headers=cmd("after-ack")).status_code == 200
            wait_still(c)
        s = c.get("/api/state").json()
        assert not s["arm_moving"] and s["base_twist"] == STILL
        assert c.get("/api/log/verify").json()["ok"]
        # the next run gets a new id
        c.post("/api/task/step", params={"wait": True}, headers=cmd("n"))
        assert c.get("/api/task").json()["run_id"] == 5


@pytest.mark.slow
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


@pytest.mark.slow
def test_kill_9_mid_insert_marks_the_run_interrupted_and_keeps_the_holds(tmp_path):
    proc, url = start_server(tmp_path, module="tests.server.sweep_serve", MANWAY_REALTIME_FACTOR=1, SWEEP_SLOW="INSERT")
    try:
        with httpx.Client(base_url=url, headers=AUTH, timeout=30) as c:
            c.post("/api/task/holds", json={"after_perceive": False, "before_insert": True}).raise_for_status()
            c.post("/api/task/run", headers={"Idempotency-Key": "run"}).raise_for_status()
            t0 = time.time()
            while c.get("/api/task").json()["hold"] is None:
                assert time.time() - t0 < 60
                time.sleep(0.05)
            c.post("/api/task/approve").raise_for_status()
            t = c.get("/api/task").json()
            assert t["state"] == "INSERT" and t["busy"]
            run = t["run_id"]
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    proc, url = start_server(tmp_path)
    try:
        with httpx.Client(base_url=url, headers=AUTH, timeout=10) as c:
            summary = c.get("/api/runs").json()[-1]
            assert summary["run_id"] == run and summary["last_state"] == "INTERRUPTED"
            assert "the service stopped during INSERT" in summary["reason"]
            assert c.get(f"/api/runs/{run}").json()["transitions"][-1]["to_state"] == "INTERRUPTED"
            t = c.get("/api/task").json()
            assert t["state"] == "FAULT" and t["holds"] == {"after_perceive": False, "before_insert": True}
            r = c.post("/api/arm/move", json={"q": HOME_Q}, headers={"Idempotency-Key": "m"})
            assert r.status_code == 409 and "acknowledge with a reset first" in r.json()["detail"]
            assert c.get("/api/log/verify").json()["ok"]
            assert c.get("/api/metrics").json()["table4"]["task_success"] == [0, 1]  # a try that failed
    finally:
        proc.terminate()
        proc.wait(10)
