"""The WebSocket endpoints: telemetry rate and content, Origin and token checks, commands
with acknowledgements, and a stalled client that does not slow the others (live server)."""

import asyncio
import json
import time

import pytest
from starlette.websockets import WebSocketDisconnect

from server.api.main import create_app
from tests.server.conftest import HOME_Q, TOKEN, InProcessServer, client_for, settings
from tests.server.sweep import SWEEP

FRAME_KEYS = {"type", "time_s", "wall_t", "q", "qdot", "base_pose_w", "base_twist", "tcp_pose_w",
              "gripper", "dam", "arm_moving", "stopped", "task", "events", "seq"}


def test_telemetry_rate_and_content(client):
    with client.websocket_connect("/ws/telemetry") as ws:
        frames, t0 = [], time.perf_counter()
        while time.perf_counter() - t0 < 1.0:
            frames.append(json.loads(ws.receive_text()))
        dt = time.perf_counter() - t0
    assert len(frames) / dt >= 30
    f = frames[-1]
    assert set(f) == FRAME_KEYS
    assert len(f["q"]) == len(f["qdot"]) == 6 and set(f["base_pose_w"]) == {"frame", "x_m", "y_m", "yaw_deg"}
    assert len(f["tcp_pose_w"]["position_m"]) == 3 and len(f["tcp_pose_w"]["quat_wxyz"]) == 4
    assert f["base_pose_w"]["frame"] == f["tcp_pose_w"]["frame"] == f["dam"]["pose_w"]["frame"] == "world"
    assert f["dam"]["state"] == "on_stand" and f["gripper"]["vacuum_on"] is False
    assert f["task"]["state"] == "IDLE"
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


def test_telemetry_without_open_reads_needs_the_token(tmp_path):
    with client_for(create_app(settings(tmp_path, open_reads="none"))) as c:
        with pytest.raises(WebSocketDisconnect) as e:
            with c.websocket_connect("/ws/telemetry") as ws:
                ws.receive_text()
        assert e.value.code == 1008
        with c.websocket_connect(f"/ws/telemetry?token={TOKEN}") as ws:
            assert json.loads(ws.receive_text())["type"] == "telemetry"


def test_command_socket_acknowledges_and_needs_the_token(client):
    with client.websocket_connect("/ws/command") as ws:
        ws.send_json({"id": 1, "type": "estop"})
        with pytest.raises(WebSocketDisconnect) as e:
            ws.receive_json()
        assert e.value.code == 1008
    assert client.get("/api/task").json()["state"] == "IDLE"  # the unauthenticated stop did nothing
    with client.websocket_connect("/ws/command") as ws:
        ws.send_json({"id": 0, "type": "auth", "token": TOKEN})
        assert ws.receive_json() == {"id": 0, "ok": True, "result": {"auth": True}}
        ws.send_json({"id": 1, "type": "move_joints", "q": HOME_Q[:5], "idempotency_key": "w1"})
        nack = ws.receive_json()
        assert nack == {"id": 1, "ok": False, "error": {"status": 422, "detail": "q must have shape (6,), got (5,)"}}
        ws.send_json({"id": 2, "type": "estop"})
        ack = ws.receive_json()
        assert ack["id"] == 2 and ack["ok"] and ack["result"]["state"] == "ESTOP"
        ws.send_json({"id": 3, "type": "move_joints", "q": HOME_Q, "idempotency_key": "w2"})
        assert ws.receive_json()["error"]["status"] == 409
        ws.send_json({"id": 4, "type": "reset"})
        assert ws.receive_json()["result"]["state"] == "IDLE"
        ws.send_json({"id": 5, "type": "fly"})
        assert ws.receive_json()["error"]["detail"].startswith("unknown message type 'fly'")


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
    assert min(rates) >= 30, rates


def _slow_move(ws, key):
    q = list(HOME_Q)
    q[0] = 1.2
    ws.send_json({"id": key, "type": "move_joints", "q": q, "speed": 0.05, "idempotency_key": key})
    assert ws.receive_json()["ok"]


def test_closing_the_command_socket_halts_its_motion(tmp_path):
    with client_for(create_app(settings(tmp_path, realtime_factor=1.0))) as c:
        with c.websocket_connect(f"/ws/command?token={TOKEN}") as ws:
            _slow_move(ws, "drop-1")
            assert c.get("/api/state").json()["arm_moving"]
        t0 = time.perf_counter()
        while c.get("/api/state").json()["arm_moving"]:
            assert time.perf_counter() - t0 < 1.0
        rows = c.get("/api/log", params={"kind": "command"}).json()
        assert rows[-1]["name"] == "link_lost" and rows[-1]["payload"] == {"reason": "the command socket closed"}


def test_a_silent_command_socket_halts_its_motion_after_the_timeout(tmp_path):
    with client_for(create_app(settings(tmp_path, realtime_factor=1.0, heartbeat_timeout_s=0.3))) as c:
        with c.websocket_connect(f"/ws/command?token={TOKEN}") as ws:
            _slow_move(ws, "hb-1")
            for _ in range(8):  # heartbeats keep it going
                time.sleep(0.1)
                ws.send_json({"id": "hb", "type": "heartbeat"})
                assert ws.receive_json()["result"] == {"motion_watched": True}
            assert c.get("/api/state").json()["arm_moving"]
            t0 = time.perf_counter()
            while c.get("/api/state").json()["arm_moving"]:
                assert time.perf_counter() - t0 < 0.3 + 0.5
            assert time.perf_counter() - t0 > 0.1
            assert c.get("/api/log", params={"kind": "command"}).json()[-1]["payload"] == {
                "reason": "no message for 0.30 s"}
