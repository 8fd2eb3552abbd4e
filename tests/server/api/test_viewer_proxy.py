"""The 3D view on the console's origin: the page and the relayed WebSocket, behind the
console's doors (Origin, Host, the read rule, a client cap), over real sockets."""

import asyncio
from pathlib import Path

import httpx
import pytest
import viser
import websockets

from tests.server.conftest import TOKEN, InProcessServer, free_port

VISER = ["viser-v" + viser.__version__]


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    # open_reads="none": the view needs the token even from loopback, as from anywhere else
    s = InProcessServer(tmp_path_factory.mktemp("proxy"), viewer=True, viser_port=free_port(),
                        viewer_max_clients=2, open_reads="none")
    yield s
    s.close()


async def _first_message(url: str, **kw) -> tuple[int, int | None, str]:
    """(bytes of the first message, close code or None, close reason)."""
    try:
        async with websockets.connect(url, subprotocols=VISER, max_size=None, proxy=None, **kw) as ws:
            return len(await asyncio.wait_for(ws.recv(), 10)), None, ""
    except websockets.ConnectionClosed as e:
        return 0, e.rcvd.code, e.rcvd.reason
    except websockets.InvalidStatus as e:
        return 0, e.response.status_code, ""


def test_the_view_page_and_its_scene_come_from_the_console_origin(srv):
    page = httpx.get(srv.url + "/viser/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert page.headers["x-frame-options"] == "SAMEORIGIN"  # the operator page may embed it, no one else
    viewer = httpx.get(srv.url + "/api/viewer", headers={"Authorization": f"Bearer {TOKEN}"}).json()
    assert viewer == {"enabled": True, "path": "/viser/", "clients": 0}
    ws = srv.url.replace("http", "ws") + "/viser"
    n, code, _ = asyncio.run(_first_message(f"{ws}?token={TOKEN}", origin=srv.url))
    assert n > 1000 and code is None  # viser's scene, relayed from its loopback server


def test_the_view_page_fetches_viser_s_app_unpacked_once_and_cached(srv):
    """viser's packed client is served as its page plus its app script by digest (the page
    keeps the loader's WebAssembly step, then adds the app); a digest it does not name: 404."""
    import re

    page = httpx.get(srv.url + "/viser/").text
    assert "data-p=" not in page and "__viserZstdWasm" in page
    path = re.search(r'<link rel="modulepreload" href="(/viser/app\.[0-9a-f]{16}\.js)">', page).group(1)
    assert f"e.src='{path}'" in page
    app = httpx.get(srv.url + path)
    assert app.status_code == 200 and app.headers["content-type"].startswith("text/javascript")
    assert "immutable" in app.headers["cache-control"]
    packed = (Path(viser.__file__).parent / "client" / "build" / "index.html").read_text()
    assert len(app.content) == int(re.search(r'data-cs="(\d+)"', packed).group(1))  # all of it, unpacked
    assert app.content.decode().count("__viserZstdWasm") >= 1
    other = httpx.get(srv.url + "/viser/app.0123456789abcdef.js")
    assert other.status_code == 404 and path in other.text


def test_a_foreign_origin_or_host_or_no_token_gets_no_scene(srv):
    ws = srv.url.replace("http", "ws") + "/viser"
    assert asyncio.run(_first_message(f"{ws}?token={TOKEN}", origin="http://evil.example"))[:2] == (0, 403)
    assert asyncio.run(_first_message(f"{ws}?token={TOKEN}", additional_headers={"Host": "evil.example"}))[:2] \
        == (0, 403)
    n, code, reason = asyncio.run(_first_message(ws))
    assert (n, code) == (0, 1008) and "needs the token" in reason


def test_viewers_beyond_the_cap_get_1013(srv):
    ws = f"{srv.url.replace('http', 'ws')}/viser?token={TOKEN}"

    async def three():
        async with websockets.connect(ws, subprotocols=VISER, max_size=None, proxy=None) as a, \
                websockets.connect(ws, subprotocols=VISER, max_size=None, proxy=None) as b:
            await a.recv(), await b.recv()
            return await _first_message(ws)

    n, code, reason = asyncio.run(three())
    assert (n, code) == (0, 1013) and "MANWAY_VIEWER_MAX_CLIENTS" in reason
