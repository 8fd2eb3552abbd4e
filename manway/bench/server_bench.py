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

Then the same console under abuse, from another process (:mod:`manway.bench.attacks`, so
the measuring client is not slowed by the attacker's own work):

- *exhaustion*: ``silent`` TCP connections that never send a byte (kept at that number:
  each one the server closes is opened again) and ``unread`` telemetry sockets without the
  token that are never read, while a healthy telemetry client (with the token, as the
  operator's page) counts frames, ``GET /api/health`` is polled, and e-stop cycles run
  (slow arm move, random wait, ``POST /api/estop`` over a new TCP connection each time,
  reset): ``estop_under_exhaustion_ms`` is that stop's round trip at the client;
- *quiet*: the same three measures without an attack, the reference on this host;
- *flood*: one authenticated command socket sending ``flood_rate`` messages per second
  (half e-stops, a quarter state queries, a quarter malformed) while the same three are
  measured (``POST /api/estop`` again, over new connections).

Goals under both: e-stop p99 <= 20 ms, the healthy client >= 30 Hz, /api/health <= 50 ms,
and no stop answered with anything but 200.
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

from manway.twin.model import keyframe_arm_q

TOKEN = "bench-token"
SILENT, UNREAD, FLOOD_RATE = 500, 300, 1000.0


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pct(v) -> dict:
    a = np.asarray(v, float)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99))} if a.size else \
        {"p50": None, "p99": None}


def serve(tmp: Path, **env_extra: str) -> tuple[subprocess.Popen, str]:
    """``manway serve`` in a subprocess on a free loopback port (the bench's token, its run
    log in ``tmp``, ``env_extra`` on top), once healthy: the process and its URL."""
    port = _port()
    env = {**os.environ, "MUJOCO_GL": "egl", "MANWAY_TOKEN": TOKEN, "MANWAY_DB_PATH": str(tmp / "runs.sqlite3"),
           **env_extra}
    proc = subprocess.Popen([sys.executable, "-m", "manway.cli", "serve", "--port", str(port)], env=env,
                            stdout=subprocess.DEVNULL, stderr=open(tmp / "serve.log", "w"))
    url = f"http://127.0.0.1:{port}"
    for _ in range(900):
        try:
            if httpx.get(url + "/api/health", timeout=1).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            time.sleep(0.1)
    proc.kill()
    raise RuntimeError("manway serve did not come up: " + (tmp / "serve.log").read_text()[-2000:])


def _start(tmp: Path) -> tuple[subprocess.Popen, str]:
    return serve(tmp, MANWAY_REALTIME_FACTOR="1")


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


def _estop_fresh_connection(url: str, token: str) -> tuple[float, int, float | None]:
    """One ``POST /api/estop`` over a new TCP connection: (round trip [ms], status, server latency)."""
    import http.client
    import json

    host, port = url.removeprefix("http://").split(":")
    t0 = time.perf_counter()
    conn = http.client.HTTPConnection(host, int(port), timeout=10)
    try:
        conn.request("POST", "/api/estop", headers={"Authorization": f"Bearer {token}", "Content-Length": "0"})
        r = conn.getresponse()
        body = r.read()
        rtt = (time.perf_counter() - t0) * 1000
        return rtt, r.status, json.loads(body).get("latency_ms") if r.status == 200 else None
    except OSError:
        return (time.perf_counter() - t0) * 1000, 0, None
    finally:
        conn.close()


def _under_attack(url: str, seconds: float, seed: int, move: bool) -> dict:
    """Measure the three figures for ``seconds``: e-stop round trips (after a slow arm move
    when ``move``), the healthy telemetry client's rate, /api/health's latency."""
    import threading

    stop = threading.Event()
    out: dict = {"estop_rtt": [], "estop_server": [], "estop_status": [], "health": []}

    def estops() -> None:
        rng = random.Random(seed)
        h = {"Authorization": f"Bearer {TOKEN}"}
        with httpx.Client(base_url=url, headers=h, timeout=30) as c:
            k = 0
            while not stop.is_set():
                if move:
                    c.post("/api/reset")
                    q = keyframe_arm_q("home").tolist()
                    q[0] = 0.6 if k % 2 == 0 else -0.6
                    c.post("/api/arm/move", json={"q": q, "speed": 0.6}, headers={"Idempotency-Key": f"x-{seed}-{k}"})
                time.sleep(rng.uniform(0.05, 0.3))
                rtt, status, lat = _estop_fresh_connection(url, TOKEN)
                out["estop_rtt"].append(rtt)
                out["estop_status"].append(status)
                if lat is not None:
                    out["estop_server"].append(lat)
                k += 1
            c.post("/api/reset")

    def health() -> None:
        with httpx.Client(base_url=url, timeout=30) as c:
            while not stop.is_set():
                t0 = time.perf_counter()
                c.get("/api/health")
                out["health"].append((time.perf_counter() - t0) * 1000)
                time.sleep(0.02)

    async def telemetry() -> float:
        import websockets

        async with websockets.connect(url.replace("http", "ws") + f"/ws/telemetry?token={TOKEN}") as ws:
            n, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < seconds:
                await ws.recv()
                n += 1
            return n / (time.perf_counter() - t0)

    threads = [threading.Thread(target=estops), threading.Thread(target=health)]
    for t in threads:
        t.start()
    try:
        hz = asyncio.run(telemetry())
    finally:
        stop.set()
        for t in threads:
            t.join(30)
    denied = sum(1 for st in out["estop_status"] if st != 200)
    return {"estop_ms": _pct(out["estop_rtt"]), "estop_server_ms": _pct(out["estop_server"]), "estops": len(
        out["estop_rtt"]), "estop_denied": denied, "telemetry_hz": hz, "health_ms": {
        **_pct(out["health"]), "max": max(out["health"], default=None)}}


