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
import dataclasses
import functools
import hashlib
import re
from pathlib import Path

from fastapi import WebSocket, WebSocketDisconnect
from fastapi.responses import HTMLResponse, Response
from starlette.staticfiles import StaticFiles

from manway.server.api.security import origin_ok, reads_open, token_ok, ws_token

PATH = "/viser"
PAGE = PATH + "/"


VIEW_SCRIPT = '<script src="/static/view_frame.js"></script>'
# viser ships its client as one page whose script carries the app packed (base-88 text of
# zstd): each load unpacked 2.5 MB of JavaScript on the page's thread and ran it as an
# inline script, compiled there on every load and never cached. The console unpacks it once
# and serves the app as a script of its own (fetched and compiled while the page parses, off
# the page's thread, and cached by its digest); the page keeps viser's loader for its zstd
# decoder's WebAssembly, which the app expects published before it starts.
_BASE88 = "!#$%()*+,-./0123456789:;=?@ABCDEFGHIJKLMNOPQRSTUVWXYZ[\\]^_abcdefghijklmnopqrstuvwxyz{|}~"
_PACKED = re.compile(r'<script data-p="([^"]*)" data-ss="(\d+)" data-cs="(\d+)">(.*?)</script>', re.S)
_UNPACK = "const a=de(d.p);"


@dataclasses.dataclass(frozen=True)
class ClientBundle:
    page: str  # viser's page, the console's view script first, the app as APP_PATH
    app: bytes  # viser's app (an ES module)
    app_path: str  # where the page fetches it: /viser/app.<digest>.js


def _base88(text: str) -> bytes:
    """viser's loader's ``de``: groups of five characters to four bytes (big-endian), a last
    group of r characters to r - 1 bytes."""
    import numpy as np

    table = np.zeros(128, np.uint64)
    table[np.frombuffer(_BASE88.encode(), np.uint8)] = np.arange(88, dtype=np.uint64)
    digits = table[np.frombuffer(text.encode("ascii"), np.uint8)]
    n = len(digits) // 5 * 5
    weights = np.uint64(88) ** np.arange(4, -1, -1, dtype=np.uint64)
    whole = (digits[:n].reshape(-1, 5) * weights).sum(1).astype(">u4").tobytes()
    v = 0
    for d in digits[n:].tolist():
        v = v * 88 + d
    return whole + (v.to_bytes(len(digits) - n - 1, "big") if len(digits) - n > 1 else b"")


@functools.lru_cache(maxsize=1)
def client_bundle() -> ClientBundle:
    """viser's client page unpacked (see above). A viser whose page is not packed this way
    is served as it is (its page, the view script first)."""
    import html as html_

    import viser
    import zstandard

    page = (Path(viser.__file__).resolve().parent / "client" / "build" / "index.html").read_text()
    page = page.replace("<head>", "<head>\n    " + VIEW_SCRIPT, 1)
    m = _PACKED.search(page)
    if m is None or _UNPACK not in m.group(4):
        return ClientBundle(page, b"", "")
    packed, ss, cs, loader = html_.unescape(m.group(1)), int(m.group(2)), int(m.group(3)), m.group(4)
    raw = zstandard.ZstdDecompressor().decompress(_base88(packed), max_output_size=ss + cs)
    css, app = raw[:ss].decode(), raw[ss:ss + cs]
    app_path = f"{PAGE}app.{hashlib.sha256(app).hexdigest()[:16]}.js"
    # the loader up to its unpacking (the WebAssembly published), then the app by its URL
    start = loader[:loader.index(_UNPACK)]
    loader = (start + "const e=document.createElement(\"script\");e.type=\"module\";"
              f"e.src={app_path!r};document.head.appendChild(e);}})();")
    tags = (f'<style>{css}</style>\n    <link rel="modulepreload" href="{app_path}">\n    '
            f"<script>{loader}</script>")
    return ClientBundle(page[:m.start()] + tags + page[m.end():], app, app_path)


def client_page() -> str:
    """viser's client page with the console's view script first in its head
    (``static/view_frame.js``: on a software renderer the view renders at half resolution
    and at a rate that leaves the shared main thread free for the operator page's stop key)."""
    return client_bundle().page


async def client_index() -> HTMLResponse:
    return HTMLResponse(client_page(), headers={"Cache-Control": "no-store"})


async def client_app(digest: str) -> Response:
    """viser's app script, by the digest in its name (cached for good: a new viser, a new name)."""
    bundle = client_bundle()
    if not bundle.app_path or bundle.app_path != f"{PAGE}app.{digest}.js":
        return Response(f"no such script: {PAGE}app.{digest}.js (the page names {bundle.app_path or 'none'})\n",
                        status_code=404, media_type="text/plain")
    return Response(bundle.app, media_type="text/javascript",
                    headers={"Cache-Control": "public, max-age=31536000, immutable"})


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
