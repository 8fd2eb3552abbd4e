"""One live console for the client's tests: the real app under uvicorn on a loopback port."""

from __future__ import annotations

import httpx
import pytest

from tests.server.conftest import InProcessServer


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = InProcessServer(tmp_path_factory.mktemp("client"))
    yield s
    s.close()


@pytest.fixture(scope="module")
def openapi(server) -> dict:
    """The document the console serves."""
    return httpx.get(server.url + "/openapi.json", timeout=30).raise_for_status().json()