def _attacker(args: list[str]) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "manway.bench.attacks", *args], stdout=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    line = proc.stdout.readline().strip()
    if line != "ready":
        proc.kill()
        raise RuntimeError(f"the attacker did not start: {line!r}")
    return proc


def _finish(proc: subprocess.Popen) -> dict:
    """What the attacker saw (its last stdout line), or, when it printed no result (it
    crashed or was killed), its exit status: reported, never an IndexError."""
    import json

    out, _ = proc.communicate(timeout=120)
    lines = [ln for ln in (out or "").strip().splitlines() if ln.strip() and ln.strip() != "ready"]
    try:
        return json.loads(lines[-1]) if lines else {"attacker_failed": True, "attacker_exit": proc.returncode}
    except ValueError:
        return {"attacker_failed": True, "attacker_exit": proc.returncode, "attacker_said": lines[-1][-500:]}


# --- the stop path under the floods of issue #28 ---------------------------------------------
STOP_FLOODS = ("quiet", "pipelined", "long_polls", "read_sockets", "exhaustion", "command_flood")
LINE_GOAL_MS = {"idle_p99": 10.0, "load_p99": 50.0}  # the goals for the stop line's round trip


def _pct3(v) -> dict:
    a = np.asarray([x for x in v if x is not None], float)
    if not a.size:
        return {"p50": None, "p99": None, "max": None, "n": 0}
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max()),
            "n": int(a.size)}


def _flood_args(name: str, url: str, seconds: float) -> list[str] | None:
    tail = ["--seconds", str(seconds)]
    return {"quiet": None,
            "pipelined": ["pipelined", url, "--connections", "20", "--depth", "32", *tail],
            "long_polls": ["longpoll", url, "--polls", "1000", *tail],
            "read_sockets": ["sockets", url, "--sockets", "20", "--rate", "100", *tail],
            "exhaustion": ["exhaust", url, "--silent", str(SILENT), "--unread", str(UNREAD), *tail],
            "command_flood": ["flood", url, "--token", TOKEN, "--rate", str(FLOOD_RATE), *tail]}[name]


def _http(host: str, port: int, method: str, path: str, body: bytes = b"", timeout_s: float = 10.0):
    """One request over a new TCP connection: (round trip [ms], status (0: no answer), JSON)."""
    import http.client
    import json

    t0 = time.perf_counter()
    conn = http.client.HTTPConnection(host, port, timeout=timeout_s)
    try:
        conn.request(method, path, body=body, headers={"Content-Length": str(len(body))} if body else {})
        r = conn.getresponse()
        data = r.read()
        rtt = (time.perf_counter() - t0) * 1000
        try:
            return rtt, r.status, json.loads(data)
        except ValueError:
            return rtt, r.status, None
    except OSError:
        return (time.perf_counter() - t0) * 1000, 0, None
    finally:
        conn.close()


def _line_applied(host: str, port: int, seq: int, timeout_s: float = 2.0) -> float | None:
    """The line stop ``seq``'s latch to its application in the twin [ms], as the line's
    /health reports it (polled over new connections), or None when not applied in time."""
    t_end = time.perf_counter() + timeout_s
    while time.perf_counter() < t_end:
        _, status, h = _http(host, port, "GET", "/health", timeout_s=timeout_s)
        if status == 200 and h["applied_seq"] >= seq:
            last = h.get("last") or {}
            return last.get("latch_to_applied_ms") if last.get("seq") == seq else None
        time.sleep(0.002)
    return None


def _runnable() -> float:
    """Runnable tasks now (the 4th field of /proc/loadavg, less this reader), or the 1-min load."""
    try:
        with open("/proc/loadavg") as f:
            return float(f.read().split()[3].split("/")[0]) - 1
    except OSError:
        return os.getloadavg()[0]


