"""ATTACH: look at the seat at close range, put the dam on it, lock it within the seating tolerance.

The seat takes a segment within :data:`twin.constants.ATTACH_TOL_M` / ``ATTACH_TOL_DEG``
(3 mm / 1 deg: the dam's seal ring must stay on the nozzle's face and its locking pins
engage; see ``twin/constants.py``). The pose chain INSERT planned on (the base as
localised, the compartment as PERCEIVE fitted it) is good to a few millimetres only: the
perceived compartment alone was off by up to 5.7 mm at the seat on an as-built man-way,
and an estimate of the dam's error along the same chain cannot see that (campaign seeds
62x00: estimated 0.1-1.5 mm, true 3-6 mm). So before releasing, ATTACH measures the seat
against the arm itself:

1. it backs the dam off the seat to a look pose (:data:`LOOK_POSES_M`) and takes one
   D435i frame in its close-range mode (depth from 0.12 m:
   :func:`twin.camera.close_range_camera`), corrected with the run's camera check. The way
   out is INSERT's own verified path reversed (:func:`look_along_path`: to its point
   :data:`LOOK_BACK_M` back along the tool axis; else :func:`out_along_path`: as far as the
   look distance), then a short straight move onto the look pose (else the path's point
   itself); only without such a way, today's straight joint move from the attach pose. A
   straight back-off from the attach pose is checked at the margin past the rim again, and
   on a narrowed opening link 5 came within it (Ø0.40, seed 81700: 11 of 12 cells 7/8);
   every leg is verified at the motion's margin before any runs;
2. :func:`perception.seatfit.fit_seat` fits the seat plate's face and two of its edges in
   the camera frame; the camera's pose on the tool and the arm's measured joints through
   the kinematics put the seat in the arm's base frame (the base and the compartment's pose
   drop out);
3. the dam's attach pose follows from the seat and the grasp PICK measured; one verified
   joint move from the look pose onto its IK (back in the way it went out, then straight
   from where INSERT ended; at most :data:`CORRECT_MAX_M` /
   :data:`CORRECT_MAX_DEG` from where INSERT ended, else a FAULT that names the numbers);
4. the dam's error is measured again from the joints reached against the seat as seen,
   and beyond the tolerance it is a FAULT with its numbers, nothing released.

The seat's own lock (``Twin.try_attach``, the truth) decides what *seated* is, with the
same tolerance: a lock it refuses is a FAULT too, the vacuum kept on.
"""

from __future__ import annotations

import numpy as np

from manway.server.task.context import PhaseContext
from manway.server.task.models import AttachResult, Phase, SeatCorrection, SeatLook
from manway.server.task.phases.common import component, run_seat
from manway.twin import constants as c
from manway.twin.errors import NotFoundError, PlanningError, VerificationError
from manway.twin.plant_model import SeatedSegment

CORRECT_MAX_M, CORRECT_MAX_DEG = 0.015, 3.0  # a correction larger than this is no small move: refuse
CORRECT_SPEED = 0.05  # fraction of the velocity limits for the moves at the seat
# the tool backed off the attach pose to look, in the order tried (the next where one is not
# verified): from 80-100 mm the camera sees the plate's long edge beside the dam and its short
# end (measured: seatfit within 0.7 mm and 0.02 deg of the truth); from 65 mm the long edge only
LOOK_POSES_M = ((0.08, 0.015), (0.08, 0.0), (0.065, 0.0))  # (back along the tool axis, across along its y)
# the look from INSERT's own path (look_along_path): the point that far back along the tool axis,
# else the nearest within the range the fit was measured over (65-100 mm, 15 mm across)
LOOK_BACK_M, LOOK_ALONG_M, LOOK_ACROSS_MAX_M, LOOK_TILT_MAX_DEG = 0.08, (0.065, 0.10), 0.02, 2.0
LOOK_FRAMES = 8  # still frames fused for the look (as PERCEIVE fuses 8 when single frames fail)
TOOL_FROM_DAM_R = np.diag([1.0, -1.0, -1.0])  # the dam's axes in the tool frame as gripped (planning.pick)
FLIP_Z = np.diag([-1.0, -1.0, 1.0])  # the dam's footprint is the same turned 180 deg about its normal


def grasp_of(ctx: PhaseContext) -> np.ndarray:
    """(3,) the held dam's centre in the tool frame [m] as PICK measured it (nominal without
    a PICK in this run)."""
    from manway.planning import passage as ps

    pick = ctx.results.get(Phase.PICK)
    return ps.NOMINAL_GRASP_M.copy() if pick is None else np.array(pick.grasp_offset_m, float)


