"""``manway bench soak --cycles N``: a shift's worth of runs against a live ``manway serve``,
watching the server's memory, threads and open files.

The console runs in a subprocess (lockstep time, so a run goes as fast as its phases
compute; the 3D view on and one browser-like client on ``/viser``, one telemetry client
reading). Each cycle: a new scene (seed ``seed + k``), the whole task, an e-stop at a random
moment of a random phase (or after the run ended), a reset. The ``WARMUP`` first cycles
run to the end (every model loaded, every cache filled); after them 40 camera images are asked for at once, as many
browsers refreshing would. Reported: the cycles, RSS [MB] at start, after warm-up and at
the end, the burst's own RSS rise, and the thread and file-descriptor counts at start and
end (each read after the server has been idle for ``IDLE_S``). Goal: growth after warm-up
<= 30 MB over 100 cycles, threads and files back to start.
"""

from __future__ import annotations

import asyncio
import os
import random
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx

from manway.bench.server_bench import TOKEN, serve

WARMUP = 5
IDLE_S = 12.0  # anyio's idle worker threads leave after 10 s
PHASES = ("PERCEIVE", "PLAN_BASE", "NAVIGATE", "PICK", "INSERT", "ATTACH", "RETRACT")


def proc_stats(pid: int) -> dict:
    """RSS [MB], threads and open file descriptors of process ``pid`` (Linux /proc)."""
    status = dict(line.split(":", 1) for line in Path(f"/proc/{pid}/status").read_text().splitlines() if ":" in line)
    return {"rss_mb": int(status["VmRSS"].split()[0]) / 1024, "threads": int(status["Threads"]),
            "fds": len(os.listdir(f"/proc/{pid}/fd"))}


def _start(tmp: Path) -> tuple[subprocess.Popen, str]:
    return serve(tmp, MANWAY_LOCKSTEP="true", MANWAY_REALTIME_FACTOR="0")


def _clients(url: str, stop: threading.Event) -> threading.Thread:
    """One telemetry reader and one 3D-view reader, for the whole soak."""
    import viser
    import websockets

    async def read(ws_url: str, **kw) -> None:
        while not stop.is_set():
            try:
                async with websockets.connect(ws_url, max_size=None, **kw) as ws:
                    while not stop.is_set():
                        try:
                            await asyncio.wait_for(ws.recv(), 1.0)
                        except TimeoutError:
                            pass
            except (OSError, websockets.WebSocketException):
                await asyncio.sleep(0.5)

    async def both() -> None:
        ws = url.replace("http", "ws")
        await asyncio.gather(read(ws + "/ws/telemetry"),
                             read(ws + "/viser", subprotocols=["viser-v" + viser.__version__]))

    t = threading.Thread(target=lambda: asyncio.run(both()), daemon=True)
    t.start()
    return t


def _cycle(c: httpx.Client, k: int, seed: int, rng: random.Random) -> str:
    c.post("/api/scene/reset", json={"seed": seed + k}).raise_for_status()
    c.post("/api/task/run", headers={"Idempotency-Key": f"soak-{seed}-{k}"}).raise_for_status()
    target = "DONE" if k < WARMUP else rng.choice((*PHASES, "DONE"))  # warm-up: every phase once at least
    t0 = time.time()
    state = "?"
    while time.time() - t0 < 300:
        state = c.get("/api/task").json()["state"]
        if state in (target, "DONE", "FAULT"):
            break
        time.sleep(0.05)
    time.sleep(rng.uniform(0.0, 0.5))
    c.post("/api/estop").raise_for_status()
    t0 = time.time()
    while (r := c.post("/api/reset")).status_code == 409 and time.time() - t0 < 120:
        time.sleep(0.2)  # a phase computing (not moving) winds down at its next check
    r.raise_for_status()
    return state


def bench_soak(args) -> dict:
    cycles = int(getattr(args, "cycles", None) or 100)
    print(f"bench soak: {cycles} run/stop/reset cycles ({WARMUP} of warm-up)", file=sys.stderr)
    rng = random.Random(args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        proc, url = _start(Path(tmp))
        stop = threading.Event()
        try:
            time.sleep(2.0)
            start = proc_stats(proc.pid)
            readers = _clients(url, stop)
            reached: dict[str, int] = {}
            with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=60) as c:
                for k in range(cycles):
                    if k == WARMUP:
                        time.sleep(IDLE_S)
                        warm = proc_stats(proc.pid)
                        with ThreadPoolExecutor(40) as pool:  # 40 browsers refresh the camera at once
                            list(pool.map(lambda i: httpx.get(f"{url}/api/camera/color.jpg?i={i}", timeout=120)
                                          .raise_for_status(), range(40)))
                        burst = proc_stats(proc.pid)["rss_mb"] - warm["rss_mb"]
                    s = _cycle(c, k, args.seed, rng)
                    reached[s] = reached.get(s, 0) + 1
                    if (k + 1) % 10 == 0:
                        print(f"bench soak: {k + 1} cycles, RSS {proc_stats(proc.pid)['rss_mb']:.0f} MB",
                              file=sys.stderr)
            stop.set()
            readers.join(5)
            time.sleep(IDLE_S)
            end = proc_stats(proc.pid)
        finally:
            stop.set()
            proc.terminate()
            proc.wait(20)
    if cycles <= WARMUP:
        warm, burst = end, None
    return {"cycles": cycles,
            "rss_mb": {"start": round(start["rss_mb"], 1), "after_warmup": round(warm["rss_mb"], 1),
                       "end": round(end["rss_mb"], 1)},
            "growth_after_warmup_mb": round(end["rss_mb"] - warm["rss_mb"], 1),
            "camera_burst_40_mb": None if burst is None else round(burst, 1),
            # threads and files also after warm-up: pools (the stop's, the renderer's, viser's) start
            # on first use, so a leak shows as end > after_warmup
            "threads": {"start": start["threads"], "after_warmup": warm["threads"], "end": end["threads"]},
            "fds": {"start": start["fds"], "after_warmup": warm["fds"], "end": end["fds"]},
            "stopped_in": reached, "warmup_cycles": WARMUP, "load_average_1min": os.getloadavg()[0]}
