"""The simulation loop: e-stop by flag before the next physics step, and a controller that
steps the twin itself (the real navigator) through ``SimLoop.external``."""

import threading
import time

import numpy as np
import pytest

from manway.planning.navigation import Navigator
from manway.server.task.sim import SimLoop
from manway.twin.errors import StateError
from manway.twin.twin import Twin


@pytest.fixture
def sim():
    loop = SimLoop(Twin(), realtime_factor=0.0)
    loop.start()
    yield loop
    loop.stop()
    loop.twin.close()


def _comp(twin):
    t = twin.compartment_transform()
    return np.array([t[0, 3], t[1, 3], np.arctan2(t[1, 0], t[0, 0])])


def test_stop_request_lands_within_one_physics_step(sim):
    with sim.access() as twin:
        q = twin.state().q
        q[0] += 1.0
        twin.move_joints(q, 0.3)
    time.sleep(0.05)
    stop = sim.request_stop(time.perf_counter())
    assert stop["steps_after"] <= 1 and stop["latency_ms"] >= 0
    with sim.access() as twin:
        assert twin.stopped and not twin.arm_moving
        assert np.allclose(twin.state().base_twist, 0)


def test_external_controller_drives_and_the_loop_waits(sim):
    with sim.access() as twin:
        start = twin.base_pose()
        comp = _comp(twin)
    goal = start + np.array([0.4, 0.0, 0.0])
    with sim.external() as tw:
        ticks = sim.ticks
        res = Navigator(tw, settle_s=0.2, max_corrections=2).drive_to(goal, comp)
    assert res.translation_error_m < 0.02 and not res.contacts
    assert sim.ticks > ticks  # the controller's steps count as the loop's ticks
    with sim.access() as twin:
        assert np.linalg.norm(twin.base_pose()[:2] - goal[:2]) < 0.02


def test_estop_during_an_external_drive_cancels_it():
    sim = SimLoop(Twin(), realtime_factor=1.0)  # real time: the drive lasts seconds
    sim.start()
    with sim.access() as twin:
        start, comp = twin.base_pose(), _comp(twin)
    err = []

    def drive():
        try:
            with sim.external() as tw:
                Navigator(tw, settle_s=0.2).drive_to(start + np.array([1.0, 0.0, 0.0]), comp)
        except Exception as e:  # noqa: BLE001
            err.append(e)

    th = threading.Thread(target=drive)
    th.start()
    time.sleep(0.3)
    stop = sim.request_stop(time.perf_counter())
    th.join(10)
    assert not th.is_alive() and len(err) == 1 and isinstance(err[0], StateError)  # Cancelled is one
    assert "stopped" in str(err[0])
    assert stop["steps_after"] <= 1
    with sim.access() as twin:
        assert twin.stopped and np.allclose(twin.state().base_twist, 0)
    sim.stop()
    sim.twin.close()


def test_render_off_the_lock_lets_the_loop_run(sim):
    import threading

    waits = []
    done = threading.Event()

    def probe():  # how long an e-stop would wait for the lock while the frame renders
        while not done.is_set():
            t0 = time.perf_counter()
            with sim.access():
                waits.append(time.perf_counter() - t0)
            time.sleep(0.002)
    sim.render_rgbd()  # the renderer's first frame builds its context
    th = threading.Thread(target=probe)
    th.start()
    t0 = time.perf_counter()
    frame = sim.render_rgbd()
    render_s = time.perf_counter() - t0
    done.set()
    th.join()
    assert frame.color.shape == (720, 1280, 3) and frame.depth.shape == (720, 1280)
    print(f"render {render_s * 1000:.0f} ms, longest lock wait {max(waits) * 1000:.1f} ms")
    assert max(waits) < render_s / 2


def test_the_stop_lines_latch_is_applied_before_a_step_and_held_until_released(tmp_path):
    """The latch (server/stopline/latch.py) written as the line writes it: the next physics
    step stops the twin; whatever lifts the twin's stop, the next step stops it again, until
    release_line; a stop latched after the release stops it anew."""
    from manway.server.stopline import latch as latch_mod
    from manway.server.task.sim import SimLoop
    from manway.twin.twin import Twin

    path = str(tmp_path / "latch")
    latch_mod.create(path)
    line, console_side = latch_mod.Latch(path), latch_mod.Latch(path)
    twin = Twin()
    try:
        sim = SimLoop(twin, realtime_factor=0.0, lockstep=True)
        sim.attach_stop_line(console_side)
        with sim.access():
            sim._step_checked(1)
            assert not twin.stopped
            line.latch(time.perf_counter(), False, "127.0.0.1:1")
            assert sim.line_latched and sim.stop_pending
            sim._step_checked(1)
            assert twin.stopped and sim.last_line_stop["seq"] == 1
            assert console_side.applied_record()[0] == 1
            twin.release_stop()  # e.g. a scene reset lifted it: the latch still holds
            sim._step_checked(1)
            assert twin.stopped
            sim.release_line()
            twin.release_stop()
            sim._step_checked(3)
            assert not twin.stopped and not sim.line_latched and line.released == 1
            line.latch(time.perf_counter(), True, "127.0.0.1:2")
            sim._step_checked(1)
            assert twin.stopped and sim.last_line_stop["seq"] == 2
    finally:
        twin.close()
        line.close()
        console_side.close()


def test_as_fast_as_possible_steps_idle_time_in_real_time_but_never_a_motion():
    """At ``realtime_factor=0`` a tick reports the loop idle (and the loop then passes the
    time in real time) only at rest with nothing commanded and nobody awaiting simulated
    time: an arm move, a timed base move and a thread in ``wait_until`` each keep it going
    as fast as the CPU allows, and the move still ends where it was sent."""
    loop = SimLoop(Twin(), realtime_factor=0.0, lockstep=True)  # the test (and wait_until) tick it
    loop.start()
    try:
        assert any(loop._tick_once() for _ in range(500))  # the scene settles (within 5 s), then it idles
        q = loop.twin.state().q
        q[0] += 0.2
        loop.twin.move_joints(q, 0.3)
        assert loop._tick_once() is False  # the arm's profile runs
        while loop.twin.arm_moving:
            loop._tick_once()
        while not loop._tick_once():  # the arm settles, then idle
            pass
        assert abs(loop.twin.state().q[0] - q[0]) < 1e-3
        loop.twin.command_twist(0.2, 0.0)
        loop.set_base_deadline(loop.twin.time + 0.2)
        assert loop._tick_once() is False
        seen = []
        until = loop.twin.time + 20.0
        waiter = threading.Thread(target=lambda: seen.append(loop.wait_until(lambda t: t.time > until, 30.0)))
        waiter.start()
        while not loop._awaiting:
            time.sleep(0.001)
        assert loop._tick_once() is False  # awaited: not idle, whatever the twin does
        waiter.join(60)
        assert seen and loop._tick_once() is True
    finally:
        loop.stop()
        loop.twin.close()
