"""The event stream a script can wait on: state changes, phase results, holds, decisions."""

from __future__ import annotations

import asyncio
import time
from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.responses import JSONResponse

from manway.server.api import schemas as s
from manway.server.api.deps import READ, READ_ERRORS, Svc, errors
from manway.server.api.errors import error_body
from manway.server.api.limits import RETRY_AFTER_S, TooBusy, client_of, has_token

SEQ_MAX = 2**53  # sequence numbers a JavaScript client reads back exactly; anything above is no seq
router = APIRouter(prefix="/api", tags=["events"], dependencies=READ, responses=READ_ERRORS)


After = Annotated[int, Query(ge=0, le=SEQ_MAX, description="answer events with a larger seq (at most 2**53)")]
TimeoutS = Annotated[float, Query(ge=0.0, le=60.0, description="wait this long for one [s]")]


@router.get("/events", response_model=s.Events, responses=errors(429))
async def get_events(svc: Svc, request: Request, after: After = 0, timeout_s: TimeoutS = 0.0) -> s.Events:
    """The console's events after ``after``, in order; waits up to ``timeout_s`` for the
    first one (a long poll: pass the answer's ``last_seq`` as the next ``after``). The last
    1000 events are kept; ``oldest_seq`` above ``after`` + 1 means some were missed.
    Without the token, at most ``MANWAY_LONG_POLLS_PER_CLIENT`` (4) waiting polls per client
    address and ``MANWAY_LONG_POLLS_TOTAL`` (32) in all; more get 429 with Retry-After."""
    out = svc.events_after(after)
    if out.events or timeout_s <= 0:
        return out
    if has_token(request.scope, request.app.state.token):
        return await _wait(svc, request, after, timeout_s)
    try:
        with request.app.state.long_poll_caps.hold(client_of(request.scope)):
            return await _wait(svc, request, after, timeout_s)
    except TooBusy as e:
        return JSONResponse(error_body(429, "rate_limited", e.detail), status_code=429,
                            headers={"Retry-After": str(RETRY_AFTER_S)})


async def _wait(svc, request: Request, after: int, timeout_s: float) -> s.Events:
    """Wait for an event after ``after`` (woken by the console, never polling); a client
    that goes away ends its wait at once (its cap's slot is free again)."""
    signal = request.app.state.event_signal
    gone = asyncio.ensure_future(_disconnected(request))
    t_end = time.monotonic() + timeout_s
    try:
        while True:
            woken = signal.arm()
            out = svc.events_after(after)
            left = t_end - time.monotonic()
            if out.events or left <= 0 or gone.done():
                signal.wait_done(woken)
                return out
            await asyncio.wait({woken, gone}, timeout=left, return_when=asyncio.FIRST_COMPLETED)
            signal.wait_done(woken)
    finally:
        gone.cancel()


async def _disconnected(request: Request) -> None:
    while (await request.receive())["type"] != "http.disconnect":
        pass
