"""The checks ``tools/docker_check.sh`` runs against a started console container (stdlib only).

Exits non-zero at the first check that fails, naming it; prints one line per check."""

from __future__ import annotations

import argparse
import base64
import json
import os
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
import uuid
from urllib.parse import urlsplit


def request(url: str, method: str = "GET", token: str | None = None, headers: dict | None = None,
            body: bytes | None = None, timeout: float = 30.0) -> tuple[int, dict, bytes]:
    h = dict(headers or {})
    if token:
        h["Authorization"] = f"Bearer {token}"
    if method == "POST" and body is None:
        body, h["Content-Type"] = b"{}", "application/json"
    req = urllib.request.Request(url, data=body, method=method, headers=h)
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, dict(r.headers), r.read()
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers), e.read()


def ws_handshake(base: str, path: str, origin: str) -> tuple[int, bytes]:
    """A WebSocket upgrade as a browser on ``origin`` sends it; the status line's code and,
    after 101, the first frame's payload."""
    u = urlsplit(base)
    with socket.create_connection((u.hostname, u.port), timeout=10) as s:
        key = base64.b64encode(os.urandom(16)).decode()
        s.sendall((f"GET {path} HTTP/1.1\r\nHost: {u.netloc}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                   f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\nOrigin: {origin}\r\n\r\n").encode())
        buf = b""
        while b"\r\n\r\n" not in buf:
            chunk = s.recv(4096)
            if not chunk:
                break
            buf += chunk
        code = int(buf.split(b" ", 2)[1])
        if code != 101:
            return code, b""
        rest = buf.split(b"\r\n\r\n", 1)[1]
        while len(rest) < 2:
            rest += s.recv(4096)
        n = rest[1] & 0x7F
        hdr = 2 + (2 if n == 126 else 8 if n == 127 else 0)
        while len(rest) < hdr:
            rest += s.recv(4096)
        if n >= 126:
            n = int.from_bytes(rest[2:hdr], "big")
        while len(rest) < hdr + n:
            rest += s.recv(65536)
        return code, rest[hdr:hdr + n]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--docker", default="docker")
    ap.add_argument("--container", required=True)
    ap.add_argument("--url", required=True, help="the console as the host reaches it (a remapped port)")
    ap.add_argument("--image", default="")
    ap.add_argument("--start-timeout", type=float, default=300.0)
    a = ap.parse_args()
    token, base, docker, name = os.environ["MANWAY_TOKEN"], a.url.rstrip("/"), a.docker, a.container

    def ok(what: str, cond: bool, detail: object = "") -> None:
        print(f"{'ok  ' if cond else 'FAIL'} {what}{': ' + str(detail) if detail != '' else ''}", flush=True)
        if not cond:
            subprocess.run([docker, "logs", "--tail", "40", name])
            sys.exit(1)

    def dexec(*cmd: str) -> subprocess.CompletedProcess:
        return subprocess.run([docker, "exec", name, *cmd], capture_output=True, text=True)

    def inspect(fmt: str) -> str:
        return subprocess.run([docker, "inspect", "-f", fmt, name], capture_output=True, text=True).stdout.strip()

    t0 = time.monotonic()
    status = 0
    while time.monotonic() - t0 < a.start_timeout:
        try:
            status = request(f"{base}/api/health", timeout=3)[0]
        except OSError:
            status = 0
        if status == 200 or inspect("{{.State.Running}}") != "true":
            break
        time.sleep(2)
    ok("health 200 without a token", status == 200, f"after {time.monotonic() - t0:.0f} s")
    while inspect("{{.State.Health.Status}}") == "starting" and time.monotonic() - t0 < a.start_timeout:
        time.sleep(2)
    ok("the image's HEALTHCHECK reports healthy", inspect("{{.State.Health.Status}}") == "healthy",
       inspect("{{.State.Health.Status}}"))

    ok("a command without the token: 401", request(f"{base}/api/auth", "POST")[0] == 401)
    ok("a command with a wrong token: 401", request(f"{base}/api/auth", "POST", token="x" * 32)[0] == 401)
    ok("a read from outside the container without the token: 401", request(f"{base}/api/task")[0] == 401)
    ok("a command with the token: 200", request(f"{base}/api/auth", "POST", token=token)[0] == 200)

    code, _, body = request(f"{base}/api/task/step?wait=true", "POST", token=token,
                            headers={"Idempotency-Key": str(uuid.uuid4())}, timeout=240)
    st = json.loads(body) if code == 200 else {}
    ok("a task step (the first phase, waited for)", code == 200 and st.get("results"),
       f"{code} state {st.get('state')} phase {st.get('phase')} results {sorted(st.get('results') or {})}"
       if code == 200 else f"{code} {body[:300]!r}")

    code, hdr, jpg = request(f"{base}/api/camera/color.jpg", token=token)
    ok("the camera's JPEG", code == 200 and jpg[:3] == b"\xff\xd8\xff"
       and hdr.get("content-type", hdr.get("Content-Type", "")).startswith("image/jpeg"), f"{len(jpg)} bytes")

    port = urlsplit(base).port
    code, frame = ws_handshake(base, f"/ws/telemetry?token={token}", f"http://127.0.0.1:{port}")
    ok(f"the page's live link from the remapped port {port} (Origin http://127.0.0.1:{port})",
       code == 101 and frame.startswith(b"{"), f"{code} {frame[:60]!r}")
    code, _ = ws_handshake(base, f"/ws/telemetry?token={token}", "http://evil.example")
    ok("a WebSocket from another origin is refused", code == 403, code)

    uid = dexec("id", "-u").stdout.strip()
    ok("the console runs as a non-root user", uid not in ("", "0"), f"uid {uid}")
    ok("the application directory is read-only to it", dexec("touch", "/opt/manway/probe").returncode != 0)
    ok("the root file system is read-only", dexec("touch", "/probe").returncode != 0)
    # each volume's files under its own name (one merged list read as if the key were on /data)
    files = {d: dexec("ls", d).stdout.split() for d in ("/keys", "/data")}
    ok("the log's key file is on /keys, not on the log's volume /data",
       dexec("test", "-s", "/keys/manway_runs.key").returncode == 0
       and dexec("sh", "-c", "ls /data/*.key").returncode != 0, files)

    t1 = time.monotonic()
    subprocess.run([docker, "stop", "-t", "30", name], check=True, capture_output=True)
    stop_s = time.monotonic() - t1
    code = inspect("{{.State.ExitCode}}")
    logs = subprocess.run([docker, "logs", name], capture_output=True, text=True)
    text = logs.stdout + logs.stderr
    ok("a clean stop on SIGTERM (exit 0, uvicorn's shutdown complete)",
       code == "0" and "shutdown complete" in text.lower(), f"exit {code} after {stop_s:.1f} s")
    ok("docker logs never show the token", token not in text and "#token=" not in text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
