"""The telemetry broadcaster and ``/ws/telemetry`` (the commands: :mod:`server.api.command_ws`).

One producer builds a frame at ``telemetry_hz`` and encodes it once; every client has its
own queue of length one and its own sender task, so a slow or stalled client only ever
holds the latest frame and never delays the others; one that stops reading altogether is
closed by the server's keep-alive pings (``serve.py``). At most ``telemetry_max_clients``
clients without the token at once (``telemetry_max_per_client`` of them from one address),
and as many again with it, so strangers on loopback cannot crowd the operator out; the one
beyond a cap is closed with 1013 (try again later).
"""

from __future__ import annotations

import asyncio
import json
import time

from fastapi import WebSocket, WebSocketDisconnect

from manway.server.api.security import origin_ok, reads_open, token_ok, ws_token


class Client:
    def __init__(self, ws: WebSocket, authed: bool, host: str | None = None):
        self.ws, self.authed, self.host = ws, authed, host
        self.queue: asyncio.Queue[str] = asyncio.Queue(maxsize=1)
        self.sent = 0
        self.dropped = 0

    def offer(self, frame: str) -> None:
        if self.queue.full():
            self.queue.get_nowait()
            self.dropped += 1
        self.queue.put_nowait(frame)


class Broadcaster:
    def __init__(self, console, hz: float):
        self.console, self.period = console, 1.0 / hz
        self.clients: set[Client] = set()
        self.frames = 0
        self._task: asyncio.Task | None = None

    def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run())

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass

    async def _run(self) -> None:
        next_t = time.perf_counter()
        while True:
            if self.clients:
                frame = self.console.telemetry_frame()
                frame["seq"] = self.frames
                data = json.dumps(frame)
                self.frames += 1
                for c in list(self.clients):
                    c.offer(data)
            next_t += self.period
            delay = next_t - time.perf_counter()
            if delay < -self.period:
                next_t = time.perf_counter()
            await asyncio.sleep(max(0.0, delay))


async def _check_origin(ws: WebSocket, settings) -> bool:
    if not origin_ok(settings, ws.headers.get("origin"), ws.headers.get("host")):
        await ws.close(code=1008)  # before accept: the handshake is refused (HTTP 403)
        return False
    return True


async def telemetry_ws(ws: WebSocket) -> None:
    app = ws.app
    settings, bc = app.state.settings, app.state.broadcaster
    if not await _check_origin(ws, settings):
        return
    await ws.accept()
    host = ws.client.host if ws.client else None
    authed = token_ok(app.state.token, ws_token(ws))
    if not reads_open(settings, host) and not authed:
        await ws.close(code=1008, reason="telemetry from outside loopback needs the token")
        return
    cap = settings.telemetry_max_clients
    if sum(c.authed == authed for c in bc.clients) >= cap:
        await ws.close(code=1013, reason=f"telemetry has its {cap} clients {'with' if authed else 'without'} the "
                                         "token (MANWAY_TELEMETRY_MAX_CLIENTS); try again later")
        return
    per = settings.telemetry_max_per_client
    if not authed and sum(not c.authed and c.host == host for c in bc.clients) >= per:
        await ws.close(code=1013, reason=f"telemetry has {per} clients from {host} without the token "
                                         "(MANWAY_TELEMETRY_MAX_PER_CLIENT); try again later")
        return
    client = Client(ws, authed, host)
    bc.clients.add(client)

    async def drain() -> None:  # notice a disconnect; telemetry clients send nothing we need
        while True:
            msg = await ws.receive()
            if msg["type"] == "websocket.disconnect":
                raise WebSocketDisconnect(msg.get("code", 1000))

    reader = asyncio.create_task(drain())
    try:
        while True:
            get = asyncio.create_task(client.queue.get())
            done, _ = await asyncio.wait({get, reader}, return_when=asyncio.FIRST_COMPLETED)
            if reader in done:
                get.cancel()
                break
            await ws.send_text(get.result())
            client.sent += 1
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        bc.clients.discard(client)
        reader.cancel()
