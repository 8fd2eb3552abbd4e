"""Long polls wait on the console's events without polling: each waiter is a future that
the next event resolves (pushed from any thread through the loop), so a thousand waiting
polls cost nothing until an event comes (they were woken every 50 ms each to look)."""

from __future__ import annotations

import asyncio


class EventSignal:
    """``f = signal.arm()``, look at the events, then await ``f`` (with a timeout): it is
    resolved by the next event; ``wait_done(f)`` after."""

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

    def wait_done(self, f: asyncio.Future) -> None:
        """Forget an armed future (awaited or not)."""
        self._waiters.discard(f)
        f.cancel()
