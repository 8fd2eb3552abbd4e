"""The WebSocket endpoints: telemetry rate and content, Origin and token checks, commands
with acknowledgements, and a stalled client that does not slow the others (live server)."""

import asyncio
import json
import time

import pytest
from starlette.websockets import WebSocketDisconnect

from manway.server.api.main import create_app
from tests.server.conftest import TOKEN, InProcessServer, client_for, settings
from tests.server.sweep import SWEEP

FRAME_KEYS = {"type", "time_s", "wall_t", "q", "qdot", "base_pose_w", "base_twist", "tcp_pose_w",
              "gripper", "dam", "arm_moving", "stopped", "task", "events", "seq", "clearance", "service_started",
              "command", "alarms"}


def test_telemetry_stream_and_content(client):
    # the rate is a benchmark's figure (manway bench server: the healthy client's rate), not
    # a timed assertion: under a loaded CI the producer runs late, and the stream must still
    # be complete and in order
    with client.websocket_connect("/ws/telemetry") as ws:
        frames = [json.loads(ws.receive_text()) for _ in range(30)]
    assert [g["wall_t"] for g in frames] == sorted(g["wall_t"] for g in frames)
    f = frames[-1]
    assert set(f) == FRAME_KEYS
    assert len(f["q"]) == len(f["qdot"]) == 6 and set(f["base_pose_w"]) == {"frame", "x_m", "y_m", "yaw_deg"}
    assert len(f["tcp_pose_w"]["position_m"]) == 3 and len(f["tcp_pose_w"]["quat_wxyz"]) == 4
    assert f["base_pose_w"]["frame"] == f["tcp_pose_w"]["frame"] == f["dam"]["pose_w"]["frame"] == "world"
    assert f["dam"]["state"] == "on_stand" and f["gripper"]["vacuum_on"] is False
    assert f["task"]["state"] == "IDLE"
    assert f["clearance"]["now"] is None and f["clearance"]["verify_margin_m"] == 0.01  # watched near the man-way
    assert f["clearance"]["training_margin_m"] == 0.015
    assert [g["seq"] for g in frames] == sorted(g["seq"] for g in frames)
    assert frames[-1]["time_s"] > frames[0]["time_s"]  # the twin steps


def test_telemetry_shows_task_events(tmp_path):
    with client_for(create_app(settings(tmp_path), handlers=SWEEP)) as c, c.websocket_connect("/ws/telemetry") as ws:
        c.post("/api/task/run", headers={"Authorization": f"Bearer {TOKEN}", "Idempotency-Key": "ev"})
        moving = False
        for _ in range(500):
            f = json.loads(ws.receive_text())
            moving |= f["arm_moving"] and f["task"]["busy"]
            kinds = [(e["type"], e.get("to") or e.get("phase")) for e in f["events"]]
            if ("state", "DONE") in kinds:
                break
        assert moving  # frames show the phases' motion
        assert kinds.index(("state", "ATTACH")) < kinds.index(("result", "ATTACH")) < kinds.index(("state", "DONE"))
        assert f["task"]["state"] == "DONE"


def test_bad_origin_is_refused(client):
    with pytest.raises(WebSocketDisconnect) as e:
        with client.websocket_connect("/ws/telemetry", headers={"Origin": "http://evil.example"}) as ws:
            ws.receive_text()
    assert e.value.code == 1008
    with client.websocket_connect("/ws/telemetry", headers={"Origin": "http://127.0.0.1:8000"}) as ws:
        assert json.loads(ws.receive_text())["type"] == "telemetry"


@pytest.mark.parametrize("path", ["/ws/telemetry", "/ws/command"])
def test_the_pages_own_origin_is_accepted_on_a_remapped_port(client, path):
    """The console listens on 8000 but the browser reached it on another port (Docker's -p
    18473:8000, a proxy): its WebSockets carry that Origin and that Host, and must work; an
    Origin on any other port or host is still refused."""
    assert client.app.state.settings.port == 8000
    page = {"Host": "127.0.0.1:18473", "Origin": "http://127.0.0.1:18473"}
    with client.websocket_connect(path, headers=page) as ws:
        if path == "/ws/telemetry":
            assert json.loads(ws.receive_text())["type"] == "telemetry"
        else:
            ws.send_json({"id": 0, "type": "auth", "token": TOKEN})
            assert ws.receive_json() == {"id": 0, "ok": True, "result": {"auth": True}}
    for origin in ("http://127.0.0.1:9999", "http://evil.example:18473", "https://127.0.0.1:18473.evil.example"):
        with pytest.raises(WebSocketDisconnect) as e:
            with client.websocket_connect(path, headers={**page, "Origin": origin}) as ws:
                ws.receive_text()
        assert e.value.code == 1008, origin


