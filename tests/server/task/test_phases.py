"""The phase adapters on a real console: PICK from the IRM's base pose, INSERT's scene
check, ATTACH and RETRACT. PERCEIVE's result is stood in for by the twin's own compartment
pose here (perception is tested in tests/perception); everything downstream is real."""

import threading

import numpy as np
import pytest

from manway.planning.passage import BASE_POSE_C, HOME_Q
from manway.server.task.context import PhaseContext
from manway.server.task.localise import FIXES
from manway.server.task.models import InsertResult, Phase, PickResult
from manway.server.task.phases.attach import attach
from manway.server.task.phases.retract import retract
from manway.twin import constants as c
from manway.twin.errors import StateError, VerificationError
from tests.server.task.conftest import at_base

B_OPT_C = (-0.938, 0.002, np.deg2rad(5.5))  # the IRM's b_opt for the nominal layout


def ctx_for(con, results):
    return PhaseContext(con.sim, con.motion, results, threading.Event(), lambda *a, **k: None,
                        {"components": con.components})


def test_pick_takes_the_dam_and_insert_checks_its_scene(console):
    if not console.components.status()["pick"]["available"]:
        pytest.skip(console.components.status()["pick"]["reason"])
    results = at_base(console, B_OPT_C)
    ctx = ctx_for(console, results)
    out = console.components.get("pick")(ctx)
    assert isinstance(out, PickResult) and out.dam_state == "held" and out.seal_gap_m <= c.SEAL_MAX_GAP_M
    # the grasp as measured at the seal: the dam's centre beyond the cups by half its thickness and the gap
    assert out.grasp_offset_m[2] == pytest.approx(c.DAM_SIZE_M[2] / 2 + out.seal_gap_m, abs=0.0015)
    ctx.results[Phase.PICK] = out
    with console.sim.access() as twin:
        s = twin.state()
    assert s.sealed and np.allclose(s.q_ref, HOME_Q, atol=1e-6) and np.allclose(s.q, HOME_Q, atol=0.03)
    if not console.components.status()["policy"]["available"]:
        return
    # INSERT: re-places the base at the policy's pose if needed, then the verified passage
    ins = console.components.get("policy")(ctx)
    assert isinstance(ins, InsertResult) and ins.verification.min_clearance_m >= ins.verification.margin_m
    with console.sim.access() as twin:
        assert twin.dam_state() == "held" and not twin.arm_moving
        err_m, err_deg = twin.attach_error()
    assert err_m == pytest.approx(ins.attach_error_m, abs=1e-3)
    assert err_deg == pytest.approx(ins.attach_error_deg, abs=0.05)  # the arm still settles by hundredths
    # planned from the base as localised, on that model: the plan ends on the target
    assert ins.localised is not None and ins.planned_tcp_error_m <= 0.0015 and ins.planned_tcp_angle_deg <= 0.5
    ctx.results[Phase.INSERT] = ins
    out = attach(ctx)  # measured again at the seat; locked only within the seating tolerance
    assert out.locked and out.position_error_m <= c.ATTACH_TOL_M and out.angle_error_deg <= c.ATTACH_TOL_DEG
    assert out.estimated_error_m <= c.ATTACH_TOL_M and out.localised.fixes == 2 * FIXES  # fused: the base stood
    # measured against the seat as the close-range look saw it: the plate's long edge, and
    # INSERT's end as the twin has it within 2 mm (the pose chain alone is blind to the compartment's error)
    look = out.seat_look
    assert look is not None and look.points >= 2000 and {"+y", "-y"} & set(look.edges)
    assert abs(look.measured_error_m - ins.attach_error_m) < 0.002


def test_attach_refuses_without_the_dam_and_retract_goes_home(console):
    ctx = ctx_for(console, {})
    with pytest.raises(VerificationError, match="attach needs the dam held by the gripper; it is on_stand"):
        attach(ctx)
    q = list(HOME_Q)
    q[0] = 0.4
    console.motion.move_joints(q)
    console.motion.wait_idle(10.0)
    out = retract(ctx)
    assert out.reversed is None
    assert out.home.q_reached == pytest.approx(console.sim.twin.keyframe_arm_q("home").tolist(), abs=5e-3)


