"""Command ownership and the alarm list through the REST API (the real console): one
station holds command, another watches and may stop but not release the stop; handover by
request and grant, or a logged take-over; every row names its station; an alarm raised,
acknowledged and back to normal, in the run log."""

from __future__ import annotations

import time

from tests.server.conftest import AUTH

A = {**AUTH, "X-Manway-Station": "desk A", "X-Manway-Client": "page"}
B = {**AUTH, "X-Manway-Station": "desk B", "X-Manway-Client": "page"}


def until(what: str, fn, timeout_s: float = 10.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if (v := fn()) is not None and v is not False:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_one_station_commands_another_may_stop_but_not_release_the_stop(client):
    assert client.post("/api/command/claim", headers=A).json()["holder"] == {"station": "desk A", "client": "page"}
    r = client.post("/api/task/holds", json={"after_perceive": True}, headers=B)
    assert r.status_code == 409 and r.json()["in_command"] == {"station": "desk A", "client": "page"}
    assert r.json()["task_state"] == "IDLE" and "'desk A' (page) holds command" in r.json()["detail"]
    assert client.post("/api/command/claim", headers=B).status_code == 409
    assert client.post("/api/estop", headers=B).status_code == 200  # any station stops
    stop = client.get("/api/command").json()["stop_by"]
    assert (stop["station"], stop["via"]) == ("desk B", "api")
    r = client.post("/api/reset", headers=B)  # but only the station in command releases it
    assert r.status_code == 409 and r.json()["task_state"] == "ESTOP" and "desk A" in r.json()["detail"]
    assert client.get("/api/task").json()["state"] == "ESTOP"
    assert client.post("/api/reset", headers=A).status_code == 200
    assert client.get("/api/command").json()["stop_by"] is None
    rows = client.get("/api/log", params={"kind": "command", "limit": 1000}).json()
    by = {(r["name"], r["payload"]["by"]["station"]) for r in rows}
    assert {("command_claimed", "desk A"), ("estop", "desk B"), ("reset", "desk A")} <= by
    assert all(r["payload"]["by"]["client"] in ("page", "script", "service") for r in rows)
    state_rows = client.get("/api/log", params={"kind": "state", "limit": 1000}).json()
    assert [r["payload"]["by"]["station"] for r in state_rows if r["payload"].get("to") == "IDLE"][-1] == "desk A"


def test_handover_by_request_and_grant_and_a_logged_take_over(client):
    client.post("/api/command/claim", headers=A)
    asked = client.post("/api/command/request", headers=B).json()
    assert asked["holder"]["station"] == "desk A" and asked["request"]["station"] == "desk B"
    assert client.post("/api/command/grant", headers=B).status_code == 409  # only the holder grants
    assert client.post("/api/command/grant", headers=A).json()["holder"]["station"] == "desk B"
    assert client.post("/api/task/holds", json={"after_perceive": True}, headers=B).status_code == 200
    assert client.post("/api/command/take", json={"reason": ""}, headers=A).status_code == 422
    took = client.post("/api/command/take", json={"reason": "desk B left"}, headers=A).json()
    assert took["holder"]["station"] == "desk A" and took["request"] is None
    rows = client.get("/api/log", params={"kind": "command", "limit": 1000}).json()
    taken = [r["payload"] for r in rows if r["name"] == "command_taken"][-1]
    assert taken["reason"] == "desk B left" and taken["from"] == {"station": "desk B", "client": "page"}
    assert [r["payload"]["to"]["station"] for r in rows if r["name"] == "command_granted"] == ["desk B"]
    assert client.post("/api/command/release", headers=B).status_code == 409
    assert client.post("/api/command/release", headers=A).json()["holder"] is None
    # a script without the headers is the script at its address, and takes command with its first command
    assert client.post("/api/task/holds", json={"after_perceive": False}, headers=AUTH).status_code == 200
    assert client.get("/api/command").json()["holder"] == {"station": "script@127.0.0.1", "client": "script"}
    assert client.post("/api/command/claim", headers={**AUTH, "X-Manway-Station": "bad/name"}).status_code == 422


def test_an_alarm_is_raised_acknowledged_and_leaves_the_list_once_back_to_normal(client):
    client.post("/api/command/claim", headers=A)
    client.post("/api/estop", headers=A)
    alarm = until("the e-stop alarm", lambda: next((a for a in client.get("/api/alarms").json()
                                                    if a["key"] == "estop"), None))
    assert alarm["priority"] == 1 and alarm["active"] and alarm["acknowledged"] is None
    assert alarm["data"]["stopped_by"]["station"] == "desk A" and "E-STOP latched" in alarm["text"]
    assert client.post(f"/api/alarms/{alarm['id']}/ack", headers=B).status_code == 409  # a watching station
    acked = client.post(f"/api/alarms/{alarm['id']}/ack", headers=A).json()
    assert acked["acknowledged_by"] == {"station": "desk A", "client": "page"} and acked["active"]
    assert [a["id"] for a in client.get("/api/alarms").json()] == [alarm["id"]]  # acknowledged, still active
    client.post("/api/reset", headers=A)
    until("back to normal", lambda: client.get("/api/alarms").json() == [])
    past = client.get("/api/alarms", params={"past": True}).json()
    assert past[0]["id"] == alarm["id"] and past[0]["cleared"] >= past[0]["acknowledged"]
    assert client.post(f"/api/alarms/{alarm['id']}/ack", headers=A).status_code == 404
    names = [r["name"] for r in client.get("/api/log", params={"kind": "event", "limit": 1000}).json()
             if r["name"].startswith("alarm_")]
    assert names == ["alarm_raised", "alarm_acknowledged", "alarm_cleared"]
