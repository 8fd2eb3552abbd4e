"""``/ws/command``: the token, acknowledgements in the REST shapes, malformed messages
answered without dropping the socket, the e-stop first, the rate limit, and the link
watchdog (the real app and twin)."""

import json
import time

import pytest
from starlette.websockets import WebSocketDisconnect

from manway.server.api.main import create_app
from tests.server.conftest import HOME_Q, TOKEN, client_for, err, settings


def _strict_json(text: str):
    """Parse as a strict JSON reader would (no NaN or Infinity)."""
    def refuse(name):
        raise ValueError(f"{name} is not JSON")
    return json.loads(text, parse_constant=refuse)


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
        msg = "List should have at least 6 items after validation, not 5"
        assert ws.receive_json() == {"id": 1, "ok": False, "error": {
            "status": 422, "error": "validation", "detail": f"q: {msg}",
            "errors": [{"loc": ["q"], "msg": msg, "type": "too_short"}]}}
        ws.send_json({"id": 2, "type": "estop"})
        ack = ws.receive_json()
        assert ack["id"] == 2 and ack["ok"] and ack["result"]["state"] == "ESTOP"
        ws.send_json({"id": 3, "type": "move_joints", "q": HOME_Q, "idempotency_key": "w2"})
        assert ws.receive_json()["error"] == err(409, "state", "cannot move the arm: the console is e-stopped; "
                                                               "reset first")
        ws.send_json({"id": 4, "type": "reset"})
        assert ws.receive_json()["result"]["state"] == "IDLE"
        ws.send_json({"id": 5, "type": "fly"})
        error = ws.receive_json()["error"]
        assert error["status"] == 422 and error["errors"][0]["type"] == "union_tag_invalid"
        assert "'move_joints'" in error["errors"][0]["msg"]  # the valid types are named


MOVE = '{"id": "m", "type": "move_joints", "idempotency_key": "k", "q": [0, 0, 0, 0, 0, 0], '


@pytest.mark.shared_console
@pytest.mark.parametrize("text, mid, loc, kind", [
    (MOVE + '"speed": [0.5, 0.5]}', "m", ["speed"], "float_type"),
    (MOVE + '"speed": []}', "m", ["speed"], "float_type"),
    (MOVE + '"speed": [[0.5]]}', "m", ["speed"], "float_type"),
    (MOVE.replace("[0, 0,", "[" + "9" * 400 + ", 0,") + '"speed": 0.5}', "m", ["q", 0], "float_type"),
    ('{"id": "d", "type": "state", "x": ' + "[" * 2000 + "]" * 2000 + "}", None, [], "json_invalid"),
    ('{"id": NaN, "type": "state"}', None, [], "json_invalid"),
    ('{"id": Infinity, "type": "estop"}', None, [], "json_invalid"),
    ('{"id": 1e400, "type": "state"}', None, ["id"], "string_type"),  # read as inf: no id
    ('{"id": ' + "9" * 400 + ', "type": "state"}', None, ["id"], "string_type"),
    ('{"id": {"a": 1}, "type": "state"}', None, ["id"], "string_type"),
    ("[]", None, [], "model_type"),
    ('"estop"', None, [], "model_type"),
    ("{", None, [], "json_invalid"),
    ('{"id": 7, "type": "gripper", "on": "yes", "idempotency_key": "g"}', 7, ["on"], "bool_type"),
    ('{"id": 8, "type": "move_base", "v": 0.1, "omega": 0, "duration_s": 1}', 8, ["idempotency_key"], "missing"),
    ('{"id": 9, "type": "gripper", "on": true, "idempotency_key": "a b"}', 9, ["idempotency_key"],
     "string_pattern_mismatch"),
    ('{"id": 10, "type": "move_base", "v": NaN, "omega": 0, "duration_s": 1, "idempotency_key": "b"}', None, [],
     "json_invalid"),
    ('{"id": 11}', 11, [], "union_tag_not_found"),
])
def test_every_malformed_message_gets_one_error_answer_and_the_socket_stays_open(client, text, mid, loc, kind):
    with client.websocket_connect(f"/ws/command?token={TOKEN}") as ws:
        ws.send_text(text)
        answer = _strict_json(ws.receive_text())  # the answer itself is strict JSON (no NaN echoed)
        assert answer["id"] == mid and answer["ok"] is False and answer["error"]["status"] == 422
        first = answer["error"]["errors"][0]
        assert answer["error"]["error"] == "validation" and answer["error"]["detail"]
        assert first["loc"][:len(loc)] == loc and first["type"] == kind, first
        ws.send_json({"id": "after", "type": "heartbeat"})  # still open, still answering
        assert ws.receive_json() == {"id": "after", "ok": True, "result": {"motion_watched": False}}
    s = client.get("/api/state").json()
    assert not s["arm_moving"] and not s["stopped"]


def test_an_authenticated_estop_stops_first_whatever_else_it_carries(client):
    with client.websocket_connect(f"/ws/command?token={TOKEN}") as ws:
        ws.send_json({"id": {"not": "an id"}, "type": "estop", "because": "it is an e-stop"})
        ack = ws.receive_json()
        assert ack["ok"] and ack["id"] is None and ack["result"]["state"] == "ESTOP"
    assert client.get("/api/state").json()["stopped"]


def test_a_flood_is_rate_limited_but_the_estop_never_is(tmp_path):
    with client_for(create_app(settings(tmp_path, ws_max_msgs_per_s=20))) as c, \
            c.websocket_connect(f"/ws/command?token={TOKEN}") as ws:
        for k in range(60):
            ws.send_json({"id": k, "type": "state"})
        answers = [ws.receive_json() for _ in range(60)]
        limited = [a for a in answers if not a["ok"]]
        assert 30 <= len(limited) <= 45 and all(a["ok"] for a in answers[:20])
        assert limited[0]["error"] == err(429, "rate_limited", "more than 20 messages per second on this socket "
                                              "(MANWAY_WS_MAX_MSGS_PER_S); nothing was done, slow down")
        for k in range(30):
            ws.send_json({"id": f"e{k}", "type": "estop"})
        stops = [ws.receive_json() for _ in range(30)]
        assert all(a["ok"] and a["result"]["state"] == "ESTOP" for a in stops)
        assert c.get("/api/metrics").json()["estop_latency_ms"]["n"] == 30
        time.sleep(1.1)  # the bucket refills
        ws.send_json({"id": "later", "type": "state"})
        assert ws.receive_json()["ok"]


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
        assert rows[-1]["name"] == "link_lost" and rows[-1]["payload"] == {"reason": "the command socket closed",
                                                                   "by": {"station": "script@127.0.0.1",
                                                                          "client": "script"}}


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
            while c.get("/api/state").json()["arm_moving"]:  # the move itself is far longer (_slow_move)
                assert time.perf_counter() - t0 < 30.0, "the silent socket's motion never halted"
                time.sleep(0.02)
            assert time.perf_counter() - t0 > 0.1  # not before the heartbeat timeout
            # the halt's row names the socket's silence (it is logged beside the halt: wait for it)
            rows = []
            while not rows and time.perf_counter() - t0 < 30.0:
                rows = [r["payload"] for r in c.get("/api/log", params={"kind": "command"}).json()
                        if "reason" in r["payload"]]
            assert rows and rows[-1]["reason"] == "no message for 0.30 s" and rows[-1]["by"]["client"] == "script"
