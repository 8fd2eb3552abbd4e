"""``/ws/command``: commands as messages, each answered once, the socket never dropped.

A message is ``{"id", "type", ...}`` (:mod:`server.api.ws_schemas`: the REST request
models in one union keyed on ``type``) and is answered ``{"id", "ok": true, "result"}`` or
``{"id", "ok": false, "error"}`` with the REST error body (``ErrorOut``: ``status``,
``error``, ``detail``, ``errors``; :mod:`server.api.errors`): malformed JSON, a wrong shape, an unknown type, too deep a
nesting, an overflowing number, a NaN id each get one error answer, and the socket stays
open. The socket needs the token (header, ``?token=`` or a first ``{"type": "auth",
"token"}`` message within ``header_timeout_s``; else close 1008).

- E-stop first: an authenticated message whose ``type`` is ``"estop"`` stops the robot
  before anything else is looked at (other fields are not held against it), the stop is
  logged off the event loop, and it is never rate-limited.
- Every other message counts against ``ws_max_msgs_per_s`` per socket (a burst of as
  many): beyond it the answer is 429 and nothing runs.
- Motion commanded over a socket is watched: when the socket closes, or sends nothing (a
  ``heartbeat`` will do) for ``heartbeat_timeout_s``, the motion halts (a running phase
  goes to FAULT).
"""

from __future__ import annotations

import asyncio
import json
import logging
import time

import pydantic
import pydantic_core
from fastapi import WebSocket, WebSocketDisconnect
from pydantic import BaseModel
from starlette.concurrency import run_in_threadpool

from manway.server import actor
from manway.server.api import ws_schemas as w
from manway.server.api.errors import body_for, error_body, validation_body, with_context
from manway.server.api.security import origin_ok, token_ok, ws_token
from manway.twin.errors import ManwayError

log = logging.getLogger("manway.ws")


