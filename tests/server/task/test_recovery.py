"""Recovery from a stop, with the real components in lockstep: an e-stop in every moving
phase of one run, each followed by Reset and a verified recovery that brings the arm home
with the dam accounted for, then a resume; the run ends DONE with no contact at all."""

import threading
import time

import numpy as np
import pytest

from manway.campaign.trials import ContactMonitor
from manway.server.settings import Settings
from manway.server.task.components import load_components
from manway.server.task.console import Console
from manway.twin.errors import StateError
from manway.twin.transforms import planar


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    path = tmp_path_factory.mktemp("recovery") / "runs.sqlite3"
    con = Console(Settings(realtime_factor=0.0, lockstep=True, viewer=False, db_path=str(path), token="t" * 20),
                  load_components("hybrid"))
    if not all(con.components.status()[k]["available"] for k in ("perception", "pick", "policy", "navigation")):
        con.close()
        pytest.skip("the trained components are not all installed")
    con.start()
    con.monitor = ContactMonitor()
    con.sim.on_step.append(con.monitor)
    yield con
    con.close()


def depth_c(con, twin) -> float:
    """How far the TCP is past the man-way's front face [m] (the perceived compartment)."""
    t_wc = planar(*con.machine.results["PERCEIVE"].compartment_w.array())
    return float((twin.state().tcp_pos - t_wc[:3, 3]) @ t_wc[:3, 0])


def stop_when(con, phase: str, pred) -> threading.Event:
    """E-stop (as the REST route does, from another thread) the first time ``pred(twin)``
    holds in ``phase``; the returned event is set once the stop is sent."""
    seen, sent = threading.Event(), threading.Event()

    def hook(twin):
        if not seen.is_set() and con.machine.state.value == phase and pred(twin):
            seen.set()

    def stopper():
        seen.wait(600)
        con.estop(time.perf_counter())
        con.sim.on_step.remove(hook)
        sent.set()

    con.sim.on_step.append(hook)
    threading.Thread(target=stopper, daemon=True).start()
    return sent


def stopped_in(con, phase: str, sent: threading.Event) -> dict:
    m = con.machine
    assert sent.wait(300) and m.wait(60)
    assert m.state.value == "ESTOP" and m.interrupted["phase"] == phase
    snap = con.reset()  # the latch released: the run stays where it stopped, nothing moves
    assert snap.state == "STOPPED" and snap.interrupted.phase == phase
    m.wait_offers(60)
    return {o.action: o.model_dump() for o in m.snapshot().recoveries}


def recover(con, action: str) -> dict:
    con.task_recover(action)
    assert con.machine.wait(300)
    return con.machine.snapshot().model_dump()


@pytest.mark.slow
def test_a_stop_in_every_moving_phase_is_recovered_home_then_resumed_to_done(console):
    con, m = console, console.machine
    con.reset_scene(21)
    con.monitor.ticks = 0
    home = np.array([0.0, -0.349066, 2.443461, 0.0, -0.349066, -1.570796])

    sent = stop_when(con, "PERCEIVE", lambda t: t.arm_moving and np.max(np.abs(t.state().q - home)) > 0.05)
    con.task_run(wait=False)
    offers = stopped_in(con, "PERCEIVE", sent)
    assert offers["retract"]["available"] and not offers["put_back"]["available"]
    t = recover(con, "retract")
    assert t["state"] == "STOPPED" and t["situation"]["arm_home"] and t["situation"]["dam"] == "on_stand"

    sent = stop_when(con, "NAVIGATE", lambda t: abs(t.state().base_twist[0]) > 0.05)
    recover(con, "resume")  # PERCEIVE again, then on
    offers = stopped_in(con, "NAVIGATE", sent)
    assert offers["resume"]["available"] and offers["resume"]["phases"][0] == "NAVIGATE"

    # PICK, stopped after the seal: the dam is held out of its stand; it goes back on it
    sent = stop_when(con, "PICK", lambda t: t.arm_moving and t.dam_state() == "held")
    recover(con, "resume")
    offers = stopped_in(con, "PICK", sent)
    assert offers["put_back"]["available"], offers["put_back"]["why"]
    t = recover(con, "put_back")
    assert t["situation"]["dam"] == "on_stand" and t["situation"]["arm_home"]

    # INSERT, stopped with the dam in the man-way: Reset refuses, the retract brings it home
    sent = stop_when(con, "INSERT", lambda t: t.arm_moving and depth_c(con, t) > 0.05)
    assert recover(con, "resume")["state"] != "FAULT"  # PICK afresh, then INSERT
    offers = stopped_in(con, "INSERT", sent)
    assert m.snapshot().situation.arm_in_manway
    with pytest.raises(StateError, match="the arm is in the man-way with the dam held"):
        con.reset()
    assert offers["retract"]["available"] and offers["retract"]["detail"]["min_clearance_m"] >= 0.01
    assert not offers["put_back"]["available"] and "retract first" in offers["put_back"]["why"]
    t = recover(con, "retract")
    assert t["situation"]["arm_home"] and t["situation"]["dam"] == "held" and not t["situation"]["arm_in_manway"]
    with con.sim.access() as twin:
        assert np.max(np.abs(twin.state().q - home)) < 0.01

    # INSERT again from home (re-planned), stopped deep in the man-way, resumed along the rest of its path
    sent = stop_when(con, "INSERT", lambda t: t.arm_moving and depth_c(con, t) > 0.25)
    recover(con, "resume")
    offers = stopped_in(con, "INSERT", sent)
    assert offers["resume"]["detail"]["how"] == "the rest of the verified passage from here"
    sent = stop_when(con, "RETRACT", lambda t: t.arm_moving and depth_c(con, t) > 0.0)
    recover(con, "resume")
    assert m.results["INSERT"].resumed.points > 0
    offers = stopped_in(con, "RETRACT", sent)
    assert not offers["retract"]["available"]  # the dam is on the seat: the way back is RETRACT itself
    t = recover(con, "resume")
    assert t["state"] == "DONE" and t["situation"]["arm_home"] and t["situation"]["dam"] == "attached"
    assert con.monitor.ticks == 0, con.monitor.first
    assert con.reset().state == "IDLE"


def test_one_recovery_is_recommended_safest_first_with_why():
    from manway.server.task.recovery import recommend

    def offers(*available):
        return [{"action": a, "available": a in available} for a in ("resume", "retract", "put_back")]

    inside = {"arm_in_manway": True}
    o = offers("resume", "retract")
    recommend(o, inside, {"cause": "e-stop"})
    assert [x.get("recommended", False) for x in o] == [False, True, False] and "man-way" in o[1]["because"]
    o = offers("resume", "put_back")
    recommend(o, {"arm_in_manway": False}, {"cause": "fault"})
    assert o[2]["recommended"] and "fault" in o[2]["because"] and not o[0].get("recommended")
    o = offers("resume", "put_back")
    recommend(o, {"arm_in_manway": False}, {"cause": "operator"})
    assert o[0]["recommended"] and not o[2].get("recommended")
    o = offers()
    recommend(o, inside, None)
    assert not any(x.get("recommended") for x in o)
