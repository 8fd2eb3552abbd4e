"""The telemetry broadcaster and the WebSocket endpoints.

One producer builds a frame at ``telemetry_hz`` and encodes it once; every client has its
own queue of length one and its own sender task, so a slow or stalled client only ever
holds the latest frame and never delays the others. ``/ws/command`` takes commands as
messages ``{"id", "type", ...}`` and answers each with an acknowledgement
``{"id", "ok", "result" | "error"}``; it needs the token (header, ``?token=`` or a first
``{"type": "auth", "token"}`` message) and closes with 1008 otherwise. Motion commanded over
a socket is watched: when the socket closes, or sends nothing (a ``heartbeat`` will do) for
``heartbeat_timeout_s``, the motion halts (a running phase goes to FAULT).
"""

from __future__ import annotations

import asyncio
import json
import time

from fastapi import WebSocket, WebSocketDisconnect
from pydantic import BaseModel
from starlette.concurrency import run_in_threadpool

from server.api.errors import status_for
from server.api.security import origin_ok, reads_open, token_ok, ws_token
from twin.errors import InvalidInputError, ManwayError, check_finite


class Client:
    def __init__(self, ws: WebSocket):
        self.ws = ws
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
    if not origin_ok(settings, ws.headers.get("origin")):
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
    if not reads_open(settings, host) and not token_ok(app.state.token, ws_token(ws)):
        await ws.close(code=1008, reason="telemetry from outside loopback needs the token")
        return
    client = Client(ws)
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


COMMANDS = ("estop", "reset", "state", "heartbeat", "gripper", "move_joints", "move_base", "task_step", "task_run",
            "task_abort")
MOTION = ("move_joints", "move_base", "task_step", "task_run")  # watched by the link's heartbeat


async def command_ws(ws: WebSocket) -> None:
    app = ws.app
    settings, svc = app.state.settings, app.state.console
    if not await _check_origin(ws, settings):
        return
    await ws.accept()
    authed = token_ok(app.state.token, ws_token(ws))
    link = {"last": time.monotonic(), "motion": False}  # a dropped link halts the motion it commanded
    timeout = settings.heartbeat_timeout_s

    async def watchdog() -> None:
        while True:
            await asyncio.sleep(min(0.02, timeout / 5))
            if link["motion"] and time.monotonic() - link["last"] > timeout:
                link["motion"] = False
                await run_in_threadpool(svc.link_lost, f"no message for {timeout:.2f} s")

    dog = asyncio.create_task(watchdog())
    try:
        while True:
            msg = await ws.receive_json()
            t_received = time.perf_counter()
            link["last"] = time.monotonic()
            if not isinstance(msg, dict):
                err = {"status": 422, "detail": "a message must be an object"}
                await ws.send_json({"id": None, "ok": False, "error": err})
                continue
            mid, kind = msg.get("id"), msg.get("type")
            if not authed:
                if kind == "auth" and token_ok(app.state.token, str(msg.get("token", ""))):
                    authed = True
                    await ws.send_json({"id": mid, "ok": True, "result": {"auth": True}})
                    continue
                await ws.close(code=1008, reason="a valid token is required")
                return
            try:
                if kind == "estop":
                    result = svc.estop(t_received)  # on the event loop, like the REST route
                elif kind == "heartbeat":
                    result = {"motion_watched": link["motion"]}
                else:
                    result = await run_in_threadpool(_dispatch, svc, app.state.idempotency, kind, msg)
                    if kind in MOTION:
                        link["motion"] = True
                if isinstance(result, BaseModel):
                    result = result.model_dump(mode="json")
                await ws.send_json({"id": mid, "ok": True, "result": result})
            except ManwayError as e:
                status = getattr(e, "status", None) or status_for(e)
                await ws.send_json({"id": mid, "ok": False, "error": {"status": status, "detail": str(e)}})
    except (WebSocketDisconnect, RuntimeError):
        pass
    except (ValueError, KeyError):
        await ws.close(code=1003, reason="messages must be JSON objects")
    finally:
        dog.cancel()
        if link["motion"]:
            await run_in_threadpool(svc.link_lost, "the command socket closed")


def _dispatch(svc, idempotency, kind, msg: dict):
    key = msg.get("idempotency_key")

    def idem(scope, payload, fn):
        if key is None:
            raise InvalidInputError(f"{kind} needs an idempotency_key")
        status, body, _ = idempotency.execute(str(key), scope, payload, fn)
        if status != 200:
            raise _Replayed(status, body["detail"])
        return body

    if kind == "reset":
        return svc.reset()
    if kind == "state":
        return svc.state()
    if kind == "task_abort":
        return svc.task_abort()
    if kind == "gripper":
        on = msg.get("on")
        if not isinstance(on, bool):
            raise InvalidInputError(f"gripper needs 'on': true or false, got {on!r}")
        return idem("gripper", {"on": on}, lambda: svc.gripper(on))
    if kind == "move_joints":
        q = check_finite("q", msg.get("q"), (6,)).tolist()
        speed = float(check_finite("speed", msg.get("speed", 0.5)))
        return idem("arm/move", {"q": q, "speed": speed}, lambda: svc.move_joints(q, speed))
    if kind == "move_base":
        args = [float(x) for x in check_finite("base move", [msg.get(k) for k in ("v", "omega", "duration_s")], (3,))]
        return idem("base/move", dict(zip(("v", "omega", "duration_s"), args, strict=True)),
                    lambda: svc.move_base(*args))
    if kind == "task_step":
        return idem("task/step", {"wait": False}, lambda: svc.task_step(False))
    if kind == "task_run":
        return idem("task/run", {"wait": False}, lambda: svc.task_run(False))
    raise InvalidInputError(f"unknown message type {kind!r}; valid: {list(COMMANDS)}")


class _Replayed(ManwayError):
    def __init__(self, status: int, detail: str):
        super().__init__(detail)
        self.status = status