def _stop_cycles(url: str, line: tuple[str, int], seconds: float, seed: int) -> dict:
    """For ``seconds``, at once: stops over the stop line back to back (each over a new TCP
    connection, its application in the twin read back from the line; an authorised reset
    every 2 s, from another thread, so the stops are not spaced by a flooded console), and
    cycles of ``POST /api/estop`` (new connection) and reset. The line's client thread asks
    for nice -10 (the operator's station is not this machine's load)."""
    import threading

    rng = random.Random(seed)
    out: dict = {k: [] for k in ("line_rtt", "line_status", "receive_to_latch", "latch_to_applied", "rest_rtt",
                                 "rest_status", "rest_server", "runnable")}
    state = {"not_applied": 0, "client_priority": None}
    t_end = time.perf_counter() + seconds
    auth = {"Authorization": f"Bearer {TOKEN}"}

    def line_stops() -> None:
        from manway.server.stopline.supervisor import raise_thread_priority

        state["client_priority"] = raise_thread_priority()
        while time.perf_counter() < t_end:
            out["runnable"].append(_runnable())
            rtt, status, reply = _http(*line, "POST", "/estop")
            out["line_rtt"].append(rtt)
            out["line_status"].append(status)
            if status == 200:
                out["receive_to_latch"].append(reply["receive_to_latch_ms"])
                lat = _line_applied(*line, reply["seq"])
                state["not_applied"] += lat is None
                out["latch_to_applied"].append(lat)
            time.sleep(rng.uniform(0.02, 0.06))

    def resets() -> None:
        with httpx.Client(base_url=url, headers=auth, timeout=60) as c:
            while time.perf_counter() < t_end:
                time.sleep(2.0)
                c.post("/api/reset")

    def rest_stops() -> None:
        with httpx.Client(base_url=url, headers=auth, timeout=60) as c:
            while time.perf_counter() < t_end:
                rtt, status, lat = _estop_fresh_connection(url, TOKEN)
                out["rest_rtt"].append(rtt)
                out["rest_status"].append(status)
                if lat is not None:
                    out["rest_server"].append(lat)
                c.post("/api/reset")
                time.sleep(rng.uniform(0.02, 0.1))

    threads = [threading.Thread(target=f) for f in (line_stops, resets, rest_stops)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    with httpx.Client(base_url=url, headers=auth, timeout=60) as c:
        c.post("/api/reset")
    return {"line": {"round_trip_ms": _pct3(out["line_rtt"]), "receive_to_latch_ms": _pct3(out["receive_to_latch"]),
                     "latch_to_applied_ms": _pct3(out["latch_to_applied"]), "stops": len(out["line_rtt"]),
                     "denied": sum(st != 200 for st in out["line_status"]),
                     "not_applied_within_2s": state["not_applied"], "client_priority": state["client_priority"]},
            "rest": {"round_trip_ms": _pct3(out["rest_rtt"]), "server_ms": _pct3(out["rest_server"]),
                     "stops": len(out["rest_rtt"]), "denied": sum(st != 200 for st in out["rest_status"])},
            "runnable_tasks_mean": float(np.mean(out["runnable"])) if out["runnable"] else None}


def _burners(n: int) -> list[subprocess.Popen]:
    """``n`` busy-loop processes at nice 0: the background CPU load."""
    def nice0() -> None:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, 0)
        except OSError:
            pass
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"], preexec_fn=nice0) for _ in range(n)]


