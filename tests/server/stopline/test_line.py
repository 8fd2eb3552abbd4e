"""The stop on its own path (issue #28 item 1), against a real ``manway serve``: the stop
line answers and latches while the console's process is frozen, the twin applies it when
it runs again, the latch holds until an authorised reset, a stop needs no token but a
release does, a foreign page may not stop, and the line's death is an alarm and a restart."""

import os
import signal
import subprocess
import sys
import time

import httpx
import pytest

from tests.server.conftest import AUTH, HOME_Q, free_port, start_server


def _wait(pred, timeout_s=10.0, what="the condition"):
    t0 = time.time()
    while time.time() - t0 < timeout_s:
        v = pred()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError(f"{what} never held")


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    port = free_port()
    proc, url = start_server(tmp_path_factory.mktemp("line"), MANWAY_STOP_PORT=str(port), MANWAY_REALTIME_FACTOR="1")
    yield proc, url, f"http://127.0.0.1:{port}"
    proc.terminate()
    proc.wait(15)


@pytest.fixture
def console(srv):
    """The module's console at rest, its line serving, released again after the test."""
    proc, url, line = srv
    _wait(lambda: (httpx.get(url + "/api/health").json()["stop_line"] or {}).get("state") == "up", 20, "line up")
    yield proc, url, line
    os.kill(proc.pid, signal.SIGCONT)
    httpx.post(url + "/api/reset", headers=AUTH, timeout=10)


