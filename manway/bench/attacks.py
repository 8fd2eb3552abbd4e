"""Abuse of a live console from another process, for ``manway bench server``.

``python -m manway.bench.attacks exhaust URL --silent N --unread M --seconds S``: keeps N
TCP connections open that never send a byte (re-opening each one the server closes, as an
attacker would) and opens M telemetry WebSockets without the token that are never read.
``python -m manway.bench.attacks flood URL --token T --rate R --seconds S``: one
authenticated command socket sending R messages per second (half ``estop``, a quarter
``state``, a quarter malformed) and reading the answers. Without a token (issue #28):
``pipelined URL --connections 20 --depth 32`` (pipelined ``GET /api/health``),
``longpoll URL --polls 1000`` (``/api/events?timeout_s=60``, asked again at once), ``sockets
URL --sockets 20 --rate 100`` (telemetry sockets sending 100 msg/s each). Each prints
``ready`` on stdout when the attack is in place (the last three: as they start), then,
after S seconds, one JSON line of what it saw.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import re
import sys
import time
from collections import Counter


async def _silent(host: str, port: int, n: int, until: float, seen: Counter) -> None:
    async def one() -> None:
        while time.monotonic() < until:
            try:
                reader, writer = await asyncio.open_connection(host, port)
            except OSError:
                seen["silent_connect_failed"] += 1
                await asyncio.sleep(0.2)
                continue
            seen["silent_opened"] += 1
            try:
                data = await asyncio.wait_for(reader.read(1), max(0.01, until - time.monotonic()))
                if data == b"":
                    seen["silent_closed_by_server"] += 1
            except TimeoutError:
                pass
            except OSError:
                seen["silent_closed_by_server"] += 1
            finally:
                writer.close()

    await asyncio.gather(*(one() for _ in range(n)))


async def _unread(ws_url: str, m: int, until: float, seen: Counter) -> list:
    import websockets

    async def one():
        try:
            ws = await websockets.connect(ws_url, max_queue=1, open_timeout=30, ping_interval=None)
        except Exception as e:  # noqa: BLE001 - counted, not fatal
            seen[f"unread_refused_{type(e).__name__}"] += 1
            return None
        seen["unread_opened"] += 1
        return ws

    socks = [s for s in await asyncio.gather(*(one() for _ in range(m))) if s is not None]
    await asyncio.sleep(max(0.0, until - time.monotonic()))
    for ws in socks:  # never read: how did the server end them?
        code = ws.close_code
        seen[f"unread_closed_{code}" if code is not None else "unread_still_open"] += 1
        ws.transport.abort()
    return socks


async def exhaust(url: str, silent: int, unread: int, seconds: float) -> dict:
    host, port = url.removeprefix("http://").split(":")
    seen: Counter = Counter()
    until = time.monotonic() + seconds
    tasks = [asyncio.create_task(_silent(host, int(port), silent, until, seen))]
    await asyncio.sleep(0.5)
    unread_task = asyncio.create_task(_unread(url.replace("http", "ws") + "/ws/telemetry", unread, until, seen))
    await asyncio.sleep(1.0)
    print("ready", flush=True)
    await unread_task
    await asyncio.gather(*tasks)
    return {"silent_connections": silent, "unread_sockets": unread, **dict(seen)}


async def flood(url: str, token: str, rate: float, seconds: float) -> dict:
    """The command-socket flood; a socket the server closes (or refuses) ends the flood and
    is reported with its close code, never a crash."""
    import websockets

    seen: Counter = Counter()
    out: dict = {}
    try:
        ws = await websockets.connect(url.replace("http", "ws") + f"/ws/command?token={token}", max_queue=None)
    except (OSError, websockets.InvalidHandshake) as e:
        print("ready", flush=True)
        return {"flood_sent": 0, "flood_msgs_per_s": 0.0, "flood_refused": f"{type(e).__name__}: {e}"}
    kinds = ['{"id": %d, "type": "estop"}', '{"id": %d, "type": "state"}', '{"id": %d, "type": "estop"}',
             '{"id": %d, "type": "move_joints", "q": [0, 0], "speed": [0.5, 0.5]}']

    async def read() -> None:
        try:
            async for text in ws:
                a = json.loads(text)
                seen["answered"] += 1
                seen["ok" if a.get("ok") else f"error_{(a.get('error') or {}).get('status')}"] += 1
        except websockets.ConnectionClosed:
            pass

    reader = asyncio.create_task(read())
    print("ready", flush=True)
    t0 = time.monotonic()
    k = 0
    try:
        while (now := time.monotonic()) - t0 < seconds:
            due = int((now - t0) * rate)
            while k < due:
                await ws.send(kinds[k % 4] % k)
                k += 1
            await asyncio.sleep(0.001)
    except websockets.ConnectionClosed:
        pass
    sent_s = max(time.monotonic() - t0, 1e-9)
    if ws.close_code is not None:  # the server ended it: how, and after how many
        out = {"flood_closed_by_server": True, "flood_close_code": ws.close_code,
               "flood_close_reason": ws.close_reason or ""}
    else:
        await asyncio.sleep(1.0)
        await ws.close()
    reader.cancel()
    return {"flood_sent": k, "flood_msgs_per_s": k / sent_s, **out, **{f"flood_{n}": v for n, v in seen.items()}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m manway.bench.attacks")
    p.add_argument("what", choices=("exhaust", "flood", "pipelined", "longpoll", "sockets"))
    p.add_argument("url")
    p.add_argument("--silent", type=int, default=500)
    p.add_argument("--unread", type=int, default=300)
    p.add_argument("--token", default="")
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--connections", type=int, default=20)
    p.add_argument("--depth", type=int, default=32)
    p.add_argument("--polls", type=int, default=1000)
    p.add_argument("--sockets", type=int, default=20)
    a = p.parse_args(argv)
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))  # a thousand connections are a thousand files
    if a.what == "exhaust":
        out = asyncio.run(exhaust(a.url, a.silent, a.unread, a.seconds))
    elif a.what == "flood":
        out = asyncio.run(flood(a.url, a.token, a.rate, a.seconds))
    else:
        print("ready", flush=True)
        out = _flood_main(a)
    print(json.dumps(out), flush=True)
    return 0



# --- the floods of issue #28: pipelined reads, long polls, read sockets -----------------------
_STATUS = re.compile(rb"HTTP/1\.1 (\d{3})")


def _split(url: str) -> tuple[str, int]:
    host, port = url.removeprefix("http://").split(":")
    return host, int(port)


async def pipelined(url: str, connections: int, depth: int, seconds: float) -> dict:
    """``connections`` connections, each keeping ``depth`` pipelined ``GET /api/health``
    requests in flight (one more written for each answer read); a closed one is reopened."""
    host, port = _split(url)
    seen: Counter = Counter()
    until = time.monotonic() + seconds
    req = f"GET /api/health HTTP/1.1\r\nHost: {host}:{port}\r\n\r\n".encode()

    async def one() -> None:
        while time.monotonic() < until:
            try:
                reader, writer = await asyncio.open_connection(host, port)
            except OSError:
                seen["connect_failed"] += 1
                await asyncio.sleep(0.1)
                continue
            seen["opened"] += 1
            writer.write(req * depth)
            buf = b""
            try:
                while time.monotonic() < until:
                    data = await asyncio.wait_for(reader.read(65536), max(0.01, until - time.monotonic()))
                    if not data:
                        seen["closed_by_server"] += 1
                        break
                    buf += data
                    found = list(_STATUS.finditer(buf))
                    for m in found:
                        seen[f"answered_{m.group(1).decode()}"] += 1
                    buf = buf[found[-1].end():] if found else buf[-16:]
                    seen["answered"] += len(found)
                    writer.write(req * len(found))
            except (TimeoutError, OSError):
                pass
            finally:
                writer.close()

    await asyncio.gather(*(one() for _ in range(connections)))
    return {"pipelined_connections": connections, "pipeline_depth": depth, **{f"pipelined_{k}": v
                                                                                 for k, v in seen.items()}}


async def long_polls(url: str, polls: int, seconds: float) -> dict:
    """``polls`` connections, each with a ``GET /api/events?timeout_s=60`` outstanding, asked
    again as soon as it is answered (200 or 429: an attacker ignores Retry-After)."""
    host, port = _split(url)
    seen: Counter = Counter()
    until = time.monotonic() + seconds
    req = (f"GET /api/events?after=9007199254740992&timeout_s=60 HTTP/1.1\r\nHost: {host}:{port}\r\n\r\n").encode()

    async def one() -> None:
        while time.monotonic() < until:
            try:
                reader, writer = await asyncio.open_connection(host, port)
            except OSError:
                seen["connect_failed"] += 1
                await asyncio.sleep(0.1)
                continue
            try:
                while time.monotonic() < until:
                    writer.write(req)
                    head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), max(0.01, until - time.monotonic()))
                    status = head[9:12].decode()
                    seen[f"answered_{status}"] += 1
                    length = 0
                    for ln in head.split(b"\r\n"):
                        if ln.lower().startswith(b"content-length:"):
                            length = int(ln.split(b":")[1])
                    await reader.readexactly(length)
            except (TimeoutError, OSError, asyncio.IncompleteReadError):
                seen["closed_or_timed_out"] += 1
            finally:
                writer.close()

    await asyncio.gather(*(one() for _ in range(polls)))
    return {"long_polls": polls, **{f"long_poll_{k}": v for k, v in seen.items()}}


async def read_sockets(url: str, sockets: int, rate: float, seconds: float) -> dict:
    """``sockets`` telemetry WebSockets without the token, each sending ``rate`` messages per
    second and reading what comes; one the server closes (1013 beyond its cap) is opened
    again a second later."""
    import websockets

    seen: Counter = Counter()
    until = time.monotonic() + seconds
    ws_url = url.replace("http", "ws") + "/ws/telemetry"

    async def one(k: int) -> None:
        while time.monotonic() < until:
            try:
                ws = await websockets.connect(ws_url, max_queue=4, open_timeout=10)
            except Exception as e:  # noqa: BLE001 - counted
                seen[f"refused_{type(e).__name__}"] += 1
                await asyncio.sleep(1.0)
                continue
            seen["opened"] += 1

            async def drain(ws=ws) -> None:
                async for _ in ws:
                    seen["frames_read"] += 1

            reader = asyncio.create_task(drain())
            t0, n = time.monotonic(), 0
            try:
                while time.monotonic() < until:
                    due = int((time.monotonic() - t0) * rate)
                    while n < due:
                        await ws.send(f'{{"type": "noise", "k": {n}}}')
                        n += 1
                        seen["sent"] += 1
                    await asyncio.sleep(0.005)
            except websockets.ConnectionClosed:
                seen[f"closed_{ws.close_code}"] += 1
                await asyncio.sleep(1.0)
            finally:
                reader.cancel()
                ws.transport.abort()

    await asyncio.gather(*(one(k) for k in range(sockets)))
    return {"read_sockets": sockets, "msgs_per_s_each": rate, **{f"sockets_{k}": v for k, v in seen.items()}}


def _flood_main(a) -> dict:
    if a.what == "pipelined":
        return asyncio.run(pipelined(a.url, a.connections, a.depth, a.seconds))
    if a.what == "longpoll":
        return asyncio.run(long_polls(a.url, a.polls, a.seconds))
    return asyncio.run(read_sockets(a.url, a.sockets, a.rate, a.seconds))


if __name__ == "__main__":
    sys.exit(main())
