"""The simulation loop: steps the twin in its own thread at a real-time factor.

Every access to the twin from another thread goes through :meth:`SimLoop.access`, which
holds the loop's lock; the loop holds it for one control tick of physics at most (a few
hundred microseconds), and yields to a waiting thread before the next tick even in the
as-fast-as-possible mode, so an e-stop reaches the twin within one tick.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from manway.twin import constants as c
from manway.twin.errors import StateError
from manway.twin.twin import Twin


class Cancelled(StateError):
    """A wait was cancelled (abort, e-stop or shutdown)."""


class SimLoop:
    """Owns the twin and steps it; ``tick_s`` is the control tick in simulated seconds."""

    def __init__(self, twin: Twin, realtime_factor: float = 1.0, tick_s: float = 0.01,
                 lockstep: bool = False):
        self.twin = twin
        # lockstep: the loop never steps on its own; simulated time advances only while a
        # caller waits in :meth:`wait_until` (or a controller steps it), so a run is the same
        # every time for the same commands: what campaigns use to replay a trial from its seed
        self.lockstep = bool(lockstep)
        self.lock = threading.RLock()
        self.realtime_factor = float(realtime_factor)
        self.tick_s = tick_s
        self.steps_per_tick = max(1, round(tick_s / c.TIMESTEP_S))
        self.ticks = 0
        self._waiting = 0
        self._awaiting = 0  # threads in wait_until: simulated time is awaited
        self._wake = threading.Event()  # set as a thread lets go of the twin: an idle loop steps at once
        self._count_lock = threading.Lock()
        self._tick = threading.Condition()
        self._base_until: float | None = None  # sim time when a timed base move ends
        # an e-stop request: set by any thread without waiting, applied before the next
        # physics step by whichever thread holds the lock first
        self._stop_req = threading.Event()
        self._stop_req_t = 0.0
        self._steps_since_req = 0
        self.last_stop: dict | None = None  # when the last request was applied
        # the stop line's latch (server/stopline/latch.py), read before every physics step
        self.stop_line = None
        self._line_seen = 0  # the newest line stop applied to the twin
        self._line_released = 0  # the newest released by an authorised reset
        self.last_line_stop: dict | None = None
        self._external = 0  # controllers stepping the twin themselves (see ``external``)
        self.on_step: list[Callable[[Twin], None]] = []  # called under the lock after stepping
        self.alarm: str | None = None  # a watchdog's reason to stop (e.g. the dam dropped)
        self.noise_scale = 1.0  # depth-noise scale of the camera (fault injection raises it)
        self.camera_filter: Callable | None = None  # frame -> frame, for fault injection
        self.estimate_filter: Callable | None = None  # pose estimate -> estimate, likewise
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # --- thread -------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="manway-sim", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_t = time.perf_counter()
        while not self._stop.is_set():
            if self.lockstep:
                self._stop.wait(0.05)
                continue
            idle = self._tick_once()
            if self.realtime_factor > 0:
                next_t += self.tick_s / self.realtime_factor
                delay = next_t - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
                else:
                    next_t = time.perf_counter()
            elif idle:  # as fast as possible, but nothing moves and nobody awaits the time:
                # idle time passes in real time (an idle console spun a core at 0.88), and the
                # next tick comes at once when a command (any access) may have set something going
                self._wake.wait(self.tick_s)
                self._wake.clear()
            else:  # as fast as possible: let a waiting thread take the lock before the next tick
                time.sleep(0.0005 if self._waiting else 0)

    def _tick_once(self) -> bool:
        """One control tick of physics, then the timed base move's deadline. Returns whether
        a flat-out loop (``realtime_factor`` 0) is idle: at rest, no timed base move, no
        controller stepping it and no thread awaiting simulated time."""
        with self.lock:
            if not self._external:
                self._step_checked(self.steps_per_tick)
            if self._base_until is not None and self.twin.time >= self._base_until:
                self._base_until = None
                if not self.twin.stopped:
                    self.twin.command_twist(0.0, 0.0)
            self.ticks += 1
            idle = (self.realtime_factor <= 0 and not self._awaiting and not self._external
                    and self._base_until is None and self.twin.at_rest)  # only flat out asks
        with self._tick:
            self._tick.notify_all()
        return idle

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        with self._tick:
            self._tick.notify_all()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive() and not self._stop.is_set()

    def _step_checked(self, n: int) -> None:
        """``n`` physics steps, applying a pending e-stop before each (under the lock)."""
        for _ in range(n):
            if self.stop_line is not None:
                self._check_line()
            if self._stop_req.is_set():
                self._apply_stop()
            self.twin.step(1)
            if self._stop_req.is_set():
                self._steps_since_req += 1
            for hook in self.on_step:
                hook(self.twin)

    @contextmanager
    def external(self, cancel: threading.Event | None = None) -> Iterator[LockstepTwin]:
        """Hand the stepping to a controller that steps the twin itself in its own loop
        (e.g. the navigator): the loop stops stepping, and the controller gets a
        :class:`LockstepTwin` whose every call holds the lock, whose ``step`` paces at the
        real-time factor and honours e-stops, and which raises Cancelled on ``cancel``."""
        with self.access():
            self._external += 1
        try:
            yield LockstepTwin(self, cancel)
        finally:
            with self.access():
                self._external -= 1

    # --- e-stop -------------------------------------------------------------------------
    def request_stop(self, t_received: float, wait: bool = True) -> dict | None:
        """Protective stop: flag it (no waiting), then apply it at once if the lock is free;
        else whichever thread steps the twin applies it before its next physics step, and
        (``wait``) this call takes the lock to make sure. Returns ``latency_ms``
        (``t_received``, a perf_counter time, to the zero-velocity command) and ``steps_after``
        (physics steps run between the request and the command: 0 or at most the one in
        progress), or None when it did not wait and the stop is still pending."""
        self._stop_req_t = t_received
        self._steps_since_req = 0
        self._stop_req.set()
        if self.lock.acquire(blocking=False):
            try:
                if self._stop_req.is_set():
                    self._apply_stop()
                if not self._stop_req.is_set():
                    return dict(self.last_stop)
            finally:
                self.lock.release()
        return self.stop_applied() if wait else None

    def stop_applied(self) -> dict:
        """Once the requested stop is applied (it takes the lock, at most one tick): its
        ``latency_ms`` and ``steps_after``."""
        with self.access():
            if self._stop_req.is_set():
                self._apply_stop()
            return dict(self.last_stop)

    @property
    def stop_pending(self) -> bool:
        """An e-stop was requested or applied (the twin is stopped), or the stop line holds
        one; call under access."""
        return self._stop_req.is_set() or self.twin.stopped or self.line_latched

    # --- the stop line (server/stopline) --------------------------------------------------
    def attach_stop_line(self, latch) -> None:
        """Read ``latch`` (a :class:`server.stopline.latch.Latch`) before every physics step
        from now on: a new stop there is applied as :meth:`request_stop` applies one, and
        the twin is held stopped while it is latched (until :meth:`release_line`)."""
        with self.access():
            self.stop_line = latch
            self._line_seen = self._line_released = latch.released

    @property
    def line_latched(self) -> bool:
        """The stop line holds a stop that no authorised reset has released (no lock)."""
        line = self.stop_line
        return line is not None and line.seq() > self._line_released

    def _check_line(self) -> None:  # under the lock
        seq = self.stop_line.seq()
        if seq != self._line_seen:
            self._apply_line_stop(seq)
        elif seq > self._line_released and not self.twin.stopped:  # latched: whatever lifted it, stop again
            self._base_until = None
            self.twin.stop()

    def _apply_line_stop(self, seq: int) -> None:  # under the lock
        self._base_until = None
        self.twin.stop()
        t = time.perf_counter()
        self._line_seen = seq
        self.stop_line.applied(seq, t)
        rec = self.stop_line.last()
        if rec is not None and rec.seq == seq:
            self.last_line_stop = {"seq": seq, "receive_to_latch_ms": rec.receive_to_latch_ms,
                                   "latch_to_applied_ms": (t - rec.t_latched) * 1000.0,
                                   "latency_ms": (t - rec.t_received) * 1000.0, "steps_after": 0,
                                   "applied_by": threading.current_thread().name}

    def apply_line_stop_now(self) -> bool:
        """Apply a new line stop at once if the twin is free (never waits); whether it did."""
        if self.stop_line is None or not self.lock.acquire(blocking=False):
            return False
        try:
            self._check_line()
            return True
        finally:
            self.lock.release()

    def release_line(self) -> None:
        """Release the line stops applied so far (the authorised reset; call under access).
        One latched after them, not yet applied, still stops the twin at the next step."""
        if self.stop_line is not None:
            self._line_released = self._line_seen
            self.stop_line.release(self._line_seen)

    def _apply_stop(self) -> None:  # under the lock
        self._base_until = None
        self.twin.stop()
        self.last_stop = {"latency_ms": (time.perf_counter() - self._stop_req_t) * 1000.0,
                          "steps_after": self._steps_since_req}
        self._stop_req.clear()

    # --- access -------------------------------------------------------------------------
    @contextmanager
    def access(self) -> Iterator[Twin]:
        """Hold the twin between ticks: ``with sim.access() as twin: ...``."""
        with self._count_lock:
            self._waiting += 1
        try:
            self.lock.acquire()
        finally:
            with self._count_lock:
                self._waiting -= 1
        try:
            yield self.twin
        finally:
            self.lock.release()
            self._wake.set()

    def set_base_deadline(self, sim_time_s: float | None) -> None:
        """Zero the base twist when the simulation reaches ``sim_time_s`` (call under access)."""
        self._base_until = sim_time_s

    def render_rgbd(self, noise: bool = True, noise_scale: float | None = None):
        """One D435i frame (:class:`twin.camera.RGBDFrame`) of the state now: the state is
        copied under the lock and rendered off it, on the twin's render thread, so neither
        the loop nor an e-stop waits for the renderer (~100 ms). ``camera_filter`` (fault
        injection: dropouts, frozen frames) sees every frame on its way out."""
        import copy

        with self.access() as twin:
            data = copy.copy(twin.data)
            cam = twin.camera()
            rng = twin.rng if noise else None
        scale = self.noise_scale if noise_scale is None else noise_scale
        frame = twin._render_thread().submit(cam.render, data, rng, scale).result()
        return frame if self.camera_filter is None else self.camera_filter(frame)

    def render_close(self, noise: bool = True):
        """One frame of the D435i in its close-range mode (480 x 270, depth from 0.12 m:
        :func:`twin.camera.close_range_camera`), rendered like :meth:`render_rgbd`; the
        fault filter sees it too."""
        import copy

        with self.access() as twin:
            data = copy.copy(twin.data)
            cam = twin.close_camera()
            rng = twin.rng if noise else None
        frame = twin._render_thread().submit(cam.render, data, rng, self.noise_scale).result()
        return frame if self.camera_filter is None else self.camera_filter(frame)

    def render_burst(self, count: int) -> list:
        """``count`` D435i frames of one instant of the twin, each with its own sensor noise:
        a burst from a camera standing still (what depth fusion takes), without waiting for
        the servos to settle below a micrometre. The fault filter sees every frame."""
        import copy

        with self.access() as twin:
            data = copy.copy(twin.data)
            cam = twin.camera()
            rng = twin.rng
        pool = twin._render_thread()
        frames = [pool.submit(cam.render, data, rng, self.noise_scale).result() for _ in range(count)]
        return frames if self.camera_filter is None else [self.camera_filter(f) for f in frames]

    def raise_alarm(self, reason: str) -> None:
        """Stop the motion (hold, no latch) and make every wait fail with ``reason``, until
        :meth:`clear_alarm` (the task's reset). Call under the lock (e.g. from an on_step hook)."""
        if self.alarm is None:
            self.alarm = reason
            self.halt()

    def clear_alarm(self) -> None:
        self.alarm = None

    @property
    def base_busy(self) -> bool:
        """A timed base move is in progress or the base has not come to rest (under access)."""
        return self._base_until is not None or bool(abs(self.twin.state().base_twist).max() > 1e-6)

    def halt(self) -> None:
        """Hold the arm where it is and zero the base twist (no latch); call under access."""
        self._base_until = None
        self.twin.hold()
        if not self.twin.stopped:
            self.twin.command_twist(0.0, 0.0)

    def wait_until(self, done: Callable[[Twin], bool], timeout_sim_s: float,
                   cancel: threading.Event | None = None) -> float:
        """Block until ``done(twin)`` (checked every tick under the lock); returns the
        simulated time it took. Raises Cancelled on ``cancel`` or an e-stop, StateError on
        timeout (simulated seconds)."""
        with self._count_lock:
            self._awaiting += 1
        try:
            return self._wait_until(done, timeout_sim_s, cancel)
        finally:
            with self._count_lock:
                self._awaiting -= 1

    def _wait_until(self, done: Callable[[Twin], bool], timeout_sim_s: float,
                    cancel: threading.Event | None) -> float:
        with self.access() as twin:
            t0 = twin.time
        while True:
            with self.access() as twin:
                if twin.stopped:
                    raise Cancelled("the twin was stopped (e-stop)")
                if self.alarm is not None:
                    raise StateError(self.alarm)
                if done(twin):
                    return twin.time - t0
                if twin.time - t0 > timeout_sim_s:
                    raise StateError(f"timed out after {timeout_sim_s:.1f} s of simulated time")
            if cancel is not None and cancel.is_set():
                raise Cancelled("cancelled")
            if not self.running:
                raise Cancelled("the simulation loop stopped")
            if self.lockstep:
                self._tick_once()
            else:
                with self._tick:
                    self._tick.wait(timeout=0.1)


class LockstepTwin:
    """The loop's twin for a controller that steps it itself; see :meth:`SimLoop.external`."""

    def __init__(self, sim: SimLoop, cancel: threading.Event | None):
        self._sim, self._cancel = sim, cancel
        self._next_t = time.perf_counter()

    def step(self, n: int = 1) -> None:
        sim = self._sim
        if (self._cancel is not None and self._cancel.is_set()) or not sim.running:
            raise Cancelled("cancelled")
        with sim.lock:
            if sim.twin.stopped:
                raise Cancelled("the twin was stopped (e-stop)")
            if sim.alarm is not None:
                raise StateError(sim.alarm)
            sim._step_checked(int(n))
            sim.ticks += 1
        with sim._tick:
            sim._tick.notify_all()
        if sim.realtime_factor > 0:
            self._next_t += n * c.TIMESTEP_S / sim.realtime_factor
            delay = self._next_t - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            else:
                self._next_t = time.perf_counter()
        else:
            time.sleep(0.0005 if sim._waiting else 0)

    def cancelled(self) -> bool:
        """Whether the controller must stop now (no lock: what a planner polls): cancelled,
        an e-stop requested or applied, or the loop stopped."""
        sim = self._sim
        return ((self._cancel is not None and self._cancel.is_set()) or sim._stop_req.is_set()
                or sim.twin.stopped or sim.line_latched or not sim.running)

    def __getattr__(self, name: str):
        value = getattr(self._sim.twin, name)
        if not callable(value):
            return value
        lock = self._sim.lock

        def locked(*args, **kwargs):
            with lock:
                return value(*args, **kwargs)
        return locked
