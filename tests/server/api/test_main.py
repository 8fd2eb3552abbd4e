"""The app's shape: health, OpenAPI, the security inventory, body limits, CORS."""

import json
import socket
from pathlib import Path

import pytest
from starlette.websockets import WebSocketDisconnect

from manway.server.api.main import create_app
from manway.server.api.security import require_read, require_token
from tests.server.conftest import AUTH, TOKEN, InProcessServer, client_for, err, settings


def test_health_and_state(client):
    h = client.get("/api/health")
    assert h.status_code == 200
    body = h.json()
    site = body.pop("site")
    assert body == {"status": "ok", "sim_running": True, "task_state": "IDLE", "alarms": [],
                    "stop_line": None}  # the test consoles serve no stop line
    assert site["name"] == "testbed" and site["manway"] == "hot" and len(site["sha256"]) == 64
    s = client.get("/api/state").json()
    assert len(s["q"]) == 6 and s["dam_state"] == "on_stand" and s["task"]["state"] == "IDLE"
    assert client.get("/").status_code == 200


def _access(route) -> object:
    """The access dependency of a route: require_read, require_token, or None (open)."""
    deps = [d.dependency for d in route.dependencies if d.dependency in (require_read, require_token)]
    assert len(deps) <= 1, (route.path, deps)
    return deps[0] if deps else None


def test_every_command_route_needs_the_token_and_every_route_is_in_openapi(client):
    from manway.server.api.routes import ROUTERS

    paths = client.get("/openapi.json").json()["paths"]
    inventory = {r.path: (_access(r), r.methods) for router in ROUTERS for r in router.routes}
    assert set(paths) == set(inventory)  # no route outside the routers, and every one documented
    assert len(inventory) >= 18
    open_routes = [p for p, (dep, _) in inventory.items() if dep is None]
    assert open_routes == ["/api/health"]
    commands = [p for p, (dep, _) in inventory.items() if dep is require_token]
    assert all(inventory[p][1] == {"POST"} for p in commands)
    assert all(inventory[p][1] == {"GET"} for p in inventory if p not in commands)
    for path in commands:
        url = path.replace("{name}", "PERCEIVE")
        resp = client.post(url, json={}, headers={"Idempotency-Key": "x1"})
        assert resp.status_code == 401, (url, resp.status_code)
        assert resp.headers["www-authenticate"] == "Bearer"
        assert resp.json() == err(401, "unauthorized", "a valid bearer token is required for commands")
        bad = client.post(url, json={}, headers={"Authorization": "Bearer wrong", "Idempotency-Key": "x1"})
        assert bad.status_code == 401
    # nothing moved and nothing ran
    assert client.get("/api/task").json()["state"] == "IDLE"
    assert client.get("/api/metrics").json()["executions"] == 0


def test_every_resource_has_one_router_included_from_one_place():
    from manway.server.api import routes

    modules = sorted(p.stem for p in Path(routes.__file__).parent.glob("*.py") if p.stem != "__init__")
    assert len(routes.ROUTERS) == len(modules)
    assert sorted(r.tags[0] for r in routes.ROUTERS) == sorted(modules)


def test_reads_need_the_token_off_loopback(tmp_path):
    with client_for(create_app(settings(tmp_path))) as c:
        c2 = type(c)(c.app, client=("10.1.2.3", 40000))
        assert c2.get("/api/state").status_code == 401
        assert c2.get("/api/state", headers=AUTH).status_code == 200
        assert c2.get("/api/health").status_code == 200


def test_oversize_body_gets_413(client):
    big = b'{"q": [' + b"0," * 5_000_000 + b'0]}'  # 10 MB
    r = client.post("/api/arm/move", content=big, headers={**AUTH, "Idempotency-Key": "big",
                                                            "Content-Type": "application/json"})
    assert r.status_code == 413
    assert r.json() == err(413, "too_large", "request body larger than 1000000 bytes")

    def chunks():  # streamed, no Content-Length: counted as it arrives
        yield b'{"q": ['
        for _ in range(200):
            yield b"0," * 25_000
        yield b"0]}"
    r = client.post("/api/arm/move", content=chunks(), headers={**AUTH, "Idempotency-Key": "big2",
                                                                 "Content-Type": "application/json"})
    assert r.status_code == 413
    assert client.get("/api/metrics").json()["executions"] == 0


def test_cors_allows_only_configured_origins(tmp_path):
    app = create_app(settings(tmp_path, cors_origins=["http://ops.example"]))
    with client_for(app) as c:
        ok = c.options("/api/estop", headers={"Origin": "http://ops.example", "Access-Control-Request-Method": "POST"})
        assert ok.headers.get("access-control-allow-origin") == "http://ops.example"
        bad = c.options("/api/estop", headers={"Origin": "http://evil.example",
                                               "Access-Control-Request-Method": "POST"})
        assert "access-control-allow-origin" not in bad.headers


def test_generated_token_when_unset(tmp_path):
    app = create_app(settings(tmp_path, token=None))
    assert len(app.state.token) >= 24 and app.state.token != TOKEN


@pytest.mark.shared_console
@pytest.mark.parametrize("host, ok", [
    ("attacker.example:8000", False), ("attacker.example", False), ("localhost.attacker.example", False),
    ("", False), ("localhost:8000", True), ("LOCALHOST", True), ("127.0.0.1:8000", True), ("[::1]:8000", True),
    ("10.0.0.7", True),  # an address cannot be rebound to another name
])
def test_a_foreign_host_header_is_refused_on_every_route(client, host, ok):
    """DNS rebinding: a page at attacker.example that re-points its name at the console
    sends Host: attacker.example; reads open to loopback must not answer it."""
    for path in ("/api/log", "/api/health", "/", "/viser/"):
        r = client.get(path, headers={"Host": host})
        assert (r.status_code != 400) == ok, (path, host, r.status_code)
        if not ok:
            assert r.json() == err(400, "bad_host", "unknown Host: this console answers to its own names only "
                                                    "(MANWAY_ALLOWED_HOSTS)")
    if not ok:
        with pytest.raises(WebSocketDisconnect) as e:
            with client.websocket_connect("/ws/telemetry", headers={"Host": host}) as ws:
                ws.receive_text()
        assert e.value.code == 1008


def test_several_host_headers_are_refused_whatever_their_order(tmp_path):
    """A foreign Host first and the console's after it passed: the check read the last one."""
    srv = InProcessServer(tmp_path)
    try:
        for hosts in (["attacker.example", "localhost"], ["localhost", "attacker.example"],
                      ["localhost", "localhost"]):
            with socket.create_connection(("127.0.0.1", srv.port), timeout=10) as s:
                head = "".join(f"Host: {h}\r\n" for h in hosts)
                s.sendall(f"GET /api/health HTTP/1.1\r\n{head}Connection: close\r\n\r\n".encode())
                reply = b""
                while chunk := s.recv(65536):
                    reply += chunk
            head, _, body = reply.partition(b"\r\n\r\n")
            assert head.startswith(b"HTTP/1.1 400"), (hosts, reply[:300])
            assert json.loads(body) == err(400, "bad_host", "exactly one Host header expected, got 2")
    finally:
        srv.close()


def test_allowed_host_names_default_to_the_machine_and_the_bound_name():
    import socket

    from manway.server.settings import Settings

    names = Settings(host="console.plant.example").allowed_host_names()
    assert {"localhost", "console.plant.example", socket.gethostname().lower()} <= names
    assert Settings(allowed_hosts=["Ops.Example"]).allowed_host_names() == {"ops.example"}
