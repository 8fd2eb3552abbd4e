"""What uvicorn does not bound by itself: how long a connection may take to send a
request's headers, and how many connections may be open at once.

uvicorn starts no timer on a new connection until it has answered a first request, so a
connection that never sends a byte (or trickles a header a byte at a time) stays open
forever; and its only cap, ``limit_concurrency``, counts every idle and WebSocket
connection and then answers *every* new request with 503, the e-stop included. Here each
connection has ``header_timeout_s`` to finish each request's headers (then it is closed),
WebSockets are kept honest by pings (``serve.py``), and a number of open connections that
threatens the process's file descriptors (``max_connections``) is met by closing the
oldest *idle* HTTP connection (no request in flight) to make room: a flood of idle
connections can never turn a new request away, an e-stop least of all. Only when every
connection is busy is the new one closed. Nothing here ever answers 503.
"""

from __future__ import annotations

import asyncio

from manway.server.thirdparty import http_protocol_base


def guarded_http(header_timeout_s: float, max_connections: int) -> type:
    """uvicorn's httptools protocol with a headers deadline and a connection cap. uvicorn has
    no public hook for either: the class is uvicorn's private ``HttpToolsProtocol``, checked
    and named in :mod:`manway.server.thirdparty`."""

    class GuardedHttp(http_protocol_base()):
        _deadline: asyncio.TimerHandle | None = None
        _since = 0.0

        def connection_made(self, transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self._since = self.loop.time()
            if len(self.connections) > max_connections and not self._evict_idle():
                transport.close()
                return
            self._arm()

        @property
        def idle(self) -> bool:
            return not self.transport.is_closing() and (self.cycle is None or self.cycle.response_complete)

        def _evict_idle(self) -> bool:
            """Close the oldest idle HTTP connection but this one; False if there is none."""
            idle = [c for c in self.connections if c is not self and isinstance(c, GuardedHttp) and c.idle]
            if not idle:
                return False
            min(idle, key=lambda c: c._since).transport.close()
            return True

        def _arm(self) -> None:
            self._disarm()
            self._deadline = self.loop.call_later(header_timeout_s, self._headers_too_slow)

        def _disarm(self) -> None:
            if self._deadline is not None:
                self._deadline.cancel()
                self._deadline = None

        def _headers_too_slow(self) -> None:
            self._deadline = None
            if self.cycle is None or self.cycle.response_complete:  # no request in flight
                self.transport.close()

        def on_headers_complete(self) -> None:
            self._disarm()
            super().on_headers_complete()

        def on_response_complete(self) -> None:
            super().on_response_complete()
            if not self.transport.is_closing():
                self._arm()  # the next request's headers, on a kept-alive connection

        def handle_websocket_upgrade(self) -> None:
            self._disarm()
            super().handle_websocket_upgrade()

        def connection_lost(self, exc) -> None:
            self._disarm()
            super().connection_lost(exc)

    return GuardedHttp
