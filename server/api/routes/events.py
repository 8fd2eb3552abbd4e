"""The event stream a script can wait on: state changes, phase results, holds, decisions."""

from __future__ import annotations

import asyncio
import time
from typing import Annotated

from fastapi import APIRouter, Query

from manway.server.api import schemas as s
from manway.server.api.deps import READ, READ_ERRORS, Svc

SEQ_MAX = 2**53  # sequence numbers a JavaScript client reads back exactly; anything above is no seq
router = APIRouter(prefix="/api", tags=["events"], dependencies=READ, responses=READ_ERRORS)


@router.get("/events", response_model=s.Events)
async def get_events(svc: Svc, after: Annotated[int, Query(ge=0, le=SEQ_MAX, description="answer events with a larger "
                                                                                   "seq (at most 2**53)")] = 0,
                     timeout_s: Annotated[float, Query(ge=0.0, le=60.0, description="wait this long for one [s]")]
                     = 0.0) -> s.Events:
    """The console's events after ``after``, in order; waits up to ``timeout_s`` for the
    first one (a long poll: pass the answer's ``last_seq`` as the next ``after``). The last
    1000 events are kept; ``oldest_seq`` above ``after`` + 1 means some were missed."""
    t_end = time.monotonic() + timeout_s
    while True:
        out = svc.events_after(after)
        if out.events or time.monotonic() >= t_end:
            return out
        await asyncio.sleep(0.05)