def bench_stop_path(seconds: float, seed: int, cpu_load: int = 0, floods=STOP_FLOODS) -> dict:
    """The stop over its own line and over ``POST /api/estop`` under each flood, with
    ``cpu_load`` busy-loop processes running (started before the console, stopped after)."""
    sys.setswitchinterval(0.001)  # the measuring threads hand the GIL over fast
    burners = _burners(cpu_load)
    load_start = os.getloadavg()[0]
    out: dict = {"cpu_load": {"burners": cpu_load, "burner_nice": 0 if cpu_load else None,
                              "load_average_1min_at_start": load_start}, "floods": {}}
    try:
        with tempfile.TemporaryDirectory() as tmp:
            line_port = _port()
            proc, url = serve(Path(tmp), MANWAY_REALTIME_FACTOR="1", MANWAY_STOP_PORT=str(line_port))
            line = ("127.0.0.1", line_port)
            try:
                h = httpx.get(f"http://127.0.0.1:{line_port}/health", timeout=10).json()
                out["line_priority"] = h["priority"]
                if cpu_load:  # let the 1-minute load average climb towards the burners
                    t_warm = time.perf_counter() + 30
                    while time.perf_counter() < t_warm and os.getloadavg()[0] < 0.8 * cpu_load:
                        time.sleep(1)
                for i, name in enumerate(floods):
                    print(f"bench server: the stop path, {name}, {seconds:.0f} s (load "
                          f"{os.getloadavg()[0]:.1f})", file=sys.stderr)
                    args = _flood_args(name, url, seconds + 3)
                    attacker = _attacker(args) if args else None
                    if attacker is not None:
                        time.sleep(1.0)  # the flood in place
                    res = _stop_cycles(url, line, seconds, seed + i)
                    res["load_average_1min"] = os.getloadavg()[0]
                    if attacker is not None:
                        res["attacker"] = _finish(attacker)
                    out["floods"][name] = res
            finally:
                proc.terminate()
                try:
                    proc.wait(20)
                except subprocess.TimeoutExpired:
                    out["console_shutdown"] = "killed: not down 20 s after SIGTERM"
                    proc.kill()
                    proc.wait(10)
                out["serve_log_tail"] = (Path(tmp) / "serve.log").read_text()[-1500:]
    finally:
        for b in burners:
            b.kill()
        for b in burners:
            b.wait(5)
    out["cpu_load"]["load_average_1min_at_end"] = os.getloadavg()[0]
    goal = LINE_GOAL_MS["load_p99"] if cpu_load else LINE_GOAL_MS["idle_p99"]
    out["goal_line_p99_ms"] = goal
    out["met"] = all(f["line"]["denied"] == 0 and f["line"]["round_trip_ms"]["p99"] is not None
                     and f["line"]["round_trip_ms"]["p99"] <= goal for f in out["floods"].values())
    return out


def bench_server(args) -> dict:
    clients = getattr(args, "clients", None) or 20
    seconds = float(getattr(args, "seconds", None) or 20.0)
    cpu_load = int(getattr(args, "cpu_load", None) or 0)
    floods = getattr(args, "floods", None)
    if floods or cpu_load:  # the stop path alone (issue #28): its floods, at this load
        names = tuple(floods.split(",")) if floods else STOP_FLOODS
        unknown = [n for n in names if n not in STOP_FLOODS]
        if unknown:
            from manway.twin.errors import UnknownNameError

            raise UnknownNameError(f"unknown flood {unknown[0]!r}; expected some of {', '.join(STOP_FLOODS)}")
        return {"stop_path": bench_stop_path(seconds, args.seed, cpu_load, names),
                "load_average_1min": os.getloadavg()[0], "seconds": seconds}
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
            print(f"bench server: the same measures, no attack, for {seconds:.0f} s", file=sys.stderr)
            quiet = _under_attack(url, seconds, args.seed, move=True)
            print(f"bench server: exhaustion ({SILENT} silent, {UNREAD} unread) for {seconds:.0f} s", file=sys.stderr)
            attack = _attacker(["exhaust", url, "--silent", str(SILENT), "--unread", str(UNREAD),
                                "--seconds", str(seconds + 2)])
            exhausted = _under_attack(url, seconds, args.seed, move=True)
            exhaust_seen = _finish(attack)
            print(f"bench server: a {FLOOD_RATE:.0f} msg/s command flood for {seconds:.0f} s", file=sys.stderr)
            attack = _attacker(["flood", url, "--token", TOKEN, "--rate", str(FLOOD_RATE),
                                "--seconds", str(seconds + 1)])
            flooded = _under_attack(url, seconds, args.seed + 1, move=False)
            flood_seen = _finish(attack)
        finally:
            proc.terminate()
            proc.wait(10)
    stop_path = bench_stop_path(seconds, args.seed)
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
        # under abuse (see the module's doc): round trips at the client, new connection per stop
        "estop_quiet_ms": quiet["estop_ms"],  # the same method without an attack: what the host allows
        "telemetry_hz_quiet": quiet["telemetry_hz"],
        "health_ms_quiet": quiet["health_ms"],
        "silent_connections": SILENT,
        "unread_sockets": UNREAD,
        "estop_under_exhaustion_ms": exhausted["estop_ms"],
        "estop_server_latency_under_exhaustion_ms": exhausted["estop_server_ms"],
        "estops_under_exhaustion": exhausted["estops"],
        "estop_denied_under_exhaustion": exhausted["estop_denied"],
        "telemetry_hz_under_exhaustion": exhausted["telemetry_hz"],
        "health_ms_under_exhaustion": exhausted["health_ms"],
        "exhaustion_seen": exhaust_seen,
        "estop_under_flood_ms": flooded["estop_ms"],
        "estop_server_latency_under_flood_ms": flooded["estop_server_ms"],
        "estop_denied_under_flood": flooded["estop_denied"],
        "telemetry_hz_under_flood": flooded["telemetry_hz"],
        "health_ms_under_flood": flooded["health_ms"],
        "flood_seen": flood_seen,
        # the stop line and /api/estop under each flood of issue #28 (no CPU load: --cpu-load N for that)
        "stop_path": stop_path,
    }
