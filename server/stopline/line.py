"""The stop-line process: ``POST /estop`` on a port of its own, answered by a process that
shares nothing with the console but a page of shared memory (:mod:`.latch`).

``python -m manway.server.stopline.line`` reads one JSON line of configuration on stdin
(``host``, ``port``, ``latch``: the latch file, ``token_sha256``, ``hosts``: names it may
be called by, ``origins``: page origins allowed), binds, writes ``ready`` on stdout, then
serves until its stdin closes (its parent died or let it go). After each stop it writes
one byte on stdout: the console's wake-up (the twin's stepping thread reads the latch
before every physics step anyway).

- ``POST /estop``: latches a stop *before* it answers; no token needed (any station may
  stop), but one given (``Authorization: Bearer``, or a ``text/plain`` body
  ``token=<token>&station=<name>``, which a page can send without a CORS preflight) is
  checked and recorded with the peer's address and the station's name. 200
  ``{"latched": true, "seq", ...}``. A page from another origin (an ``Origin`` not allowed) gets 403 and stops nothing.
- ``GET /health``: the line's own state and the last stop's figures.

Each connection: its headers within 2 s, at most 8 KiB, one request, then closed; at most
256 open (the oldest closed for a new one). Standard library only: no torch, MuJoCo or web
framework, so it starts in milliseconds and no flood on the console's port reaches it.
"""

from __future__ import annotations

import asyncio
import hashlib
import hmac
import ipaddress
import json
import os
import sys
import threading
import time

from manway.server.stopline.latch import Latch

HEADER_TIMEOUT_S, BODY_TIMEOUT_S = 2.0, 0.5
MAX_HEADER_BYTES, MAX_BODY_BYTES, MAX_CONNECTIONS = 8192, 1024, 256
REASONS = {200: "OK", 204: "No Content", 400: "Bad Request", 403: "Forbidden", 404: "Not Found",
           405: "Method Not Allowed", 408: "Request Timeout", 413: "Payload Too Large"}


