"""``manway bench insert``: the passage as INSERT plans it, over base offsets x as-built plants.

For each as-built geometry (the man-way's diameter, a front wall thicker than drawn: the
compartment built so, :func:`twin.plant.scene_path`) and each base offset from the
policy's pose ``BASE_POSE_C`` (along its heading, to its left, heading), on ``--targets``
attach targets drawn with ``--seed``:

1. the base is *localised* as INSERT does (``server.task.localise``): the true pose plus
   the mean noise of ``FIXES`` (40) localiser fixes (sigma 5 mm / 0.2 deg each);
2. beyond the policy's envelope (``Policy.ENVELOPE_M`` / ``ENVELOPE_DEG``) INSERT re-places
   the base first, closed-loop: modelled (:func:`_replace_into_envelope`), counted as
   ``replace`` and planned from where the base then stands (``re-placed+<method>``);
3. else the passage is planned for the base where it was localised
   (:meth:`planning.ppo_planner.PolicyPlanner.set_base`, then
   :func:`planning.passage_motion.plan_passage_motion`: the policy, its final approach,
   RRTConnect) on the *plant model* as PERCEIVE would leave it (:func:`plant_for`: the
   as-built diameter and centre height measured with their sigmas (one frame's from the 2 m
   axis view, :func:`perception.wallfit.diameter_sigma_at` / ``centre_z_sigma_at``), the
   wall's thickness unmeasured, the design's with its build tolerance; the uncertainty folded in), the policy's rollout
   (:meth:`~planning.ppo_planner.PolicyPlanner.set_plant`) and the verification at the
   console's 10 mm margin alike;
4. checked against the truth: no configuration of the path touching the as-built compartment
   with the base where it really stands (zero margin);
5. then seated as the task seats it: ATTACH itself (:class:`Seater`,
   :func:`server.task.phases.attach.attach` on a twin built as-built, the arm at the path's
   end with the dam held, the base at its true pose, the seat plate at the target: the
   close-range look, the correction, the seat's lock), success the lock (the truth) within
   the seating tolerance (``twin.constants.ATTACH_TOL_M`` / ``_DEG``). The path's end on
   the truth before ATTACH is kept beside (``insert_end_true_mm_max``).

``success`` counts 5 among all targets; ``refused``: no verified path (nothing moves);
``attach_refused``: ATTACH stopped in words, nothing released; ``unsafe``: a verified path
or an ATTACH leg that touches the truth (must be 0); ``miss``: (scored at INSERT's end
only, :func:`run_cell` without a seater) a verified path whose dam ends outside the
tolerance. ``--offsets`` runs some cells alone (each cell's noise is its own,
:func:`cell_rng`). Times are medians [ms] over a cell's plans:
``planning_ms`` the plan's tries (:attr:`PassageMotion.planning_s`, verification excluded),
``verification_ms`` the verification of the path returned alone (``PassageMotion.verify_s``:
the dense check at the 10 mm margin), ``rejected_verification_ms`` that of the tries
rejected before it (a policy path or final approach that failed verification; 0 where the
first try passed), ``outside_planning_ms`` the plan's wall time less ``planning_s`` (every
try's verification and the bookkeeping between them: the figure this bench reported as
verification before).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from manway.twin.errors import InvalidInputError

# (along [m], lateral [m], yaw [deg]) from BASE_POSE_C in its own frame
OFFSETS = ((0.0, 0.0, 0.0), (0.01, 0.0, 0.0), (0.02, 0.0, 0.0), (0.0, 0.01, 0.0), (0.0, 0.02, 0.0),
           (0.0, 0.0, 0.3), (0.0, 0.0, 0.5), (0.0, 0.0, 1.0), (0.0, 0.0, -1.0), (0.0, 0.01, 0.5),
           (0.02, -0.02, 1.0), (-0.02, 0.02, -1.0))
# a re-placement move's residual (1 sigma: along, lateral [m], heading [rad]) where the base
# lands off where it was sent: a wheeled base's slip over a short turn and drive (an assumption:
# the twin's slip model is not this bench's; INSERT re-localises after each move)
REPLACE_RESIDUAL = np.array([0.002, 0.002, np.radians(0.15)])
# name: (man-way diameter [m] or None, front wall thickness [m] or None)
GEOMETRIES = {"design_0.45": (None, None), "manway_0.36": (0.36, None), "manway_0.38": (0.38, None),
              "manway_0.40": (0.40, None), "manway_0.50": (0.50, None), "wall_+20mm": (None, 0.12)}


def _checker(model_path, base_w, margin_m: float):
    from manway.planning import passage as ps
    from manway.twin.collision import CollisionChecker
    from manway.twin.model import load_model
    from manway.twin.transforms import mat_to_quat

    scene = ps.PassageScene.nominal()
    ck = CollisionChecker(load_model(model_path), margin_m)
    b = ck.ids.compartment_body
    ck.model.body_pos[b] = scene.world_from_c[:3, 3]
    ck.model.body_quat[b] = mat_to_quat(scene.world_from_c[:3, :3])
    ck.set_base_pose(*base_w)
    ck.set_holding(True)
    return ck


def plant_for(diameter_m: float | None):
    """The plant model PERCEIVE leaves for a compartment built with a man-way ``diameter_m``
    across (None: the design's, only the pose measured): the diameter measured
    (:meth:`twin.plant_model.PlantModel.from_perception` of the wall fit's record), the
    wall's thickness the design's prior (never measured).

    What PERCEIVE's session leaves: the confirmed pose's record pools the diameter and the
    centre height over the agreeing frames (:func:`perception.active.pool_diameter`; its
    pooled sigma never under ``sqrt(POOL_CORR)`` of the best frame's, and over it only where
    the frames scatter more than their sigmas say), and a pooled diameter sigma over
    :data:`perception.active.CLOSE_LOOK_SIGMA_M` (2 mm) sends the camera 1.5 m out for a
    closer look. Its first views are from the axis at 2 m, whose one frame's diameter sigma
    (1.7 mm for 0.40 m) is under that, so no closer look is taken; the model here takes one
    such frame's sigmas (:func:`perception.wallfit.diameter_sigma_at`,
    :func:`~perception.wallfit.centre_z_sigma_at`), not the pool's smaller one: what a
    session that confirmed on two 2 m frames with no scatter is left with at worst
    (the Birge ratio's growth aside)."""
    from manway.perception.active import VIEW_AXIS_M
    from manway.perception.wallfit import centre_z_sigma_at, diameter_sigma_at
    from manway.twin import constants as c
    from manway.twin.camera import intrinsics, resolution
    from manway.twin.model import load_model
    from manway.twin.plant_model import PlantModel

    if diameter_m is None:
        return PlantModel.from_perception(c.COMPARTMENT_NOMINAL_W, None)
    # the wall fit's record as PERCEIVE's as-built fit gives it (its along-wall spread at its
    # floor), its diameter's and centre height's sigmas one frame's from the axis view
    # (perception.active.VIEW_AXIS_M, 2 m); see the docstring for what a session leaves
    model = load_model(c.SCENE_XML)
    fx = intrinsics(model, c.CAMERA_DEPTH, *resolution(model, c.CAMERA_DEPTH)).fx
    fit = {"model": "as_built", "manway_diameter_m": float(diameter_m),
           "manway_diameter_sigma_m": diameter_sigma_at(VIEW_AXIS_M, float(diameter_m), fx),
           "manway_z_sigma_m": centre_z_sigma_at(VIEW_AXIS_M, float(diameter_m), fx),
           "manway_z_m": float(c.MANWAY_CENTER_C[2]), "y_spread_m": 0.001, "seen": {}}
    return PlantModel.from_perception(c.COMPARTMENT_NOMINAL_W, fit)


def _estimate_c(base_c):
    """The localiser's standing estimate (:func:`server.task.localise.estimate`) of the base
    localised at ``base_c`` (x, y, yaw in C, the mean of :data:`~server.task.localise.FIXES`
    fixes of 5 mm / 0.2 deg each), the compartment at its nominal pose."""
    from manway.server.task.localise import FIXES, estimate
    from manway.twin import constants as c

    w = np.array(_world(base_c))
    return estimate(np.repeat(w[None], FIXES, axis=0), np.array([0.005, 0.005, np.radians(0.2)]),
                    np.array(c.COMPARTMENT_NOMINAL_W, float), (FIXES - 1) / 10)[1]


class _Job:
    """The components as ATTACH reads them here: the passage policy's job geometry alone
    (:func:`server.task.phases.attach._geometry`: the seat the look takes as its prior)."""

    def __init__(self, geometry):
        self.geometry = geometry

    def get(self, name: str):
        if name != "policy":
            raise KeyError(f"the insert bench's ATTACH has only the policy's geometry, not {name!r}")
        return self


class Seater:
    """ATTACH as the task runs it (:func:`server.task.phases.attach.attach`, the real code: the
    base localised with the twin's fixes, the close-range look at the seat, the verified move
    onto it, the seat's own lock) on a twin built as the compartment was (``model_path``), the
    run's plant model ``plant`` the one its moves are verified on (at the console's 10 mm
    margin). :meth:`seat` sets the arm where a passage ended, the dam held at the nominal
    grasp, the base where it truly stands, and the twin's seat plate where the target puts
    it (each target is the attach pose of a seat: the plate moved by the target's offset
    from the design's attach site, as drawn; the job's geometry, which ATTACH's look takes
    its prior from, moved alike); the twin's seat lock (the truth) decides seated."""

    def __init__(self, model_path, plant):
        from manway.server.task.motion import Motion
        from manway.server.task.sim import SimLoop
        from manway.twin.twin import Twin

        self.plant = plant
        # lockstep: simulated time passes only while ATTACH waits on it (as campaigns replay)
        self.sim = SimLoop(Twin(model_path), 0.0, lockstep=True)
        self._seat_pos = self.sim.twin.model.body_pos[self.sim.twin.ids.seat_body].copy()
        self.sim.start()
        self.motion = Motion(self.sim, 0.01, plant=lambda: plant)

    def close(self) -> None:
        self.sim.stop()
        with self.sim.access() as twin:
            twin.close()

    def _perceived(self, twin):
        from manway.server.task.models import ErrorRates, Frame, PerceiveResult, Pose, world
        from manway.twin.transforms import planar_of

        t = twin.compartment_transform()  # the compartment's pose as perceived: the truth's (as planned)
        return PerceiveResult(method="icp", compartment_w=world(planar_of(t)), pose_w=Pose.of(Frame.WORLD, t),
                              fitness=1.0, rmse_m=0.0, timing_ms={}, frames=1, fused_frames=0, rejected=[],
                              error_vs_twin_m=0.0, yaw_error_vs_twin_deg=0.0,
                              error_rate_pct=ErrorRates(translation_pct=0.0, orientation_pct=0.0),
                              plant_model=self.plant)

    def seat(self, q_end, true_base_c, target_c, seed: int, localised_c=None, path=None) -> dict:
        """ATTACH from the arm at ``q_end`` (6,) [rad] with the base truly at ``true_base_c``
        (x, y, yaw in C), onto the seat whose attach pose (the TCP's) is ``target_c`` (3,) [m]
        in C; ``seed``: the scene's (the localiser's and the camera's noise); ``localised_c``
        (x, y, yaw in C): where INSERT localised the base (its :data:`~server.task.localise.FIXES`
        fixes), which ATTACH fuses with its own look as the task does (None: ATTACH's alone);
        ``path`` (a :class:`~planning.trajectory.VerifiedTrajectory`): INSERT's verified path,
        ending at ``q_end``, which ATTACH backs along to look as the task does (None: none known).
        Returns ``seated`` (the seat locked the dam), the truth's error once seated [m, deg]
        or ``refused`` (ATTACH's reason, nothing released), the error where INSERT ended
        (the truth's) and ATTACH's arm legs (for the truth's collision check)."""
        import threading
        from dataclasses import replace

        from manway.planning import passage as ps
        from manway.server.task.context import PhaseContext
        from manway.server.task.models import InsertResult, Phase
        from manway.server.task.phases.attach import attach, tool_from_dam
        from manway.twin import constants as c
        from manway.twin.errors import PlanningError, VerificationError
        from manway.twin.scenario import Scenario

        shift = np.asarray(target_c, float) - ps.TARGET_SITE_C
        geometry = replace(ps.PassageGeometry.testbed(), target_site_c=np.asarray(target_c, float))
        with self.sim.access() as twin:
            twin.model.body_pos[twin.ids.seat_body] = self._seat_pos + shift  # the seat body's pose is in C
            twin.reset(scenario=Scenario(seed=int(seed), compartment_pose=c.COMPARTMENT_NOMINAL_W,
                                         robot_start=tuple(float(v) for v in _world(true_base_c))))
            twin.hold_dam_at(q_end, tool_from_dam(ps.NOMINAL_GRASP_M))
            before = twin.attach_error()
            per = self._perceived(twin)
        self.motion.trail.clear()
        results = {Phase.PERCEIVE: per}
        if localised_c is not None:
            # INSERT's record as ATTACH reads it (its base estimate alone: server.task.phases.attach.attach)
            results[Phase.INSERT] = InsertResult.model_construct(localised=_estimate_c(localised_c))
        scratch = {}
        if path is not None:  # INSERT's record of its verified path as ATTACH reads it (phases.retract.inserted_path)
            scratch["insert_plan"] = (path, None, None, None)
        ctx = PhaseContext(self.sim, self.motion, results, threading.Event(), lambda *a, **k: None,
                           {"components": _Job(geometry)}, scratch=scratch)
        out = {"insert_end_m": before[0], "insert_end_deg": before[1], "seated": False, "refused": None,
               "error_m": None, "error_deg": None}
        try:
            res = attach(ctx)
            out.update(seated=bool(res.locked), error_m=res.position_error_m, error_deg=res.angle_error_deg)
        except (VerificationError, PlanningError) as e:  # a refusal or a lock refused: nothing released
            out["refused"] = str(e)
            with self.sim.access() as twin:
                out["error_m"], out["error_deg"] = twin.attach_error()
        out["legs"] = [np.asarray(leg.qs) for leg in self.motion.trail]
        return out


def parse_offsets(text: str | None) -> list[tuple[float, float, float]]:
    """``--offsets``: base offsets ``along_m,lateral_m,yaw_deg`` separated by ``;`` (None: the
    table's :data:`OFFSETS`), e.g. ``0.02,0,0`` for one cell."""
    if not text:
        return list(OFFSETS)
    out = []
    for part in text.split(";"):
        try:
            v = tuple(float(x) for x in part.split(","))
        except ValueError:
            v = ()
        if len(v) != 3 or not np.all(np.isfinite(v)):
            raise InvalidInputError(f"an insert bench offset is along_m,lateral_m,yaw_deg (three numbers), got "
                                    f"{part!r}")
        out.append(v)
    return out


def cell_rng(seed: int, geometry: str, offset) -> np.random.Generator:
    """The noise of one cell (localisation, re-placement, ATTACH's scene), from the seed, the
    geometry and the offset alone: a cell run by itself (``--offsets``) draws what it drew in
    the whole table."""
    key = [round(1e4 * float(v)) for v in offset]
    return np.random.default_rng([int(seed), list(GEOMETRIES).index(geometry), *[2 * abs(k) + (k < 0) for k in key]])


def _median(v: list) -> float | None:
    return round(float(np.median(v)), 1) if v else None


def _world(base_c):
    from manway.planning import passage as ps

    return ps.PassageScene.nominal(tuple(base_c)).base_pose_world()


def _replace_for_clearance(ck, est_c, target, rng, sigma):
    """INSERT's re-placement after a refusal inside the envelope, as the bench models it: the
    clearest base pose within reach on the plant model (``ck``,
    :func:`server.task.phases.insert.clearest_base_c`); a refusal in words (a str) where it
    gives the attach pose less than the margin or the base stands there already; else the
    closed-loop moves: each lands :data:`REPLACE_RESIDUAL` (1 sigma) off where it was sent,
    re-localised (``sigma``, the mean of the localiser's fixes), again while the estimate is
    beyond ``REPLACE_TOL`` of the pose (at most ``REPLACE_TRIES``). Returns ``(true base,
    estimated base)`` in C, or the refusal."""
    from manway.server.task.phases.insert import REPLACE_TOL_DEG, REPLACE_TOL_M, Policy, clearest_base_c
    from manway.twin import constants as c
    from manway.twin.transforms import planar_error

    want, clear = clearest_base_c(ck, c.COMPARTMENT_NOMINAL_W, target)
    if clear < ck.margin_m:
        return (f"no base pose within reach gives the attach pose the {ck.margin_m * 1000:.0f} mm margin "
                f"(best {clear * 1000:.1f} mm)")

    def near(b):
        d = planar_error(b, want)
        return d.translation_m <= REPLACE_TOL_M and d.yaw_deg <= REPLACE_TOL_DEG

    if near(est_c):
        return f"the base stands at the clearest base pose already (attach pose clearance {clear * 1000:.1f} mm)"
    for _ in range(Policy.REPLACE_TRIES):
        true_c = want + rng.normal(0.0, 1.0, 3) * REPLACE_RESIDUAL
        est_c = true_c + rng.normal(0.0, 1.0, 3) * sigma
        if near(est_c):
            return true_c, est_c
    return f"the base re-placed {Policy.REPLACE_TRIES} times is still beyond the tolerance of the clearest pose"


def _replace_into_envelope(policy, est_c, rng, sigma):
    """INSERT's re-placement where the base is localised beyond the policy's envelope, as the
    bench models it (:meth:`server.task.phases.insert.Policy._replace_base`): moves towards
    ``BASE_POSE_C``, each landing :data:`REPLACE_RESIDUAL` (1 sigma) off where it was sent,
    re-localised (``sigma``), again until the estimate is within the envelope and half its
    distance (``policy.within_envelope`` / ``policy.offset``, the task's own rule; at most
    ``REPLACE_TRIES`` moves). Returns ``(true base, estimated base)`` in C, or the refusal in
    words where it is still beyond."""
    from manway.planning import passage as ps

    want = np.array(ps.BASE_POSE_C, float)
    est = est_c
    for _ in range(policy.REPLACE_TRIES):
        true_c = want + rng.normal(0.0, 1.0, 3) * REPLACE_RESIDUAL
        est = true_c + rng.normal(0.0, 1.0, 3) * sigma
        if policy.within_envelope(est) and policy.offset(est)[0] <= policy.ENVELOPE_M / 2:
            return true_c, est
    if policy.within_envelope(est):
        return true_c, est
    d, dyaw = policy.offset(est)
    return (f"the base re-placed {policy.REPLACE_TRIES} times is still {d * 1000:.1f} mm / {dyaw:.2f} deg from the "
            f"policy's pose (its envelope {policy.ENVELOPE_M * 1000:.0f} mm / {policy.ENVELOPE_DEG:.1f} deg)")


def run_cell(planner, model_path, offset, targets, rng, envelope, plant=None, replace: bool = True,
             seater: Seater | None = None, policy=None) -> dict:
    """One (geometry, offset) cell over ``targets`` (K, 3) [m] in C: planned and verified on
    ``plant`` (a PlantModel; None: on the as-built compartment itself), scored against the
    compartment of ``model_path`` (the truth). ``replace``: a refused passage is tried again
    after INSERT's re-placement to the clearest base pose (:func:`_replace_for_clearance`;
    counted as ``replaced+<method>``), scored with the base where it then truly stands.
    ``seater`` (a :class:`Seater` on the same as-built twin): every verified path clear of the
    truth goes on to ATTACH as the task runs it, and success is the seat's lock (the truth,
    within the seating tolerance) after ATTACH's close-range look and correction; ATTACH's
    refusals (nothing released) count as ``attach_refused``, its own legs checked on the truth
    too. None: scored where INSERT ended (the path's end through the kinematics), as before.
    ``policy`` (INSERT's :class:`~server.task.phases.insert.Policy`): a base localised beyond
    its envelope is re-placed first as INSERT does (:func:`_replace_into_envelope`; counted
    in ``replace`` and as ``re-placed+<method>``) and planned from where it then stands;
    None: such a target is counted in ``replace`` and not planned."""
    from manway.planning import passage as ps
    from manway.planning.env import tool_angle_rad
    from manway.planning.passage_motion import PLAN_TOL_DEG, PLAN_TOL_M, plan_passage_motion
    from manway.server.task.localise import FIXES
    from manway.twin import constants as c
    from manway.twin.errors import PlanningError
    from manway.twin.transforms import planar, planar_of

    true_c = planar_of(planar(*ps.BASE_POSE_C) @ planar(offset[0], offset[1], np.radians(offset[2])))
    truth = _checker(model_path, _world(true_c), 0.0)
    sigma = np.array([0.005, 0.005, np.radians(0.2)]) / np.sqrt(FIXES)
    out = {"success": 0, "refused": 0, "unsafe": 0, "miss": 0, "replace": 0, "methods": {}, "planning_ms": [],
           "verification_ms": [], "rejected_verification_ms": [], "outside_planning_ms": [], "dam_error_mm": [],
           "reasons": [], "attach_refused": 0, "insert_end_mm": [], "seated_mm": [], "attach_reasons": []}

    def checker_at(base_c):
        if plant is None:
            return _checker(model_path, _world(base_c), 0.01)
        ck = _checker(c.SCENE_XML, _world(base_c), 0.01)
        ck.apply_plant(plant)
        return ck

    def plan(ck, base_c, target):
        planner.set_base(base_c)
        planner.set_plant(plant)
        t0 = time.perf_counter()
        try:
            mo = plan_passage_motion(planner, ck, target, accept_m=PLAN_TOL_M, accept_deg=PLAN_TOL_DEG)
        finally:
            planner.set_base(ps.BASE_POSE_C)
            planner.set_plant(None)
        return mo, time.perf_counter() - t0

    for target in targets:
        est_c = true_c + rng.normal(0.0, 1.0, 3) * sigma
        d = np.hypot(*(est_c[:2] - np.array(ps.BASE_POSE_C[:2])))
        base_c, cell_truth, prefix = true_c, truth, ""
        if d > envelope[0] or abs(np.degrees(est_c[2] - ps.BASE_POSE_C[2])) > envelope[1]:
            out["replace"] += 1
            moved = None if policy is None else _replace_into_envelope(policy, est_c, rng, sigma)
            if moved is None:
                continue
            if isinstance(moved, str):
                out["refused"] += 1
                if len(out["reasons"]) < 2:
                    out["reasons"].append(moved)
                continue
            base_c, est_c = moved
            cell_truth, prefix = _checker(model_path, _world(base_c), 0.0), "re-placed+"
        ck = checker_at(est_c)
        est_used = est_c
        try:
            mo, wall = plan(ck, est_c, target)
        except PlanningError as e:
            # INSERT re-places the base once to the clearest base pose within reach and plans
            # again (server.task.phases.insert.Policy._replace_for_clearance): modelled alike
            mo = None
            moved = _replace_for_clearance(ck, est_c, target, rng, sigma) if replace else "not re-placed"
            if isinstance(moved, str):
                why = f"{moved}; refused from where it stood: {e}"
            else:
                true_c_t, est2 = moved
                try:
                    mo, wall = plan(checker_at(est2), est2, target)
                    cell_truth, prefix = _checker(model_path, _world(true_c_t), 0.0), prefix + "replaced+"
                    est_used = est2
                except PlanningError as e2:
                    why = f"refused again after re-placement: {e2}; from where it stood: {e}"
            if mo is None:
                out["refused"] += 1
                if len(out["reasons"]) < 2:
                    out["reasons"].append(why[:400])
                continue
        else:
            true_c_t = base_c
        out["planning_ms"].append(mo.planning_s * 1000)
        out["verification_ms"].append(mo.verify_s * 1000)
        out["rejected_verification_ms"].append(sum(t.get("verify_s", 0.0) for t in mo.tries[:-1]) * 1000)
        out["outside_planning_ms"].append((wall - mo.planning_s) * 1000)
        name = prefix + mo.method_used
        out["methods"][name] = out["methods"].get(name, 0) + 1
        qs = mo.trajectory.qs
        pts, rot = ps.PassageScene.nominal(tuple(true_c_t)).points_and_tool_c(qs[-1:])
        # each target stands for an attach pose (the dam held nominally): the TCP's error is the dam's
        err_m = float(np.linalg.norm(pts[0, 2] - target))
        err_deg = float(np.degrees(tool_angle_rad(rot)[0]))
        out["dam_error_mm"].append(err_m * 1000)
        if cell_truth.in_collision(qs).any():
            out["unsafe"] += 1
        elif seater is not None:
            r = seater.seat(qs[-1], true_c_t, target, int(rng.integers(2**31)), localised_c=est_used,
                            path=mo.trajectory)
            out["insert_end_mm"].append(r["insert_end_m"] * 1000)
            if any(cell_truth.in_collision(leg).any() for leg in r["legs"]):
                out["unsafe"] += 1
            elif r["seated"]:
                out["success"] += 1
                out["seated_mm"].append(r["error_m"] * 1000)
            else:
                out["attach_refused"] += 1
                if len(out["attach_reasons"]) < 2:
                    out["attach_reasons"].append(r["refused"][:400])
        elif err_m <= c.ATTACH_TOL_M and err_deg <= c.ATTACH_TOL_DEG:
            out["success"] += 1
        else:
            out["miss"] += 1
    n = len(targets)
    return {"offset": {"along_m": offset[0], "lateral_m": offset[1], "yaw_deg": offset[2]}, "targets": n,
            "success": out["success"], "success_pct": round(100.0 * out["success"] / n, 1),
            "refused": out["refused"], "unsafe": out["unsafe"], "miss": out["miss"], "replace": out["replace"],
            "methods": out["methods"], "planning_ms_median": _median(out["planning_ms"]),
            "verification_ms_median": _median(out["verification_ms"]),
            "rejected_verification_ms_median": _median(out["rejected_verification_ms"]),
            "outside_planning_ms_median": _median(out["outside_planning_ms"]),
            "dam_error_mm_max": round(max(out["dam_error_mm"]), 2) if out["dam_error_mm"] else None,
            "refusal_reasons": out["reasons"],
            "scored": "seated after ATTACH" if seater is not None else "INSERT's end",
            "attach_refused": out["attach_refused"], "attach_refusal_reasons": out["attach_reasons"],
            "insert_end_true_mm_max": round(max(out["insert_end_mm"]), 2) if out["insert_end_mm"] else None,
            "seated_mm_max": round(max(out["seated_mm"]), 2) if out["seated_mm"] else None}


def bench_insert(args) -> dict:
    """The table (module docstring); ``--targets`` (default 10), ``--seed``, ``--out``."""
    from manway.planning import passage as ps
    from manway.server.task.phases.insert import Policy
    from manway.twin import constants as c
    from manway.twin.plant import scene_path

    n = args.targets or 10
    load0 = os.getloadavg()[0]
    names = list(GEOMETRIES) if not getattr(args, "conditions", None) else args.conditions.split(",")
    bad = [g for g in names if g not in GEOMETRIES]
    if bad:
        raise InvalidInputError(f"unknown insert bench geometries {bad}; expected some of {sorted(GEOMETRIES)}")
    offsets = parse_offsets(getattr(args, "offsets", None))
    policy = Policy()
    planner = policy.planner
    targets = ps.sample_targets(np.random.default_rng(args.seed), n)
    rows = []
    t0 = time.perf_counter()
    for name in names:
        diameter, wall = GEOMETRIES[name]
        path = scene_path(manway_diameter_m=diameter, front_wall_thickness_m=wall)
        plant = plant_for(diameter)
        seater = Seater(path, plant)
        try:
            for off in offsets:
                row = {"geometry": name, **run_cell(planner, path, off, targets, cell_rng(args.seed, name, off),
                                                    (policy.ENVELOPE_M, policy.ENVELOPE_DEG), plant, seater=seater,
                                                    policy=policy)}
                rows.append(row)
                o = row["offset"]
                print(f"{name:12s} {o['along_m'] * 1000:+4.0f} mm {o['lateral_m'] * 1000:+4.0f} mm "
                      f"{o['yaw_deg']:+5.1f} deg  seated {row['success']:3d}/{n}  refused {row['refused']}  "
                      f"attach refused {row['attach_refused']}  unsafe {row['unsafe']}  replace {row['replace']}  "
                      f"{row['methods']}  plan {row['planning_ms_median']} ms  verify {row['verification_ms_median']}"
                      f" ms (outside planning {row['outside_planning_ms_median']} ms)  INSERT's end max "
                      f"{row['insert_end_true_mm_max']} mm  seated max {row['seated_mm_max']} mm",
                      file=sys.stderr, flush=True)
        finally:
            seater.close()
    ver = [r["verification_ms_median"] for r in rows if r["verification_ms_median"] is not None]
    outside = [r["outside_planning_ms_median"] for r in rows if r["outside_planning_ms_median"] is not None]
    result = {"bench": "insert", "seed": args.seed, "targets": n, "policy": policy.name,
              "planned_on": "the plant model (as-built diameter and centre height measured with their sigmas, "
                            "wall thickness the design's prior, 2 sigma folded in), for the base where it was "
                            "localised; a passage refused there is planned again after re-placing the base to the "
                            "clearest pose within reach (replaced+<method>); scored on the as-built compartment "
                            "from where the base truly stands: each path clear of it goes on to ATTACH as the task "
                            "runs it (server.task.phases.attach.attach on a twin built as-built, the seat plate at "
                            "the target), success the seat's lock (the truth) within the seating tolerance",
              "seating_tolerance": {"m": c.ATTACH_TOL_M, "deg": c.ATTACH_TOL_DEG},
              "envelope": {"m": policy.ENVELOPE_M, "deg": policy.ENVELOPE_DEG}, "rows": rows,
              "verification_ms_median_of_cells": round(float(np.median(ver)), 1) if ver else None,
              "outside_planning_ms_median_of_cells": round(float(np.median(outside)), 1) if outside else None,
              "wall_s": round(time.perf_counter() - t0, 1), "machine": "2-core shared CPU box",
              "load_1min": [round(load0, 2), round(os.getloadavg()[0], 2)]}
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        part = "" if offsets == list(OFFSETS) else "_cells"  # a run of some cells never overwrites the table
        (out / f"insert_bench_seed{args.seed}{part}.json").write_text(json.dumps(result, indent=1))
    return result
