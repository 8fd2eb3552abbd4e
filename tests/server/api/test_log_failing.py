"""The log never breaks the stop (#28): with the run log's file locked by another process,
or its database full, ``POST /api/estop`` still answers 200 at once, /api/health raises an
alarm, other commands get 503 without running, and when the log is writable again
everything recovers by itself: the stop's rows are written in order and commands work.
Before, the stop answered 503 after 5-8 s and every command stayed 503 until a restart."""

import subprocess
import sys
import time

from manway.server.api.main import create_app
from tests.server.conftest import AUTH, client_for, cmd, settings

HOLD_LOCK = ("import sqlite3, sys\n"
             "db = sqlite3.connect(sys.argv[1], isolation_level=None)\n"
             "db.execute('BEGIN IMMEDIATE')\n"  # the write lock, as another program would hold it
             "print('locked', flush=True)\n"
             "sys.stdin.readline()\n"
             "db.execute('ROLLBACK')\n")


def _alarms(c) -> list:
    return c.get("/api/health").json()["alarms"]


def _until(pred, timeout_s: float = 15.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        out = pred()
        if out:
            return out
        time.sleep(0.05)
    raise AssertionError("never happened")


def _outage(c, break_log, mend_log) -> None:
    assert _alarms(c) == []
    break_log()

    def write_until_refused():  # rows that now cannot be written (a full file still has room in its last page)
        c.post("/api/task/holds", json={"after_perceive": True}, headers=AUTH)
        return _alarms(c)
    alarm = _until(write_until_refused)[0]
    assert alarm["source"] == "run_log" and alarm["kind"] == "unwritable" and alarm["reason"], alarm
    t0 = time.perf_counter()
    stop = c.post("/api/estop", headers=AUTH)
    assert stop.status_code == 200 and stop.json()["state"] == "ESTOP", stop.text
    assert time.perf_counter() - t0 < 1.0  # never behind the log
    r = c.post("/api/reset", headers=AUTH)
    assert r.status_code == 503 and "the run log cannot be written" in r.json()["detail"], r.json()
    assert c.get("/api/task").json()["state"] == "ESTOP"  # refused before anything ran
    mend_log()
    _until(lambda: _alarms(c) == [])
    assert c.post("/api/reset", headers=AUTH).status_code == 200  # by itself, no restart
    names = [r["name"] for r in c.get("/api/log", params={"limit": 1000}).json()
             if not r["name"].startswith("alarm_")]  # the alarm list's own rows come when it looks (5 Hz)
    i = names.index("estop")
    assert "log_recovered" in names[i:] and names[-1] == "transition"  # in order, nothing lost
    assert c.get("/api/log/verify").json()["ok"] is True
    assert c.post("/api/gripper", json={"on": False}, headers=cmd()).status_code == 200


def test_a_log_locked_by_another_process_never_delays_the_stop_and_recovers_by_itself(tmp_path):
    with client_for(create_app(settings(tmp_path))) as c:
        locker = {}

        def lock():
            locker["p"] = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, c.app.state.console.log.path],
                                           stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            assert locker["p"].stdout.readline().strip() == "locked"

        def unlock():
            locker["p"].communicate("\n", timeout=10)

        _outage(c, lock, unlock)


def test_a_full_log_never_fails_the_stop_and_recovers_when_there_is_room(tmp_path):
    """SQLite's own 'database or disk is full' (SQLITE_FULL), made by capping the file's pages."""
    with client_for(create_app(settings(tmp_path))) as c:
        db = c.app.state.console.log._db  # the writer's connection: the cap is per connection

        def fill():
            pages = db.execute("PRAGMA page_count").fetchone()[0]
            db.execute(f"PRAGMA max_page_count = {pages}")

        def make_room():
            db.execute("PRAGMA max_page_count = 1073741823")

        _outage(c, fill, make_room)
