"""Long polls wait on the console's events without polling: each waiter is a future that
the next event resolves (pushed from any thread through the loop), so a thousand waiting
polls cost nothing until an event comes (they were woken every 50 ms each to look)."""

from __future__ import annotations

import asyncio


class EventSignal:
    """``f = signal.arm()``, look, then ``await signal.wait(f, timeout_s)``: True when an
    event came, False at the timeout."""

    def __init__(self, loop: asyncio.AbstractEventLoop):
        self.loop = loop
        self._waiters: set[asyncio.Future] = set()

    def notify(self, _event=None) -> None:
        """A console listener (any thread; returns at once)."""
        if self._waiters:
            self.loop.call_soon_threadsafe(self._fire)

    def _fire(self) -> None:
        waiters, self._waiters = self._waiters, set()
        for f in waiters:
            if not f.done():
                f.set_result(True)

    def arm(self) -> asyncio.Future:
        """A future the next event resolves: take it *before* looking at the events, so
        one pushed in between is not missed."""
        f = self.loop.create_future()
        self._waiters.add(f)
        return f

    async def wait(self, f: asyncio.Future, timeout_s: float) -> bool:
        """Whether an event came (``f`` resolved) within ``timeout_s``."""
        try:
            return await asyncio.wait_for(f, timeout_s)
        except TimeoutError:
            return False
        finally:
            self._waiters.discard(f)

    def wait_done(self, f: asyncio.Future) -> None:
        """Forget an armed future that is not awaited."""
        self._waiters.discard(f)