def _geometry(ctx: PhaseContext):
    """The passage policy's geometry (a site's own policy's seat), None: the testbed's."""
    try:
        return getattr(component(ctx, "policy"), "geometry", None)
    except Exception:  # noqa: BLE001 - no components (a test's bare context): the testbed's
        return None


def measured_error(base_c: np.ndarray, q: np.ndarray, grasp_m: np.ndarray,
                   shift_c: np.ndarray | None = None, geometry=None) -> tuple[float, float]:
    """The dam's error to its attach pose along the pose chain: position [m] of its centre
    and the tool's angle [deg] to the attach orientation, from the joints ``q`` (6,) [rad]
    through the kinematics with the base at ``base_c`` (x, y, yaw in C, as localised) and
    the dam at ``grasp_m`` in the tool frame (PICK's measurement), the seat where the
    perceived compartment has it."""
    from manway.planning import passage as ps

    pts, rot = ps.PassageScene.nominal(tuple(base_c)).points_and_tool_c(np.asarray(q, float))
    tcp, r = pts[0, 2], rot[0]
    if shift_c is not None:  # seat k: the tool carried back onto the job's seat, where dam_error measures
        r_s, t_s = shift_c[:3, :3], shift_c[:3, 3]
        tcp, r = r_s.T @ (tcp - t_s), r_s.T @ r
    return ps.dam_error(tcp, r, grasp_m, geometry)


def tool_from_dam(grasp_m: np.ndarray) -> np.ndarray:
    """(4, 4) the held dam's pose in the tool frame: its centre at ``grasp_m`` [m], its axes as gripped."""
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = TOOL_FROM_DAM_R, grasp_m
    return t


def dam_on_seat(flip: bool = False) -> np.ndarray:
    """(4, 4) the dam's attach pose in the seat frame: its centre the standoff plus half its
    thickness out of the face, its axes the seat's (``flip``: turned 180 deg about the normal)."""
    t = np.eye(4)
    t[:3, :3] = FLIP_Z if flip else np.eye(3)
    t[2, 3] = c.SEAT_STANDOFF_M + c.DAM_SIZE_M[2] / 2
    return t


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(a.T @ b) - 1.0) / 2.0, -1.0, 1.0))))


def seat_error(arm_seat: np.ndarray, q: np.ndarray, grasp_m: np.ndarray) -> tuple[float, float]:
    """The dam's error to its attach pose on the seat at ``arm_seat`` (4 x 4, arm base
    frame, as measured): position [m] of its centre and angle [deg], from the joints ``q``
    (6,) [rad] through the kinematics and the grasp ``grasp_m``."""
    from manway.twin.kinematics import tcp_pose

    dam = tcp_pose(np.asarray(q, float)[None])[0] @ tool_from_dam(grasp_m)
    errs = []
    for flip in (False, True):
        want = arm_seat @ dam_on_seat(flip)
        errs.append((float(np.linalg.norm(dam[:3, 3] - want[:3, 3])), _angle_deg(want[:3, :3], dam[:3, :3])))
    return min(errs, key=lambda e: e[1])


def tcp_goal(arm_seat: np.ndarray, q: np.ndarray, grasp_m: np.ndarray) -> np.ndarray:
    """(4, 4) the TCP pose in the arm base frame that puts the dam (``grasp_m``) on the seat
    at ``arm_seat``, in the turn of its footprint nearest the tool at ``q``."""
    from manway.twin.kinematics import tcp_pose

    now = tcp_pose(np.asarray(q, float)[None])[0]
    goals = [arm_seat @ dam_on_seat(flip) @ np.linalg.inv(tool_from_dam(grasp_m)) for flip in (False, True)]
    return min(goals, key=lambda g: _angle_deg(g[:3, :3], now[:3, :3]))


