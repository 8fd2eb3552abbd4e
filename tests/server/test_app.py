"""The console app starts with the real twin and serves its state."""

from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings


def test_health_and_state():
    app = create_app(Settings(realtime_factor=0))
    with TestClient(app) as client:
        assert client.get("/api/health").json() == {"status": "ok"}
        s = client.get("/api/state").json()
        assert len(s["q"]) == 6 and s["dam_state"] == "on_stand"
        assert client.get("/").status_code == 200
