"""The e-stop route against a live server: the stop is applied first, and its record never
holds up the event loop (it once wrote an fsync'd row on the loop, and a flood of stops
dropped telemetry to 1 Hz)."""

import threading

import httpx

from tests.server.conftest import AUTH, InProcessServer


def test_the_stop_is_applied_at_once_and_its_record_waits_off_the_loop(tmp_path):
    srv = InProcessServer(tmp_path)
    console = srv.app.state.console
    try:
        answer = {}
        with console.machine._lock:  # the machine is busy elsewhere: the stop's record must wait
            t = threading.Thread(target=lambda: answer.update(r=httpx.post(srv.url + "/api/estop", headers=AUTH,
                                                                           timeout=30)))
            t.start()
            while not console.sim.twin.stopped:  # applied without the machine's lock
                assert t.is_alive()
            for _ in range(3):  # and the loop serves everyone meanwhile
                assert httpx.get(srv.url + "/api/health", timeout=5).status_code == 200
            assert t.is_alive() and "r" not in answer  # answered only once recorded
        t.join(30)
        assert answer["r"].status_code == 200 and answer["r"].json()["state"] == "ESTOP"
        rows = httpx.get(srv.url + "/api/log", params={"kind": "command"}, timeout=5).json()
        assert rows[-1]["name"] == "estop"
    finally:
        srv.close()
