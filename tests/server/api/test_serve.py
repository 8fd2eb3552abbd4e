"""``manway serve``: what it prints and logs about the token, and a clean stop on SIGTERM."""

import json
import signal

import httpx
from websockets.sync.client import connect

from manway.server.api.serve import banner
from manway.server.settings import Settings
from tests.server.conftest import TOKEN, start_server


def test_a_generated_token_is_printed_with_the_pages_address():
    lines = "\n".join(banner(Settings(token=None, port=8123), "gen-token-abcdef"))
    assert "gen-token-abcdef" in lines and "http://127.0.0.1:8123/#token=gen-token-abcdef" in lines


def test_a_token_set_by_manway_token_is_never_printed(tmp_path):
    """The real ``manway serve`` with MANWAY_TOKEN set: its whole output (what ``docker logs``
    or journald keep), requests with the token in their query included, has neither the
    token nor a ``#token=`` address; SIGTERM stops it
    cleanly (uvicorn shuts down, then re-raises the signal: exit -15 here, 0 as a container's
    PID 1, which ignores it)."""
    proc, url = start_server(tmp_path)
    # the page's live link sends the token in the query (browsers set no WebSocket headers),
    # and uvicorn logs every request's path
    with connect(url.replace("http", "ws") + f"/ws/telemetry?token={TOKEN}") as ws:
        assert json.loads(ws.recv(timeout=30))["type"] == "telemetry"
    assert httpx.get(f"{url}/api/task?token={TOKEN}", headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) in (0, -signal.SIGTERM)
    out = next(tmp_path.glob("serve-*.log")).read_text()
    assert f"Manway console: http://127.0.0.1:{url.rsplit(':', 1)[1]}/" in out
    assert "not printed" in out and "Application shutdown complete" in out and "Finished server process" in out
    assert "/ws/telemetry?token=<redacted>" in out and "/api/task?token=<redacted>" in out
    assert TOKEN not in out and "#token=" not in out