class Bucket:
    """A token bucket: ``rate`` messages per second, bursts of ``rate``."""

    def __init__(self, rate: float):
        self.rate, self.tokens, self.t = rate, rate, time.monotonic()

    def take(self) -> bool:
        now = time.monotonic()
        self.tokens = min(self.rate, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


def _reply_error(mid, body: dict) -> str:
    return json.dumps({"id": mid, "ok": False, "error": body})


def _not_json(msg: str, kind: str) -> str:
    return _reply_error(None, validation_body([{"loc": [], "msg": msg, "type": kind}]))


def parse(raw: str | bytes) -> tuple[object, dict | None, str | None]:
    """(the id to answer with, the message as a dict or None, an error answer or None).
    Never raises: whatever came in gets either a dict to validate or an error answer."""
    try:
        data = pydantic_core.from_json(raw, allow_inf_nan=False)
    except ValueError as e:
        return None, None, _not_json(f"not JSON ({e})", "json_invalid")
    if not isinstance(data, dict):
        return None, None, _not_json(f"a message must be an object, got {type(data).__name__}", "model_type")
    try:
        mid = w.ID.validate_python(data.get("id"))
    except pydantic.ValidationError:
        mid = None  # the id itself is invalid: answered under null, the error names it below
    return mid, data, None


def validate(mid, data: dict):
    """The message model, or the 422 answer (locations relative to the message)."""
    try:
        return w.MESSAGE.validate_python(data), None
    except pydantic.ValidationError as e:
        errors = [{**x, "loc": x["loc"][1:] if x["loc"] and x["loc"][0] == data.get("type") else x["loc"]}
                  for x in e.errors()]
        return None, _reply_error(mid, validation_body(errors))


async def command_ws(ws: WebSocket) -> None:
    app = ws.app
    settings, svc = app.state.settings, app.state.console
    if not origin_ok(settings, ws.headers.get("origin"), ws.headers.get("host")):
        await ws.close(code=1008)  # before accept: the handshake is refused (HTTP 403)
        return
    await ws.accept()
    authed = token_ok(app.state.token, ws_token(ws))
    link = {"last": time.monotonic(), "motion": False}  # a dropped link halts the motion it commanded
    timeout = settings.heartbeat_timeout_s
    bucket = Bucket(settings.ws_max_msgs_per_s)
    try:  # who commands over this socket (headers, or ?station= and ?client= for a page)
        who = actor.parse(ws.headers.get("x-manway-station") or ws.query_params.get("station"),
                          ws.headers.get("x-manway-client") or ws.query_params.get("client"),
                          ws.client.host if ws.client else None)
    except ManwayError as e:
        await ws.close(code=1008, reason=str(e)[:120])
        return
    actor.use(who)  # this socket's task: its log rows name the station

    async def watchdog() -> None:
        while True:
            await asyncio.sleep(min(0.02, timeout / 5))
            if link["motion"] and time.monotonic() - link["last"] > timeout:
                link["motion"] = False
                await run_in_threadpool(svc.link_lost, f"no message for {timeout:.2f} s")

    dog = asyncio.create_task(watchdog())
    try:
        while True:
            if authed:
                frame = await ws.receive()
            else:  # a socket without the token may not sit idle: it must authenticate first
                try:
                    frame = await asyncio.wait_for(ws.receive(), settings.header_timeout_s)
                except TimeoutError:
                    await ws.close(code=1008, reason=f"no auth message within {settings.header_timeout_s:g} s")
                    return
            if frame["type"] == "websocket.disconnect":
                break
            t_received = time.perf_counter()
            link["last"] = time.monotonic()
            mid, data, error = parse(frame.get("text") if frame.get("text") is not None else frame.get("bytes", b""))
            if authed and data is not None and data.get("type") == "estop":
                result = await svc.estop_async(t_received)  # the stop before anything else
                await ws.send_text(json.dumps({"id": mid, "ok": True, "result": _plain(result)}))
                continue
            if not authed:
                if data is not None and data.get("type") == "auth" and isinstance(data.get("token"), str) \
                        and token_ok(app.state.token, data["token"]):
                    authed = True
                    await ws.send_text(json.dumps({"id": mid, "ok": True, "result": {"auth": True}}))
                    continue
                await ws.close(code=1008, reason="a valid token is required")
                return
            if not bucket.take():
                await ws.send_text(_reply_error(mid, error_body(429, "rate_limited", (
                    f"more than {settings.ws_max_msgs_per_s:g} messages per second on this socket "
                    "(MANWAY_WS_MAX_MSGS_PER_S); nothing was done, slow down"))))
                continue
            if error is None:
                msg, error = validate(mid, data)
            if error is not None:
                await ws.send_text(error)
                continue
            await ws.send_text(await _answer(svc, app.state.idempotency, link, msg))
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        dog.cancel()
        if link["motion"]:
            await run_in_threadpool(svc.link_lost, "the command socket closed")


async def _answer(svc, idempotency, link: dict, msg) -> str:
    try:
        if msg.type == "heartbeat":
            result = {"motion_watched": link["motion"]}
        elif msg.type == "auth":
            result = {"auth": True}
        else:
            if msg.type != "state":
                svc.seat.check(actor.current(), f"{msg.type} (command socket)")
            result = await run_in_threadpool(_dispatch, svc, idempotency, msg)
            if msg.type in w.MOTION:
                link["motion"] = True
        return json.dumps({"id": msg.id, "ok": True, "result": _plain(result)})
    except _Stored as e:
        return _reply_error(msg.id, with_context(e.body, svc) if e.body.get("status") == 409 else e.body)
    except ManwayError as e:
        status, body = body_for(e)
        return _reply_error(msg.id, with_context(body, svc) if status == 409 else body)
    except Exception as e:  # noqa: BLE001 - a bug answers 500; the socket stays open
        log.exception("command %s failed", msg.type)
        return _reply_error(msg.id, error_body(500, "internal", f"internal error in {msg.type}: {type(e).__name__}"))


def _plain(result):
    return result.model_dump(mode="json") if isinstance(result, BaseModel) else result


def _dispatch(svc, idempotency, msg):
    def idem(scope: str, payload: dict, fn):
        if msg.idempotency_key is None:  # optional for this command, as on REST
            return fn()
        status, body, _ = idempotency.execute(msg.idempotency_key, scope, payload, fn)
        if status != 200:
            raise _Stored(body)
        return body

    match msg.type:
        case "reset":
            return svc.reset()
        case "state":
            return svc.state()
        case "task_abort":
            return svc.task_abort()
        case "gripper":
            return idem("gripper", {"on": msg.on, "emergency_release": msg.emergency_release},
                        lambda: svc.gripper(msg.on, msg.emergency_release))
        case "move_joints":
            return idem("arm/move", {"q": msg.q, "speed": msg.speed}, lambda: svc.move_joints(msg.q, msg.speed))
        case "move_base":
            args = {"v": msg.v, "omega": msg.omega, "duration_s": msg.duration_s}
            return idem("base/move", args, lambda: svc.move_base(**args))
        case "task_step":
            return idem("task/step", {"wait": False}, lambda: svc.task_step(False))
        case "task_run":
            return idem("task/run", {"wait": False}, lambda: svc.task_run(False))
    raise AssertionError(f"no dispatch for {msg.type}")  # the union and this table are out of step


class _Stored(Exception):
    """The stored error answer of an idempotent command (run now or earlier)."""

    def __init__(self, body: dict):
        super().__init__(body.get("detail"))
        self.body = body