def test_the_policy_envelope_compares_headings_wrapped_and_refuses_in_words(console):
    """The base's heading in C is compared with the policy's wrapped: 0.5 deg across
    +-180 deg is within the envelope, not 359.5 deg off; beyond it, the refusal names the
    offset and the limit."""
    if not console.components.status()["policy"]["available"]:
        pytest.skip(console.components.status()["policy"]["reason"])
    policy = console.components.get("policy")
    x_c, y_c = -1.6, 0.0
    policy.base_pose_c = np.array([x_c, y_c, np.pi - np.radians(0.25)])
    try:
        with console.sim.access() as twin:
            policy._check_scene(twin, np.array([x_c, y_c, -np.pi + np.radians(0.25)]))  # raises if unwrapped
            with pytest.raises(StateError, match=r"stands 0\.0 mm / 2\.00 deg from .* within 30 mm / 1\.5 deg"):
                policy._check_scene(twin, np.array([x_c, y_c, np.pi - np.radians(2.25)]))
            with pytest.raises(StateError, match=r"stands 31\.0 mm / 0\.00 deg"):
                policy._check_scene(twin, np.array([x_c + 0.031, y_c, np.pi - np.radians(0.25)]))
    finally:
        policy.base_pose_c = np.array(BASE_POSE_C)


@pytest.mark.slow
def test_beyond_the_envelope_insert_re_places_the_base_closed_loop_then_plans_from_where_it_stands(console):
    """The base 45 mm off the policy's pose across its heading and 2 deg turned (beyond
    the 30 mm / 1.5 deg envelope): INSERT moves it, re-localises, again if need be, and
    plans the passage for the pose it then measured."""
    if not all(console.components.status()[k]["available"] for k in ("pick", "policy")):
        pytest.skip("pick or policy component not available")
    ctx = ctx_for(console, at_base(console, B_OPT_C))
    ctx.results[Phase.PICK] = console.components.get("pick")(ctx)
    with console.sim.access() as twin:
        twin.slip_base(0.0, 0.045, np.radians(2.0))  # after PICK, as wheels slip
    console.motion.wait_idle(5.0)
    policy = console.components.get("policy")
    ins = policy(ctx)
    rep = ins.replaced_base
    assert rep is not None and 1 <= len(rep.tries) <= policy.REPLACE_TRIES
    assert np.hypot(ins.base_before_c.x_m - B_OPT_C[0], ins.base_before_c.y_m - B_OPT_C[1]) > policy.ENVELOPE_M
    last = rep.tries[-1].after
    assert policy.within_envelope(last.pose_c.array()) and ins.localised == last
    assert ins.planned_base_c == last.pose_c and ins.planned_tcp_error_m <= 0.0015
    with console.sim.access() as twin:
        truth = policy.base_in_c(twin)
    assert np.hypot(*(truth[:2] - last.pose_c.array()[:2])) < 5 * last.sigma_xy_m  # measured, not assumed


@pytest.mark.slow
def test_a_passage_refused_inside_the_envelope_re_places_the_base_to_the_clearest_pose_closed_loop(console):
    """INSERT refused from where the base stands (20 mm to the side, inside the envelope):
    the base pose within reach whose attach pose clears the plant model most is chosen, the
    base moved there by verified moves and re-localised until within the tighter tolerance;
    the record holds each move and the estimate it ended at, measured, not assumed."""
    from manway.server.task.localise import localise
    from manway.server.task.phases.insert import REPLACE_TOL_DEG, REPLACE_TOL_M, clearest_base_c
    from manway.twin.errors import PlanningError
    from manway.twin.transforms import planar_error

    if not console.components.status()["policy"]["available"]:
        pytest.skip(console.components.status()["policy"]["reason"])
    start = (BASE_POSE_C[0], BASE_POSE_C[1] + 0.02, BASE_POSE_C[2])
    ctx = ctx_for(console, at_base(console, start))
    policy = console.components.get("policy")
    comp = ctx.result(Phase.PERCEIVE).compartment_w.array()
    _, est = localise(ctx.sim, comp, ctx.scratch, ctx.cancel)
    assert policy.within_envelope(est.pose_c.array())
    target = np.asarray(policy.passage.TARGET_SITE_C, float)
    with console.motion.exclusive(comp) as checker:
        want, clear = clearest_base_c(checker, comp, target, policy.base_pose_c)
    assert clear > checker.margin_m  # the attach pose clears the design by more than the margin there
    rec, _, now = policy._replace_for_clearance(ctx, comp, est, target, "refused (as given)")
    assert 1 <= len(rec.tries) <= policy.REPLACE_TRIES and rec.to_c == now.pose_c
    d = planar_error(now.pose_c.array(), want)
    assert d.translation_m <= REPLACE_TOL_M and d.yaw_deg <= REPLACE_TOL_DEG
    with console.sim.access() as twin:
        truth = policy.base_in_c(twin)
    assert np.hypot(*(truth[:2] - now.pose_c.array()[:2])) < 5 * now.sigma_xy_m + 0.002
    # standing there now, a second refusal is not followed by another move: refused in words
    with pytest.raises(PlanningError, match="already stands at the clearest base pose"):
        policy._replace_for_clearance(ctx, comp, now, target, "refused again")