def raise_priority() -> str:
    """Ask for a higher scheduling priority (nice -10); what it got, in words."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, -10)
        return "nice -10"
    except (PermissionError, OSError, AttributeError):
        return f"nice {os.getpriority(os.PRIO_PROCESS, 0)} (a higher priority needs CAP_SYS_NICE)"


def _die_with_parent() -> None:
    """Exit when the parent goes: its end of stdin closes (and, on Linux, PDEATHSIG)."""
    try:
        import ctypes
        import signal

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass

    def watch() -> None:
        while sys.stdin.buffer.read(4096):
            pass
        os._exit(0)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _form(text: str) -> dict[str, str]:
    """``token=<t>&station=<name>`` (either may be missing; a bare ``token=<t>`` as before).
    The station is kept to 24 printable characters (the latch's record has 63 bytes)."""
    from urllib.parse import parse_qsl

    out = dict(parse_qsl(text, keep_blank_values=True)) if "&" in text or "station=" in text else {}
    if not out and text.startswith("token="):
        out = {"token": text[6:].strip()}
    st = "".join(ch for ch in out.get("station", "") if ch.isprintable())[:24]
    return {"token": out.get("token", "").strip() or None, "station": st} if out else {}


class Line:
    def __init__(self, cfg: dict):
        self.latch = Latch(cfg["latch"])
        self.token_sha = bytes.fromhex(cfg["token_sha256"]) if cfg.get("token_sha256") else None
        self.hosts = {h.lower() for h in cfg["hosts"]} if cfg.get("hosts") is not None else None
        self.origins = set(cfg.get("origins") or [])
        self.console_port = int(cfg.get("console_port") or 0)
        self.priority = "nice 0"
        self.started = time.time()
        self.open: dict[asyncio.StreamWriter, float] = {}
        self.served = 0

    # --- checks ---------------------------------------------------------------------------
    def _token_ok(self, token: str | None) -> bool:
        if token is None or self.token_sha is None:
            return False
        return hmac.compare_digest(hashlib.sha256(token.encode()).digest(), self.token_sha)

    def _host_ok(self, host: str | None) -> bool:
        if host is None:
            return False
        name = host.rsplit(":", 1)[0] if not host.endswith("]") else host
        name = name.strip("[]").lower()
        try:
            ipaddress.ip_address(name)
            return True
        except ValueError:
            return self.hosts is None or name in self.hosts

    def _origin_ok(self, origin: str | None, host: str | None) -> bool:
        """No Origin (not a browser), an allowed one, or a page from the name this request
        was sent to (the console's page: same host name, whatever port it was published on;
        the Host itself is checked against the console's names, so a rebound name fails)."""
        if origin is None or origin in self.origins:
            return True
        if host is None:
            return False
        name = (host.rsplit(":", 1)[0] if not host.endswith("]") else host).lower()
        try:
            scheme, rest = origin.split("://", 1)
        except ValueError:
            return False
        o_name = (rest.rsplit(":", 1)[0] if not rest.endswith("]") else rest).lower()
        return scheme in ("http", "https") and o_name == name

    # --- HTTP -----------------------------------------------------------------------------
    async def handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.open[writer] = time.perf_counter()
        if len(self.open) > MAX_CONNECTIONS:
            oldest = min((w for w in self.open if w is not writer), key=self.open.get)
            oldest.close()
            self.open.pop(oldest, None)
        try:
            await self._serve(reader, writer)
        except (OSError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, ValueError):
            pass
        finally:
            self.open.pop(writer, None)
            writer.close()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), HEADER_TIMEOUT_S)
        except TimeoutError:
            return
        except asyncio.LimitOverrunError:
            return self._reply(writer, 413, {"error": "headers over 8 KiB"}, None)
        t_received = time.perf_counter()
        lines = head.decode("latin-1").split("\r\n")
        parts = lines[0].split(" ")
        if len(parts) != 3:
            return self._reply(writer, 400, {"error": "not an HTTP request line"}, None)
        method, target, _ = parts
        headers: dict[str, str] = {}
        for ln in lines[1:]:
            if ":" in ln:
                k, v = ln.split(":", 1)
                k = k.strip().lower()
                if k in headers and k == "host":
                    return self._reply(writer, 400, {"error": "more than one Host header"}, None)
                headers[k] = v.strip()
        host, origin = headers.get("host"), headers.get("origin")
        cors = origin if origin is not None and self._origin_ok(origin, host) else None
        if not self._host_ok(host):
            return self._reply(writer, 400, {"error": f"unknown Host {host!r}"}, None)
        path = target.split("?", 1)[0]
        if method == "OPTIONS":
            return self._reply(writer, 204, None, cors, preflight=True)
        if path == "/estop":
            if method != "POST":
                return self._reply(writer, 405, {"error": "POST /estop"}, cors)
            if origin is not None and cors is None:
                return self._reply(writer, 403, {"error": f"a page from {origin} may not stop this robot"}, None)
            token = None
            auth = headers.get("authorization", "")
            if auth.lower().startswith("bearer "):
                token = auth[7:].strip()
            try:
                length = int(headers.get("content-length") or 0)
            except ValueError:
                length = 0
            station = ""
            if 0 < length <= MAX_BODY_BYTES:
                try:
                    body = await asyncio.wait_for(reader.readexactly(length), BODY_TIMEOUT_S)
                    form = _form(body.decode("utf-8", "replace").strip())
                    token = token if token is not None else form.get("token")
                    station = form.get("station", "")
                except (TimeoutError, asyncio.IncompleteReadError):
                    pass  # the stop does not wait for a body
            peer = writer.get_extra_info("peername") or ("?", 0)
            source = f"{peer[0]}:{peer[1]}" + (f" station={station}" if station else "")
            stop = self.latch.latch(t_received, self._token_ok(token), source)
            self._wake()
            return self._reply(writer, 200, {"latched": True, "seq": stop.seq, "token_ok": stop.token_ok,
                                             "source": stop.source,
                                             "receive_to_latch_ms": stop.receive_to_latch_ms,
                                             "released_by": "POST /api/reset with the token"}, cors)
        if path == "/health" and method == "GET":
            return self._reply(writer, 200, self.health(), cors)
        return self._reply(writer, 404, {"error": "the stop line serves POST /estop and GET /health"}, cors)

    def health(self) -> dict:
        last = self.latch.last()
        applied, t_applied = self.latch.applied_record()
        out = {"ok": True, "pid": os.getpid(), "priority": self.priority, "started": self.started,
               "seq": self.latch.seq(), "latched": self.latch.latched, "released": self.latch.released,
               "applied_seq": applied, "last": None}
        if last is not None:
            out["last"] = {"seq": last.seq, "wall": last.wall, "token_ok": last.token_ok, "source": last.source,
                           "receive_to_latch_ms": last.receive_to_latch_ms,
                           "latch_to_applied_ms": (t_applied - last.t_latched) * 1000.0
                           if applied == last.seq else None}
        return out

    @staticmethod
    def _wake() -> None:
        try:
            os.write(1, b"!")
        except (BlockingIOError, BrokenPipeError, OSError):
            pass  # the stepping thread reads the latch before every physics step anyway

    @staticmethod
    def _reply(writer: asyncio.StreamWriter, status: int, body: dict | None, cors: str | None,
               preflight: bool = False) -> None:
        data = b"" if body is None else json.dumps(body).encode()
        head = [f"HTTP/1.1 {status} {REASONS.get(status, '')}", f"Content-Length: {len(data)}", "Connection: close",
                "Cache-Control: no-store", "X-Content-Type-Options: nosniff"]
        if body is not None:
            head.append("Content-Type: application/json")
        if cors is not None:
            head += [f"Access-Control-Allow-Origin: {cors}", "Vary: Origin"]
            if preflight:
                head += ["Access-Control-Allow-Methods: POST, GET",
                         "Access-Control-Allow-Headers: Authorization, Content-Type", "Access-Control-Max-Age: 600"]
        writer.write(("\r\n".join(head) + "\r\n\r\n").encode() + data)

    async def beat(self) -> None:
        pid = os.getpid()
        while True:
            self.latch.beat(pid)
            await asyncio.sleep(0.2)


async def _main(cfg: dict) -> None:
    line = Line(cfg)
    line.priority = raise_priority()
    server = await asyncio.start_server(line.handle, cfg["host"], int(cfg["port"]), limit=MAX_HEADER_BYTES,
                                        backlog=1024, reuse_address=True)
    line.latch.beat(os.getpid())
    beat = asyncio.create_task(line.beat())
    os.write(1, b"ready\n")
    async with server:
        await server.serve_forever()
    beat.cancel()


def main() -> int:
    cfg = json.loads(sys.stdin.buffer.readline())
    _die_with_parent()
    try:
        os.set_blocking(1, False)
    except OSError:
        pass
    try:
        asyncio.run(_main(cfg))
    except OSError as e:
        print(f"stop line: cannot serve on {cfg.get('host')}:{cfg.get('port')}: {e}", file=sys.stderr, flush=True)
        # out at once: the parent-watch thread holds stdin's lock in its read, and a normal
        # shutdown then aborts ("could not acquire lock for stdin ... daemon threads": exit -6)
        os._exit(2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