def test_the_line_imports_neither_torch_nor_mujoco_nor_the_web_framework():
    code = ("import sys, manway.server.stopline.line, manway.server.stopline.supervisor; "
            "print(sorted(m for m in ('torch', 'mujoco', 'numpy', 'fastapi', 'starlette', 'uvicorn') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "[]"


def test_the_line_latches_while_the_console_is_frozen_and_the_twin_applies_it_when_it_runs(console):
    proc, url, line = console
    q = list(HOME_Q)
    q[0] += 0.5
    httpx.post(url + "/api/arm/move", json={"q": q, "speed": 0.2}, headers={**AUTH, "Idempotency-Key": "frozen-1"},
               timeout=10).raise_for_status()
    before = httpx.get(line + "/health").json()["seq"]
    os.kill(proc.pid, signal.SIGSTOP)  # the console's event loop, GIL and twin: all frozen
    try:
        r = httpx.post(line + "/estop", timeout=5)  # no token: any station may stop
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["latched"] and body["seq"] == before + 1 and not body["token_ok"]
        h = httpx.get(line + "/health").json()
        assert h["latched"] and h["applied_seq"] < body["seq"]  # latched, not applied: the twin is frozen
    finally:
        os.kill(proc.pid, signal.SIGCONT)
    _wait(lambda: httpx.get(line + "/health").json()["applied_seq"] == body["seq"], 10, "applied")
    assert httpx.get(url + "/api/state").json()["stopped"]
    assert _wait(lambda: httpx.get(url + "/api/task").json()["state"] == "ESTOP", 10, "ESTOP")
    last = httpx.get(line + "/health").json()["last"]
    assert last["latch_to_applied_ms"] is not None and last["latch_to_applied_ms"] >= 0


def test_the_latch_holds_until_an_authorised_reset_and_the_log_says_who_stopped(console):
    _, url, line = console
    r = httpx.post(line + "/estop", content=f"token={AUTH['Authorization'][7:]}",
                   headers={"Content-Type": "text/plain"}, timeout=5)
    assert r.status_code == 200 and r.json()["token_ok"]
    _wait(lambda: httpx.get(url + "/api/task").json()["state"] == "ESTOP", 10, "ESTOP")
    assert httpx.post(url + "/api/reset", timeout=5).status_code == 401  # releasing always needs the token
    assert httpx.post(url + "/api/scene/reset", json={"seed": None}, headers=AUTH, timeout=10).status_code == 409
    time.sleep(0.1)
    assert httpx.get(url + "/api/state").json()["stopped"] and httpx.get(line + "/health").json()["latched"]
    assert httpx.post(url + "/api/reset", headers=AUTH, timeout=10).status_code == 200
    assert not httpx.get(url + "/api/state").json()["stopped"]
    assert not httpx.get(line + "/health").json()["latched"]
    health = httpx.get(url + "/api/health").json()
    assert health["stop_line"]["state"] == "up" and not health["stop_line"]["latched"]

    def logged():
        rows = httpx.get(url + "/api/log", params={"kind": "command", "limit": 1000}, headers=AUTH).json()
        return [r for r in rows if r["name"] == "estop" and r["payload"].get("via") == "stop_line"]
    rows = _wait(lambda: len(logged()) >= 2 and logged(), 10, "the line's stops logged")
    assert rows[-1]["payload"]["token_ok"] and rows[-1]["payload"]["from"].startswith("127.0.0.1:")
    assert not rows[-2]["payload"]["token_ok"]


def test_a_foreign_page_may_not_stop_and_the_console_page_gets_cors(console):
    _, url, line = console
    seq = httpx.get(line + "/health").json()["seq"]
    r = httpx.post(line + "/estop", headers={"Origin": "http://evil.example"}, timeout=5)
    assert r.status_code == 403 and "access-control-allow-origin" not in r.headers
    assert httpx.get(line + "/health").json()["seq"] == seq
    page = url  # the page's own origin: the console's scheme and name (any port)
    r = httpx.post(line + "/estop", headers={"Origin": page, "Content-Type": "text/plain"}, content="token=wrong",
                   timeout=5)
    assert r.status_code == 200 and r.headers["access-control-allow-origin"] == page and not r.json()["token_ok"]
    assert httpx.post(line + "/estop", headers={"Host": "rebound.example"}, timeout=5).status_code == 400


def test_the_line_stalled_or_killed_is_an_alarm_and_it_is_restarted(console):
    _, url, line = console
    st = httpx.get(url + "/api/health").json()["stop_line"]
    pid, restarts = st["pid"], st["restarts"]
    os.kill(pid, signal.SIGSTOP)
    try:
        alarms = _wait(lambda: [a for a in httpx.get(url + "/api/health").json()["alarms"]
                                if a["source"] == "stop_line"], 10, "a stop-line alarm")
        assert alarms[0]["kind"] == "stalled"
        assert "POST /api/estop still stops" in alarms[0]["reason"]
    finally:
        os.kill(pid, signal.SIGKILL)
    st = _wait(lambda: (lambda s: s["state"] == "up" and s["pid"] != pid and s)(
        httpx.get(url + "/api/health").json()["stop_line"]), 15, "the line restarted")
    assert st["restarts"] == restarts + 1 and st["last_exit"] == "killed by signal 9"
    assert httpx.get(url + "/api/components").json()["stop_line"]["available"]
    names = [e.get("name") for e in httpx.get(url + "/api/events").json()["events"]]
    assert "stop_line_down" in names and "stop_line_restarted" in names
    assert httpx.post(line + "/estop", timeout=5).json()["latched"]  # the new line stops
    _wait(lambda: httpx.get(url + "/api/task").json()["state"] == "ESTOP", 10, "ESTOP")


def test_the_line_exits_with_its_console(tmp_path):
    port = free_port()
    proc, url = start_server(tmp_path, MANWAY_STOP_PORT=str(port))
    pid = httpx.get(url + "/api/health").json()["stop_line"]["pid"]
    proc.kill()  # SIGKILL: no shutdown ran
    proc.wait(10)

    def gone():
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        with open(f"/proc/{pid}/stat") as f:  # a zombie waiting for its reaper is gone too
            return f.read().split(")")[-1].split()[0] == "Z"
    _wait(gone, 5, "the line's exit")


def test_a_taken_port_stops_the_console_from_starting_and_says_why(tmp_path):
    """The line cannot bind: it says which address and why and exits 2 (before, it aborted at
    shutdown, exit -6, with its parent-watch thread in a read of stdin); the console refuses
    to start without its stop line, naming the address."""
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(AssertionError, match="manway serve exited") as exc:
            start_server(tmp_path, MANWAY_STOP_PORT=str(port))
    assert "(exit 2)" in str(exc.value)
    text = "".join(p.read_text() for p in tmp_path.glob("serve-*.log"))
    assert f"stop line: cannot serve on 127.0.0.1:{port}" in text and "address already in use" in text
    assert f"the stop line did not start on 127.0.0.1:{port} (exit 2)" in text
    assert "Fatal Python error" not in text
