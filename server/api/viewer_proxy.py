"""The 3D view on the console's own origin: ``/viser/`` (the viser client's page) and the
``/viser`` WebSocket, relayed to the viser server on loopback (:mod:`server.view.viewer`).

The doors are the console's: the Host check (middleware), the WebSocket Origin check, and
reads' access rule (loopback clients by the settings, else the token as ``?token=`` or a
bearer header), at most ``viewer_max_clients`` at once (more: close 1013). Being
same-origin, the operator page can embed the view and still see the keys pressed inside
it (the stop key). The viser client connects to its page's own URL, so the page needs no
other address; a page that must send the token gives the client
``/viser/?websocket=ws://HOST/viser?token=T``.
"""

from __future__ import annotations

import asyncio
import functools
from pathlib import Path

from fastapi import WebSocket, WebSocketDisconnect
from fastapi.responses import HTMLResponse
from starlette.staticfiles import StaticFiles

from manway.server.api.security import origin_ok, reads_open, token_ok, ws_token

PATH = "/viser"
PAGE = PATH + "/"


VIEW_SCRIPT = '<script src="/static/view_frame.js"></script>'


@functools.lru_cache(maxsize=1)
def client_page() -> str:
    """viser's client page with the console's view script first in its head
    (``static/view_frame.js``: on a software renderer the view renders at half resolution
    and at a rate that leaves the shared main thread free for the operator page's stop key)."""
    import viser

    html = (Path(viser.__file__).resolve().parent / "client" / "build" / "index.html").read_text()
    return html.replace("<head>", "<head>\n    " + VIEW_SCRIPT, 1)


async def client_index() -> HTMLResponse:
    return HTMLResponse(client_page(), headers={"Cache-Control": "no-store"})


def client_files() -> StaticFiles:
    """viser's built client (one self-contained ``index.html``), served as it is."""
    import viser

    return StaticFiles(directory=Path(viser.__file__).resolve().parent / "client" / "build", html=True)


async def viser_ws(ws: WebSocket) -> None:
    """Relay one browser's viser WebSocket to the loopback viser server, both ways."""
    app = ws.app
    settings, viewer = app.state.settings, app.state.viewer
    if viewer is None or not origin_ok(settings, ws.headers.get("origin"), ws.headers.get("host")):
        await ws.close(code=1008)  # before accept: the handshake is refused (HTTP 403)
        return
    offered = [p for p in ws.scope.get("subprotocols", []) if p.startswith("viser-v")]
    await ws.accept(subprotocol=offered[0] if offered else None)
    host = ws.client.host if ws.client else None
    if not reads_open(settings, host) and not token_ok(app.state.token, ws_token(ws)):
        await ws.close(code=1008, reason="the 3D view from outside loopback needs the token")
        return
    relays = app.state.viewer_relays
    if len(relays) >= settings.viewer_max_clients:
        await ws.close(code=1013, reason=f"the 3D view has its {settings.viewer_max_clients} clients "
                                         "(MANWAY_VIEWER_MAX_CLIENTS); try again later")
        return
    import websockets

    try:
        upstream = await websockets.connect(viewer.upstream_url, subprotocols=offered or None, proxy=None,
                                            additional_headers={viewer.key_header: viewer.key},
                                            compression=None, max_size=None, open_timeout=5)
    except (OSError, websockets.WebSocketException, TimeoutError):
        await ws.close(code=1011, reason="the 3D view's server is not answering")
        return
    relays.add(ws)

    async def down() -> None:  # viser -> browser
        async for msg in upstream:
            await (ws.send_bytes(msg) if isinstance(msg, bytes) else ws.send_text(msg))

    async def up() -> None:  # browser -> viser
        while True:
            msg = await ws.receive()
            if msg["type"] == "websocket.disconnect":
                return
            data = msg.get("bytes")
            await upstream.send(data if data is not None else msg.get("text", ""))

    tasks = [asyncio.create_task(down()), asyncio.create_task(up())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        relays.discard(ws)
        await upstream.close()
        try:
            await ws.close(code=1000)
        except (RuntimeError, WebSocketDisconnect):
            pass