def _straight(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    n = max(2, int(np.ceil(np.max(np.abs(q1 - q0)) / np.deg2rad(0.5))) + 1)
    return q0 + np.linspace(0.0, 1.0, n)[:, None] * (q1 - q0)


def _move(ctx: PhaseContext, comp: np.ndarray, base_w: np.ndarray, q0: np.ndarray, q1: np.ndarray, label: str):
    """One straight joint move ``q0`` -> ``q1``, verified with the base as localised
    (``base_w``) against the perceived compartment (the run's plant model), then run."""
    return _run_path(ctx, comp, base_w, _straight(q0, q1), label)


def _run_path(ctx: PhaseContext, comp: np.ndarray, base_w: np.ndarray, path: np.ndarray, label: str):
    """A joint path (K, 6) [rad], verified at the motion's margin with the base as localised
    (``base_w``) against the perceived compartment (the run's plant model), then run."""
    from manway.planning.trajectory import verify

    with ctx.motion.exclusive(comp) as checker:
        checker.set_base_pose(*base_w)
        traj = verify(np.asarray(path, float), checker, speed=CORRECT_SPEED)
    ctx.check_cancel()
    ctx.motion.execute(traj, speed=CORRECT_SPEED, label=label)
    ctx.motion.wait_idle(traj.duration_s + 5.0, ctx.cancel)
    return traj


def chain_seat_arm(base_c: np.ndarray, shift_c: np.ndarray | None = None, geometry=None) -> np.ndarray:
    """(4, 4) the seat's face in the arm base frame by the pose chain: the design's seat in C
    (the job's: ``geometry``, a site policy's :class:`planning.passage.PassageGeometry`, None:
    the testbed's; or carried by ``shift_c`` to the run's seat: phases.common.RunSeat), the base
    at ``base_c`` (x, y, yaw in C, as localised against the perceived compartment)."""
    from manway.planning import passage as ps

    job = design_seat_c(geometry)
    seat = job if shift_c is None else shift_c @ job
    return np.linalg.inv(ps.PassageScene.nominal(tuple(base_c)).c_from_arm) @ seat


def design_seat_c(geometry=None) -> np.ndarray:
    """(4, 4) the job seat's face in C as drawn (``geometry``: a site policy's; None: the testbed's)."""
    from manway.twin.transforms import make_transform

    if geometry is not None:
        return geometry.seat_face_c()
    tilt = np.deg2rad(c.SEAT_TILT_DEG)
    return make_transform(c.SEAT_FACE_CENTER_C, np.array([np.cos(-tilt / 2), 0.0, np.sin(-tilt / 2), 0.0]))


def look_along_path(path: np.ndarray | None, q_att: np.ndarray) -> tuple[np.ndarray, float] | None:
    """The way back to a look pose along INSERT's verified path (``path`` (K, 6) [rad], as it
    ran, ending where the arm stands at ``q_att``): the joint path (from ``q_att``) reversed to
    the first point, from the end, that stands :data:`LOOK_BACK_M` back along the tool axis of
    the attach pose (within :data:`LOOK_ALONG_M`, :data:`LOOK_ACROSS_MAX_M` off that axis and
    :data:`LOOK_TILT_MAX_DEG` turned from it), else the nearest point farther back within
    those bounds, and how far back it stands [m]; None without a path, with a path that does
    not end at ``q_att`` or without such a point. Its move is that verified path reversed (and
    verified again), not a new straight move past the rim."""
    from manway.server.task.paths import REJOIN_TOL_RAD
    from manway.twin.kinematics import tcp_pose

    if path is None or len(path) < 2:
        return None
    rev = np.asarray(path, float)[::-1]
    if np.max(np.abs(rev[0] - q_att)) > REJOIN_TOL_RAD:  # the arm is not where the path ended
        return None
    tcp_att = tcp_pose(np.asarray(q_att, float)[None])[0]
    poses = tcp_pose(rev)
    local = (poses[:, :3, 3] - tcp_att[:3, 3]) @ tcp_att[:3, :3]  # each point in the attach pose's tool frame
    back, across = -local[:, 2], np.hypot(local[:, 0], local[:, 1])
    tilt = np.array([_angle_deg(tcp_att[:3, :3], r) for r in poses[:, :3, :3]])
    ok = (back >= LOOK_ALONG_M[0]) & (back <= LOOK_ALONG_M[1]) & (across <= LOOK_ACROSS_MAX_M) & \
        (tilt <= LOOK_TILT_MAX_DEG)
    far = np.nonzero(ok & (back >= LOOK_BACK_M))[0]
    near = np.nonzero(ok)[0]
    if len(far):
        k = int(far[0])
    elif len(near):
        k = int(near[np.argmax(back[near])])
    else:
        return None
    return np.vstack([q_att, rev[1:k + 1]]), float(back[k])


def out_along_path(path: np.ndarray | None, q_att: np.ndarray, dist_m: float) -> tuple[np.ndarray, float] | None:
    """INSERT's verified path (``path`` (K, 6) [rad], ending where the arm stands at
    ``q_att``) reversed from ``q_att`` to its first point, from the end, whose TCP is
    ``dist_m`` [m] from the attach pose's (whatever its turn), and how far back along the
    attach pose's tool axis that point stands [m]; None without a path, with one that does
    not end at ``q_att`` or that never gets that far."""
    from manway.server.task.paths import REJOIN_TOL_RAD
    from manway.twin.kinematics import tcp_pose

    if path is None or len(path) < 2:
        return None
    rev = np.asarray(path, float)[::-1]
    if np.max(np.abs(rev[0] - q_att)) > REJOIN_TOL_RAD:
        return None
    tcp_att = tcp_pose(np.asarray(q_att, float)[None])[0]
    pts = tcp_pose(rev)[:, :3, 3]
    far = np.nonzero(np.linalg.norm(pts - tcp_att[:3, 3], axis=1) >= dist_m)[0]
    if not len(far):
        return None
    k = int(far[0])
    return np.vstack([q_att, rev[1:k + 1]]), float(-((pts[k] - tcp_att[:3, 3]) @ tcp_att[:3, :3])[2])


def look_at_seat(ctx: PhaseContext, comp: np.ndarray, base_w: np.ndarray, q_att: np.ndarray, grasp: np.ndarray,
                 prior_arm: np.ndarray):
    """Back off, look, fit: the seat's pose (4 x 4) in the arm base frame, the fit, the
    back-off [m], the joints looked from and the legs run to get there (joint paths, the
    first from ``q_att``; module docstring, step 1); ``prior_arm`` (4 x 4) where the seat should be
    (:func:`chain_seat_arm`). Raises VerificationError (no verified way back) or
    NotFoundError (the seat not seen)."""
    from manway.perception.fusion import fuse_depth
    from manway.perception.seatfit import fit_seat
    from manway.planning.ik_numeric import solve_ik_numeric
    from manway.planning.trajectory import verify
    from manway.server.task.phases.common import calibrated_frame
    from manway.twin.kinematics import tcp_pose
    from manway.twin.transforms import make_transform

    tcp_att = tcp_pose(q_att[None])[0]
    why = []
    def straight_looks(q_from):  # the look poses off the attach pose, a straight move to each from q_from
        for back_try, across in LOOK_POSES_M:
            pose = tcp_att.copy()
            pose[:3, 3] += tcp_att[:3, :3] @ np.array([0.0, across, -back_try])
            q_look = solve_ik_numeric(pose, q_from)
            if q_look is None:
                why.append(f"{back_try * 1000:.0f} mm: no IK")
                continue
            yield f"{back_try * 1000:.0f} mm", _straight(q_from, q_look), back_try

    def ways():  # (what, legs, back, along INSERT's path): every leg verified before any runs
        plan = ctx.scratch.get("insert_plan")  # INSERT's full verified path in this run (phases.insert)
        path = None if plan is None else plan[0].qs
        # the path backed along to a look pose on it, else as far as the look distance (any turn)
        for looks, way in ((True, look_along_path(path, q_att)), (False, out_along_path(path, q_att, LOOK_BACK_M))):
            if way is None:
                continue
            rev, along = way
            for what, leg, back_try in straight_looks(rev[-1]):  # a short move from INSERT's path, out of the opening
                yield f"{along * 1000:.0f} mm back along INSERT's path, then {what}", (rev, leg), back_try, True
            if looks:  # the point of the path itself
                yield f"{along * 1000:.0f} mm back along INSERT's path", (rev,), along, True
        for what, leg, back_try in straight_looks(q_att):  # today's straight back-off from the attach pose
            yield what, (leg,), back_try, False

    back, way = None, []
    for what, legs, back_try, on_path in ways():
        try:
            with ctx.motion.exclusive(comp) as checker:
                checker.set_base_pose(*base_w)
                trajs = [verify(np.asarray(leg, float), checker, speed=CORRECT_SPEED) for leg in legs]
        except VerificationError as e:
            why.append(f"{what}: {e}")
            continue
        for traj in trajs:
            ctx.check_cancel()
            ctx.motion.execute(traj, speed=CORRECT_SPEED, label="back off to look at the seat")
            ctx.motion.wait_idle(traj.duration_s + 5.0, ctx.cancel)
        back, way = back_try, [np.asarray(leg, float) for leg in legs] if on_path else []
        break
    if back is None:
        raise VerificationError("no verified way to back off and look at the seat (" + "; ".join(why) + "); nothing "
                                "released")
    with ctx.sim.access() as twin:
        q_look = twin.state().q.copy()
        tcp_w = make_transform(*twin.tcp_pose())  # the tool where the kinematics put it: the camera's mount
    # the per-pixel median of still frames: a single close-range frame under four times the
    # data sheet's depth noise (the campaign's depth_noise fault) put the fitted face a few
    # millimetres off while its own residual looked fine (the seat's lock did not engage)
    frame = fuse_depth([calibrated_frame(ctx, close=True) for _ in range(LOOK_FRAMES)])
    arm_cam = tcp_pose(q_look[None])[0] @ np.linalg.inv(tcp_w) @ frame.t_world_depth
    fit = fit_seat(frame.point_cloud("camera"), frame.k_depth, np.linalg.inv(arm_cam) @ prior_arm)
    return arm_cam @ fit.t_cam_seat, fit, back, q_look, way


def seated_segment(ctx: PhaseContext, arm_seat: np.ndarray, q: np.ndarray, grasp_m: np.ndarray,
                   seat=None) -> SeatedSegment:
    """The segment locked on the run's seat (``seat``, phases.common.RunSeat; None: the
    job's, slot 0) as this run knows it, on that seat's slot (the twin's slots start with the
    job's seat: twin.assets_gen.site_layout): the dam (the joints ``q``
    (6,) [rad] through the kinematics, at ``grasp_m`` in the tool frame) against the seat as
    the close-range look saw it (``arm_seat``, 4 x 4 in the arm base frame), put on the seat
    where C has it. The base's localisation drops out: by the pose chain (the base as
    localised) the same segment came out 0.7-4.0 mm from the twin's truth."""
    from manway.twin.kinematics import tcp_pose
    from manway.twin.transforms import mat_to_quat

    dam_arm = tcp_pose(np.asarray(q, float)[None])[0] @ tool_from_dam(grasp_m)
    seat = run_seat(ctx) if seat is None else seat
    dam_c = seat.shift_c @ design_seat_c(_geometry(ctx)) @ np.linalg.inv(arm_seat) @ dam_arm
    return SeatedSegment(slot=seat.slot, seat=seat.name, center_c=tuple(float(v) for v in dam_c[:3, 3]),
                         quat_c=tuple(float(v) for v in mat_to_quat(dam_c[:3, :3])),
                         source="measured" if ctx.run_id is None else f"measured in run {ctx.run_id}")


def attach(ctx: PhaseContext) -> AttachResult:
    """Look at the seat, put the dam on it, lock it within the seating tolerance, then
    release the vacuum (module docstring)."""
    from manway.planning.ik_numeric import solve_ik_numeric
    from manway.server.task.localise import fuse, localise

    ctx.check_cancel()
    with ctx.sim.access() as twin:
        if twin.dam_state() != "held":
            raise VerificationError(f"attach needs the dam held by the gripper; it is {twin.dam_state()}")
    comp = ctx.result(Phase.PERCEIVE).compartment_w.array()
    tol_m, tol_deg = c.ATTACH_TOL_M, c.ATTACH_TOL_DEG
    base_w, loc = localise(ctx.sim, comp, ctx.scratch, ctx.cancel)  # for the moves' verification
    ins = ctx.results.get(Phase.INSERT)
    both = None if ins is None or ins.localised is None else fuse(ins.localised, loc, comp)
    if both is not None:  # the base stood where INSERT measured it: one estimate of both looks
        base_w, loc = both
    grasp = grasp_of(ctx)
    seat = run_seat(ctx)  # the run's seat: its design pose is the look's prior, its lock the one tried
    with ctx.sim.access() as twin:
        q_att = twin.state().q.copy()
        if twin.current_seat() != seat.slot:  # the twin's lock would engage elsewhere than the run looked
            raise VerificationError(f"the run places its segment on {seat.name} (slot {seat.slot}), but the "
                                    f"twin's next empty seat is slot {twin.current_seat()}; nothing released")
    geometry = _geometry(ctx)
    chain = measured_error(loc.pose_c.array(), q_att, grasp, seat.shift_c, geometry)
    try:
        arm_seat, fit, back, q_look, way = look_at_seat(ctx, comp, base_w, q_att, grasp,
                                                        chain_seat_arm(loc.pose_c.array(), seat.shift_c, geometry))
    except NotFoundError as e:
        raise VerificationError(f"{e}; nothing released") from e
    before = seat_error(arm_seat, q_att, grasp)
    look = SeatLook(back_off_m=back, points=fit.points, plane_rms_m=fit.plane_rms_m, edges=fit.edges,
                    pose_chain_error_m=chain[0], pose_chain_error_deg=chain[1], measured_error_m=before[0],
                    measured_error_deg=before[1])
    ctx.emit("seat_measured", **look.model_dump())
    if before[0] > CORRECT_MAX_M or before[1] > CORRECT_MAX_DEG:
        raise VerificationError(f"the dam ended {before[0] * 1000:.1f} mm / {before[1]:.2f} deg from its attach pose "
                                f"on the seat as seen (seating tolerance {tol_m * 1000:.0f} mm / {tol_deg:.0f} deg; "
                                f"a correction may be {CORRECT_MAX_M * 1000:.0f} mm / {CORRECT_MAX_DEG:.0f} deg); "
                                "nothing released")
    goal = solve_ik_numeric(tcp_goal(arm_seat, q_att, grasp), q_att)
    if goal is None:
        raise PlanningError(f"the dam is {before[0] * 1000:.1f} mm / {before[1]:.2f} deg from its attach pose on the "
                            "seat as seen and no IK reaches that pose; nothing released")
    if way:  # looked from INSERT's path: back in the way it went out, then the correction from where INSERT ended
        back_in = [way[-1][::-1]] + [leg[::-1][1:] for leg in way[-2::-1]]
        path = np.vstack([q_look[None], *back_in, _straight(q_att, goal)[1:]])
        path = path[np.r_[True, np.any(np.abs(np.diff(path, axis=0)) > 1e-9, axis=1)]]
        try:
            traj = _run_path(ctx, comp, base_w, path, "back in and onto the seat")
        except VerificationError as e:  # verified before it runs: nothing moved, the straight move as today
            try:
                traj = _move(ctx, comp, base_w, q_look, goal, "onto the seat")
            except VerificationError as e2:
                raise VerificationError(f"no verified way onto the seat (back in along INSERT's path: {e}; "
                                        f"straight: {e2}); nothing released") from e2
    else:
        traj = _move(ctx, comp, base_w, q_look, goal, "onto the seat")
    correction = SeatCorrection(before_m=before[0], before_deg=before[1], duration_s=traj.duration_s,
                                points=len(traj.qs), min_clearance_m=traj.min_clearance_m)
    with ctx.sim.access() as twin:
        q = twin.state().q
    est = seat_error(arm_seat, q, grasp)
    if est[0] > tol_m or est[1] > tol_deg:
        raise VerificationError(f"the dam is {est[0] * 1000:.1f} mm / {est[1]:.2f} deg from its attach pose on the "
                                f"seat as seen, after the move onto it (seating tolerance {tol_m * 1000:.0f} mm / "
                                f"{tol_deg:.0f} deg); nothing released")
    with ctx.sim.access() as twin:
        res = twin.try_attach()
        if res.locked:
            twin.gripper_off()
    if not res.locked:
        # the record for evaluation keeps the truth beside the estimate (the run log's event)
        ctx.emit("attach_missed", estimated_error_m=est[0], estimated_error_deg=est[1],
                 true_error_m=res.position_error_m, true_error_deg=res.angle_error_deg)
        raise VerificationError(f"the seat did not take the dam: measured {est[0] * 1000:.1f} mm / {est[1]:.2f} deg "
                                f"from its attach pose, but the seat's lock (tolerance {tol_m * 1000:.0f} mm / "
                                f"{tol_deg:.0f} deg) did not engage; the vacuum stays on")
    seated = seated_segment(ctx, arm_seat, q, grasp, seat)
    ctx.scratch["attach_q"] = np.asarray(q, float).copy()  # where the cups let go: a removal's REACH ends there
    out = AttachResult(locked=res.locked, position_error_m=res.position_error_m, angle_error_deg=res.angle_error_deg,
                       estimated_error_m=est[0], estimated_error_deg=est[1], tolerance_m=tol_m, tolerance_deg=tol_deg,
                       correction=correction, localised=loc, seat_look=look, seated=seated)
    ctx.emit("attached", **out.model_dump(exclude={"phase", "wall_s", "localised", "correction", "seat_look",
                                                   "seated"}))
    return out