def test_telemetry_without_open_reads_needs_the_token(tmp_path):
    with client_for(create_app(settings(tmp_path, open_reads="none"))) as c:
        with pytest.raises(WebSocketDisconnect) as e:
            with c.websocket_connect("/ws/telemetry") as ws:
                ws.receive_text()
        assert e.value.code == 1008
        with c.websocket_connect(f"/ws/telemetry?token={TOKEN}") as ws:
            assert json.loads(ws.receive_text())["type"] == "telemetry"


def test_a_stalled_client_does_not_slow_the_others(tmp_path):
    import websockets

    srv = InProcessServer(tmp_path)
    url = srv.url
    ws_url = url.replace("http", "ws") + "/ws/telemetry"

    async def main():
        stalled = await websockets.connect(ws_url, max_size=2**20, max_queue=1)  # never read
        healthy = [await websockets.connect(ws_url) for _ in range(3)]

        async def count(ws):
            n, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < 2.0:
                await ws.recv()
                n += 1
            return n / (time.perf_counter() - t0)

        rates = await asyncio.gather(*(count(w) for w in healthy))
        for w in healthy:
            await w.close()
        stalled.transport.abort()  # its close handshake would wait behind the unread frames
        # an oversize frame (> 1 MiB) closes the socket with 1009
        big = await websockets.connect(url.replace("http", "ws") + "/ws/command", max_size=None)
        await big.send("x" * (2 << 20))
        try:
            await asyncio.wait_for(big.recv(), 10)
        except websockets.ConnectionClosed as e:
            assert e.rcvd.code == 1009
        else:
            raise AssertionError("an oversize frame was accepted")
        return rates

    try:
        rates = asyncio.run(main())
    finally:
        srv.close()
    # a client that blocked behind the stalled one would get (almost) nothing; a fifth of the
    # 50 Hz stream leaves room for a loaded CI (the rate itself is manway bench server's figure)
    assert min(rates) >= 10, rates


def test_telemetry_clients_beyond_the_cap_get_1013_and_the_token_has_room_of_its_own(tmp_path):
    with client_for(create_app(settings(tmp_path, telemetry_max_clients=2))) as c:
        with c.websocket_connect("/ws/telemetry") as a, c.websocket_connect("/ws/telemetry") as b:
            a.receive_text(), b.receive_text()
            with pytest.raises(WebSocketDisconnect) as e:
                with c.websocket_connect("/ws/telemetry") as third:
                    third.receive_text()
            assert e.value.code == 1013
            assert e.value.reason == ("telemetry has its 2 clients without the token "
                                      "(MANWAY_TELEMETRY_MAX_CLIENTS); try again later")
            with c.websocket_connect(f"/ws/telemetry?token={TOKEN}") as operator:  # strangers cannot crowd it out
                assert json.loads(operator.receive_text())["type"] == "telemetry"


def test_a_telemetry_client_that_stopped_reading_is_dropped_by_the_pings(tmp_path):
    import websockets

    srv = InProcessServer(tmp_path, ws_ping_interval_s=0.5)
    bc = srv.app.state.broadcaster

    async def main() -> tuple[bool, float | None]:
        ws = await websockets.connect(srv.url.replace("http", "ws") + "/ws/telemetry", max_queue=1,
                                      ping_interval=None)  # never reads, so never answers a ping
        t0 = time.monotonic()
        while not bc.clients and time.monotonic() - t0 < 10.0:  # registered (wait on the state, not a clock)
            await asyncio.sleep(0.05)
        registered = len(bc.clients) == 1
        t1 = time.monotonic()
        while bc.clients and time.monotonic() - t1 < 20.0:
            await asyncio.sleep(0.05)
        dropped = None if bc.clients else time.monotonic() - t1
        ws.transport.abort()
        return registered, dropped

    try:
        registered, dropped = asyncio.run(main())
    finally:
        srv.close()
    assert registered
    assert dropped is not None  # its slot is free again: the pings, not the client, ended it
