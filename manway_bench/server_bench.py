"""``manway bench server``: the console under load, measured against a live ``manway serve``.

Starts the console in a subprocess on a free loopback port (real-time factor 1, a fresh
run log in a temporary folder), then, at the same time: 20 telemetry clients (one of them
stalled: it connects and never reads) for ``seconds``; a REST client reading
``GET /api/state`` in a loop; and e-stop cycles (slow arm move, a random wait, ``POST
/api/estop``, ``POST /api/reset``). Reports the slowest healthy client's frame rate and
the share of the broadcast frames it received, the server-side e-stop latency (request
received to the twin's zero-velocity command), the time until the joints are below
0.01 rad/s, and the client-side REST latency. Goals: >= 30 Hz to every healthy client,
e-stop p99 <= 20 ms.
"""

from __future__ import annotations

import asyncio
import os
import random
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from twin.model import keyframe_arm_q

TOKEN = "bench-token"


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pct(v) -> dict:
    a = np.asarray(v, float)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99))} if a.size else \
        {"p50": None, "p99": None}


def _start(tmp: Path) -> tuple[subprocess.Popen, str]:
    port = _port()
    env = {**os.environ, "MUJOCO_GL": "egl", "MANWAY_TOKEN": TOKEN, "MANWAY_REALTIME_FACTOR": "1",
           "MANWAY_DB_PATH": str(tmp / "runs.sqlite3")}
    proc = subprocess.Popen([sys.executable, "-m", "manway_cli", "serve", "--port", str(port)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    for _ in range(600):
        try:
            if httpx.get(url + "/api/health", timeout=1).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            time.sleep(0.1)
    proc.kill()
    raise RuntimeError("manway serve did not come up")


async def _telemetry(ws_url: str, clients: int, seconds: float) -> list[dict]:
    import websockets

    stalled = await websockets.connect(ws_url, max_queue=1)  # never read
    healthy = [await websockets.connect(ws_url) for _ in range(clients - 1)]

    async def count(ws):
        import json

        seqs, t0 = [], time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            seqs.append(json.loads(await ws.recv())["seq"])
        dt = time.perf_counter() - t0
        return {"hz": len(seqs) / dt, "kept": len(seqs) / (seqs[-1] - seqs[0] + 1)}

    out = await asyncio.gather(*(count(w) for w in healthy))
    for w in healthy:
        await w.close()
    stalled.transport.abort()
    return list(out)


def _estops(url: str, cycles: int, seed: int) -> tuple[list, list, list, list]:
    rng = random.Random(seed)
    lat, rtt, settle, steps = [], [], [], []
    h = {"Authorization": f"Bearer {TOKEN}"}
    with httpx.Client(base_url=url, headers=h, timeout=30) as c:
        for k in range(cycles):
            q = keyframe_arm_q("home").tolist()
            q[0] = 0.6 if k % 2 == 0 else -0.6
            r = c.post("/api/arm/move", json={"q": q, "speed": 0.6}, headers={"Idempotency-Key": f"bench-{k}"})
            r.raise_for_status()
            time.sleep(rng.uniform(0.05, 0.3))
            t0 = time.perf_counter()
            e = c.post("/api/estop").raise_for_status().json()
            rtt.append((time.perf_counter() - t0) * 1000)
            lat.append(e["latency_ms"])
            steps.append(e["steps_after"])
            while True:  # joints below 0.01 rad/s
                s = c.get("/api/state").json()
                if max(abs(v) for v in s["qdot"]) < 0.01:
                    settle.append(time.perf_counter() - t0)
                    break
                if time.perf_counter() - t0 > 5:
                    settle.append(float("inf"))
                    break
                time.sleep(0.01)
            c.post("/api/reset").raise_for_status()
    return lat, rtt, settle, steps


def _rest(url: str, seconds: float) -> list[float]:
    out = []
    with httpx.Client(base_url=url, timeout=10) as c:
        t_end = time.perf_counter() + seconds
        while time.perf_counter() < t_end:
            t0 = time.perf_counter()
            c.get("/api/state").raise_for_status()
            out.append((time.perf_counter() - t0) * 1000)
            time.sleep(0.005)
    return out


def bench_server(args) -> dict:
    clients = getattr(args, "clients", None) or 20
    seconds = float(getattr(args, "seconds", None) or 20.0)
    cycles = int(getattr(args, "trials", None) or 40)
    print(f"bench server: {clients} telemetry clients (1 stalled), {seconds:.0f} s, {cycles} e-stops",
          file=sys.stderr)
    with tempfile.TemporaryDirectory() as tmp:
        proc, url = _start(Path(tmp))
        try:
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(2) as pool:
                rest = pool.submit(_rest, url, seconds)
                estops = pool.submit(_estops, url, cycles, args.seed)
                tel = asyncio.run(_telemetry(url.replace("http", "ws") + "/ws/telemetry", clients, seconds))
                rest_ms = rest.result()
                lat, rtt, settle, steps = estops.result()
        finally:
            proc.terminate()
            proc.wait(10)
    print(f"bench server: {len(rest_ms)} REST reads, {len(lat)} e-stops", file=sys.stderr)
    return {
        "clients": clients,
        "telemetry_hz_min_healthy": min(t["hz"] for t in tel),
        "estop_latency_ms": _pct(lat),
        "rest_latency_ms": _pct(rest_ms),
        "stalled_clients": 1,
        "frames_kept_min_healthy": min(t["kept"] for t in tel),
        "estop_round_trip_ms": _pct(rtt),
        "estop_settle_s_max": max(settle) if settle else None,
        "estop_steps_after_max": max(steps) if steps else None,
        "load_average_1min": os.getloadavg()[0],
        "estops": len(lat),
        "seconds": seconds,
    }
