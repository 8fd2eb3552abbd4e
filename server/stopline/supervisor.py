"""The console's side of the stop line: starts the line process (:mod:`.line`), restarts
it when it dies (an alarm meanwhile), and hands every latched stop to the console.

The stop does not wait for this module: the line latches it in shared memory and answers,
and the twin's stepping thread applies it before its next physics step
(:meth:`server.task.sim.SimLoop._step_checked`). Here a thread of its own, woken by a byte
from the line, applies it at once if the twin is free and then has the console make the
transition to ESTOP and queue the log row (after the acknowledgement, never able to fail
it).
"""

from __future__ import annotations

import hashlib
import json
import os
import select
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable

from manway.server.stopline import latch as latch_mod

BACKOFF_S = (0.2, 0.5, 1.0, 2.0, 5.0)
STALE_BEAT_S = 2.0  # a line whose heartbeat is older is reported stalled


def latch_dir() -> str:
    """Shared memory where there is some (``/dev/shm``), else the temporary folder."""
    return "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else tempfile.gettempdir()


def raise_thread_priority(nice: int = -10) -> str:
    """Give the calling thread (Linux: nice is per thread) a higher priority where permitted
    (root or CAP_SYS_NICE); what it got, in words. The supervisor's thread sleeps but for a
    stop, so it costs the others nothing."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), nice)
        return f"nice {nice}"
    except (PermissionError, OSError, AttributeError):
        return "nice 0 (a higher priority needs CAP_SYS_NICE)"


class StopLine:
    """The supervised stop-line process on ``host``:``port``. ``on_stop()`` is called on the
    supervisor's thread after every wake-up (and every 0.2 s): it reads the latch itself."""

    def __init__(self, host: str, port: int, token: str, on_stop: Callable[[], None],
                 hosts: list[str] | None = None, origins: list[str] | None = None, console_port: int = 0,
                 on_event: Callable[[dict], None] | None = None):
        self.host, self.port = host, port
        fd, self.latch_path = tempfile.mkstemp(prefix="manway-stop-", dir=latch_dir())
        os.close(fd)
        latch_mod.create(self.latch_path)
        self.latch = latch_mod.Latch(self.latch_path)
        self._cfg = {"host": host, "port": port, "latch": self.latch_path,
                     "token_sha256": hashlib.sha256(token.encode()).hexdigest(),
                     "hosts": hosts, "origins": origins or [], "console_port": console_port}
        self._on_stop, self._on_event = on_stop, on_event or (lambda e: None)
        self.proc: subprocess.Popen | None = None
        self.restarts = 0
        self.thread_priority: str | None = None
        self.down_since: float | None = time.time()
        self.last_exit: str | None = None
        self._closing = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    # --- life -------------------------------------------------------------------------
    def start(self, timeout_s: float = 10.0) -> None:
        """Start the line and wait (``timeout_s``) until it serves; its supervisor thread
        keeps it up from then on. Raises RuntimeError if the first start fails."""
        why = self._spawn(timeout_s)
        if why is not None:
            raise RuntimeError(why)
        self._thread = threading.Thread(target=self._supervise, name="manway-stopline", daemon=True)
        self._thread.start()

    def _spawn(self, timeout_s: float) -> str | None:
        """One start of the line process: None once it is ready, else why not."""
        env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
        proc = subprocess.Popen([sys.executable, "-m", "manway.server.stopline.line"], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, env=env, close_fds=True)
        proc.stdin.write((json.dumps(self._cfg) + "\n").encode())
        proc.stdin.flush()
        fd = proc.stdout.fileno()
        got, t_end = b"", time.monotonic() + timeout_s
        while b"ready\n" not in got:
            left = t_end - time.monotonic()
            if left <= 0 or proc.poll() is not None:
                proc.kill()
                proc.wait(5)
                return f"the stop line did not start on {self.host}:{self.port} (exit {proc.returncode})"
            if select.select([fd], [], [], min(left, 0.1))[0]:
                chunk = os.read(fd, 64)
                if not chunk:
                    continue
                got += chunk
        with self._lock:
            self.proc = proc
            self.down_since = None
        return None

    def _supervise(self) -> None:
        self.thread_priority = raise_thread_priority()
        while not self._closing.is_set():
            proc = self.proc
            if proc is None:
                return
            fd = proc.stdout.fileno()
            try:
                ready = select.select([fd], [], [], 0.2)[0]
                data = os.read(fd, 4096) if ready else b"-"
            except (OSError, ValueError):
                data = b""
            if data:
                self._handle()  # a wake-up, or the periodic look at the latch
                continue
            if self._closing.is_set():
                return
            self._died(proc)

    def _handle(self) -> None:
        try:
            self._on_stop()
        except Exception:  # noqa: BLE001 - the twin applies the latch itself; keep supervising
            import logging

            logging.getLogger("manway.stopline").exception("handling a line stop failed")

    def _died(self, proc: subprocess.Popen) -> None:
        """The line's pipe closed: it died. Alarm (down), log, restart with back-off."""
        try:
            code = proc.wait(2)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait(2)
        with self._lock:
            self.proc = None
            self.down_since = time.time()
            self.last_exit = f"exit {code}" if code >= 0 else f"killed by signal {-code}"
        self._on_event({"type": "event", "name": "stop_line_down", "exit": self.last_exit})
        for k in range(10**9):
            if self._closing.wait(BACKOFF_S[min(k, len(BACKOFF_S) - 1)]):
                return
            why = self._spawn(10.0)
            if why is None:
                self.restarts += 1
                self._on_event({"type": "event", "name": "stop_line_restarted", "restarts": self.restarts,
                                "after": self.last_exit})
                self._handle()  # a stop latched while it was down (by a former line) is handled
                return
            self.last_exit = why

    def close(self) -> None:
        self._closing.set()
        proc = self.proc
        if proc is not None:
            proc.stdin.close()  # the line exits when its stdin closes
            try:
                proc.wait(3)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(3)
            proc.stdout.close()
        if self._thread is not None:
            self._thread.join(3)
        self.latch.close()
        try:
            os.unlink(self.latch_path)
        except OSError:
            pass

    # --- what the console shows ---------------------------------------------------------
    def status(self) -> dict:
        """The line's state: up (serving, its heartbeat fresh), stalled, or down."""
        with self._lock:
            proc, down_since = self.proc, self.down_since
        pid, beat_age = self.latch.line_alive()
        if proc is None:
            state = "down"
        elif beat_age > STALE_BEAT_S:
            state = "stalled"
        else:
            state = "up"
        return {"state": state, "host": self.host, "port": self.port, "pid": proc.pid if proc else None,
                "since": down_since, "restarts": self.restarts, "last_exit": self.last_exit,
                "heartbeat_age_s": beat_age if proc else None, "latched": self.latch.latched,
                "seq": self.latch.seq()}
