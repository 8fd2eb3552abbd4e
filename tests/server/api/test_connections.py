"""The server's doors under abuse (real uvicorn, real sockets): silent and trickling
connections are closed, many of them never turn the e-stop away, and a connection cap
closes only what would exhaust the process."""

import socket
import time

import httpx
import pytest

from tests.server.conftest import AUTH, InProcessServer


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    s = InProcessServer(tmp_path_factory.mktemp("doors"), header_timeout_s=0.6, body_timeout_s=0.6,
                        max_connections=400)
    yield s
    s.close()


def _connect(url: str) -> socket.socket:
    host, port = url.removeprefix("http://").split(":")
    return socket.create_connection((host, int(port)), timeout=5)


def _closed_by_server(sock: socket.socket, within_s: float) -> bool:
    sock.settimeout(within_s)
    try:
        return sock.recv(1024) == b""
    except TimeoutError:
        return False
    except ConnectionResetError:
        return True


def test_a_silent_connection_is_closed_and_a_trickling_one_too(srv):
    silent = _connect(srv.url)
    assert _closed_by_server(silent, 3.0)
    trickle = _connect(srv.url)
    t0 = time.time()
    closed = False
    for ch in b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: " + b"a" * 100:
        try:
            trickle.send(bytes([ch]))
        except OSError:
            closed = True
            break
        time.sleep(0.05)
        if time.time() - t0 > 3:
            break
    assert closed or _closed_by_server(trickle, 1.0)
    assert time.time() - t0 < 3.5
    with httpx.Client(base_url=srv.url) as c:  # an honest kept-alive client is served, twice
        assert c.get("/api/health").status_code == 200
        time.sleep(0.3)
        assert c.get("/api/health").status_code == 200


def test_hundreds_of_silent_connections_never_turn_the_estop_away(srv):
    """uvicorn's limit_concurrency (200) once counted them and answered every stop 503."""
    silent = [_connect(srv.url) for _ in range(300)]
    try:
        r = httpx.post(srv.url + "/api/estop", headers=AUTH, timeout=5)
        assert r.status_code == 200 and r.json()["state"] == "ESTOP"
        assert httpx.get(srv.url + "/api/health", timeout=5).status_code == 200
    finally:
        for s in silent:
            s.close()
    httpx.post(srv.url + "/api/reset", headers=AUTH, timeout=5)


def test_a_full_house_of_idle_connections_makes_room_for_the_estop(srv):
    """At the cap (400 here) the oldest idle connection is closed for the new one: idle
    connections, however many, never turn a request away."""
    held = [_connect(srv.url) for _ in range(420)]
    try:
        time.sleep(0.2)
        r = httpx.post(srv.url + "/api/estop", headers=AUTH, timeout=5)
        assert r.status_code == 200 and r.json()["state"] == "ESTOP"
        assert _closed_by_server(held[0], 0.5)  # the oldest made room
    finally:
        for s in held:
            s.close()
    httpx.post(srv.url + "/api/reset", headers=AUTH, timeout=5)


def test_a_command_socket_without_the_token_may_not_sit_idle(srv):
    import asyncio

    import websockets

    async def idle() -> tuple[int, str]:
        async with websockets.connect(srv.url.replace("http", "ws") + "/ws/command") as ws:
            try:
                await asyncio.wait_for(ws.recv(), 5)
            except websockets.ConnectionClosed as e:
                return e.rcvd.code, e.rcvd.reason
        return 0, ""

    assert asyncio.run(idle()) == (1008, "no auth message within 0.6 s")


def test_a_body_that_stops_arriving_gets_408(srv):
    sock = _connect(srv.url)
    sock.sendall(b"POST /api/gripper HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: " + AUTH["Authorization"].encode()
                 + b"\r\nIdempotency-Key: slow-body\r\nContent-Type: application/json\r\nContent-Length: 40\r\n\r\n"
                 + b'{"on": tr')
    sock.settimeout(5)
    answer = sock.recv(4096)
    assert answer.startswith(b"HTTP/1.1 408") and b"did not arrive within 0.6 s" in answer
    sock.close()
