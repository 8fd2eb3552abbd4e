"""``manway bench perception --shift``: perception where the plant is not the training set.

Each *frame* of the suite is one PERCEIVE session (:func:`perception.active.perceive`) in
one condition: the robot placed at the condition's first view of a fresh scenario (seed
``seed + i``, the same scenarios in every condition), the camera check, then frames,
fusion and verified moves to better views until a pose is confirmed or the session gives
up. Conditions (:data:`CONDITIONS`) cover occluders and distractors, seen, unseen and dark
wall textures, dim light, depth bias and scale error, camera mounting errors, as-built
compartments (+-5 %, man-way 0.40 and 0.50 m), near (0.8 m), far (3.6-4 m) and oblique
(50-60 deg) first views, depth noise x2-x8, and a mix; and two man-ways (a second
opening of the same size 0.8-1.4 m beside the job's in the testbed's wall, and the site
``two_16in_mirror`` whose two openings are mirror images about the divider, the job at
either), where the session must identify the asked man-way against the site's layout
(:mod:`perception.openings`), its first view aimed anywhere from the asked opening to the
other. Every fault stays for the whole session (the check view included).

Scored against the twin's truth: *correct* - the confirmed pose within the attach tolerance
(10 mm / 3 deg, :data:`twin.constants.PERCEPTION_TOL_M`; the seat itself demands 3 mm /
1 deg); *refused* - no pose; *wrong confident* - a confirmed pose outside it (at the
other man-way, in the two-man-way conditions). ``single``
scores each session's first frame alone (the single-frame path: its gate's verdict and latency), and ``accepted_wrong``
counts every estimate any gate accepted outside the tolerance, confirmed or not.

The moves are verified here as the benchmark can: the robot is put at the view only if the
collision checker, with the distractors where they stand, finds it clear of everything
(the server's PERCEIVE drives there with the navigator's own verification instead).
"""

from __future__ import annotations

import os
import platform
import sys
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from manway.twin import constants as c

TOL_M, TOL_DEG = c.PERCEPTION_TOL_M, c.PERCEPTION_TOL_DEG


@dataclass(frozen=True)
class Condition:
    """One shift condition. Views: camera distance range [m] to the wall, bearing range
    [deg] off its axis (sign random); scene: ``"plain"`` or ``"distractors"``; ``as_built``:
    (scale, man-way diameter [m] or None); ``wall``: None, ``"seen"``, ``"unseen"`` or
    ``"dark"``; ``occluder``: share of the wall to hide (0: none); ``light``: key light
    scale; sensor: noise scale, depth bias [m] and scale error, mounting error (deg, m)."""

    name: str
    what: str
    dist_m: tuple[float, float] = (1.3, 2.6)
    bearing_deg: tuple[float, float] = (0.0, 30.0)
    scene: str = "plain"
    as_built: tuple[float, float | None] = (1.0, None)
    wall: str | None = None
    occluder: float = 0.0
    light: float = 1.0
    noise: float = 1.0
    bias_m: float = 0.0
    scale: float = 0.0
    mount: tuple[float, float] = (0.0, 0.0)
    site: str | None = None  # "second_opening" (the testbed's wall, a second opening) or a shipped site's name


CONDITIONS = (
    Condition("nominal", "the benchmark's own views"),
    Condition("dim_light", "key light at 25 %, no head light", light=0.25),
    Condition("distractors", "tools, cables, a steel panel and a scaffold around", scene="distractors"),
    Condition("occluder_25", "a cabinet or column hides ~25 % of the wall", scene="distractors", occluder=0.25),
    Condition("occluder_45", "a cabinet hides ~45 % of the wall", scene="distractors", occluder=0.45),
    Condition("texture_seen", "wall textures of the training set", wall="seen"),
    Condition("texture_unseen", "held-out wall textures (checker, gradient, hazard)", wall="unseen"),
    Condition("dark_wall", "a black wall (4-10 % reflectance)", wall="dark"),
    Condition("bias_plus_20mm", "every depth 20 mm long", bias_m=0.02),
    Condition("bias_minus_20mm", "every depth 20 mm short", bias_m=-0.02),
    Condition("scale_plus_2pct", "depth scale +2 %", scale=0.02),
    Condition("scale_minus_2pct", "depth scale -2 %", scale=-0.02),
    Condition("mount_1cm_0p5deg", "camera mounted 1 cm / 0.5 deg off its calibration", mount=(0.5, 0.01)),
    Condition("mount_2cm_1deg", "camera mounted 2 cm / 1 deg off its calibration", mount=(1.0, 0.02)),
    Condition("asbuilt_plus_5pct", "the compartment built 5 % larger", as_built=(1.05, None)),
    Condition("asbuilt_minus_5pct", "the compartment built 5 % smaller", as_built=(0.95, None)),
    Condition("manway_0p40", "a 0.40 m man-way", as_built=(1.0, 0.40)),
    Condition("manway_0p50", "a 0.50 m man-way", as_built=(1.0, 0.50)),
    Condition("near_0p8m", "first view 0.8-0.9 m from the wall", dist_m=(0.8, 0.9), bearing_deg=(0.0, 15.0)),
    Condition("far_4m", "first view 3.6-4.0 m from the wall", dist_m=(3.6, 4.0), bearing_deg=(0.0, 20.0)),
    Condition("oblique_60", "first view 50-60 deg off the wall's axis", dist_m=(1.6, 2.4), bearing_deg=(50.0, 60.0)),
    Condition("noise_x2", "stereo noise x2", noise=2.0),
    Condition("noise_x4", "stereo noise x4", noise=4.0),
    Condition("noise_x8", "stereo noise x8", noise=8.0),
    Condition("plant_mix", "distractors, unseen texture, ~20 % occluded, +10 mm bias, noise x2", scene="distractors",
              wall="unseen", occluder=0.2, bias_m=0.01, noise=2.0),
    Condition("two_manways", "a second 0.45 m opening 0.8-1.4 m beside the job's (either side), first view aimed "
              "between them", site="second_opening"),
    Condition("mirror_16in", "two_16in_mirror: two 0.40 m man-ways mirrored about the divider, the job at either, "
              "first view aimed between them", site="two_16in_mirror"),
)
SECOND_OFFSETS_M = (0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4)  # where the second opening is cut (either side)


def second_opening_site(offset_m: float):
    """The testbed with a second man-way (``cold``) of the same size cut ``offset_m`` [m]
    along the wall from the job's (0.65 m or more either way: the surrounds need a web), its
    nozzle and seat placed as the job's are relative to it, the wall and the chamber
    widened to hold both (0.9 m of wall beyond each, as the testbed has), no divider."""
    import copy

    from manway.twin.errors import InvalidInputError
    from manway.twin.site import Site, testbed

    if not abs(offset_m) >= 0.65:
        raise InvalidInputError(f"offset_m must be at least 0.65 m either way (two surrounds), got {offset_m}")
    raw = testbed().model_dump(exclude={"sha256", "path"})
    lo, hi = min(0.0, offset_m) - 0.9, max(0.0, offset_m) + 0.9
    raw["name"] = f"testbed_second_{'p' if offset_m > 0 else 'm'}{abs(offset_m) * 100:.0f}cm"
    raw["wall"].update(center_y_m=(lo + hi) / 2, half_width_m=(hi - lo) / 2)
    raw["chambers"][0]["y_m"] = (lo + 0.1, hi - 0.1)
    mw = copy.deepcopy(raw["manways"][0])
    mw.update(id="cold", center_m=(offset_m, mw["center_m"][1]))
    mw["nozzle"]["id"] = "cold_nozzle"
    for seat in mw["nozzle"]["seats"]:
        x, y, z = seat["face_center_m"]
        seat["face_center_m"] = (x, y + offset_m, z)
    raw["manways"].append(mw)
    return Site.model_validate(raw)


def site_geometry(cond: Condition, seed: int, k: int) -> tuple[str, str, float] | None:
    """The plant of a session in a two-man-way condition: (site, asked man-way, the other's
    offset along the wall from it [m]); None for the others. Drawn from the session's seed."""
    if cond.site is None:
        return None
    rng = np.random.default_rng([seed, k, 5])
    if cond.site == "second_opening":
        off = float(rng.choice(SECOND_OFFSETS_M)) * float(rng.choice([-1.0, 1.0]))
        return ("second_opening", "hot", off)
    from manway.twin.site import load_site

    site = load_site(cond.site)
    asked = str(rng.choice([m.id for m in site.manways]))
    other = [m for m in site.manways if m.id != asked][0]
    return (cond.site, asked, site.c_offset_y_m(other.id) - site.c_offset_y_m(asked))


def site_twin(geom: tuple[str, str, float]):
    """The twin (with the distractor set) of a two-man-way session's plant, and its site."""
    from manway.twin.plant import site_scene_path
    from manway.twin.site import load_site
    from manway.twin.twin import Twin

    name, asked, off = geom
    site = second_opening_site(off) if name == "second_opening" else load_site(name)
    return Twin(site_scene_path(site, asked, distractors=True), site=site), site



class BenchObserver:
    """The benchmark's robot for :func:`perception.active.perceive`: renders the twin with
    the condition's faults, and puts the robot at a requested view after checking it
    collision-free."""

    def __init__(self, twin, cond: Condition, rng: np.random.Generator):
        from manway.twin.sensor_faults import mount_error

        self.twin, self.cond, self.rng = twin, cond, rng
        self.delta = mount_error(*cond.mount, rng) if cond.mount != (0.0, 0.0) else None
        self.moves = 0

    def _faults(self, frame):
        from manway.twin.sensor_faults import biased_depth, misreported_pose

        if self.cond.bias_m or self.cond.scale:
            frame = biased_depth(frame, self.cond.bias_m, self.cond.scale)
        if self.delta is not None:
            frame = misreported_pose(frame, self.delta)
        return frame

    def frame(self):
        return self._faults(self.twin.render_rgbd(noise_scale=self.cond.noise))

    def check_frame(self):
        from manway.twin.transforms import planar

        t, m, d = self.twin, self.twin.model, self.twin.data
        q = d.qpos[t.ids.arm_qpos].copy()
        k = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "camera_check")
        d.qpos[t.ids.arm_qpos] = m.key_qpos[k][t.ids.arm_qpos]
        mujoco.mj_forward(m, d)
        if self._collides():
            d.qpos[t.ids.arm_qpos] = q
            mujoco.mj_forward(m, d)
            return None
        f = self.frame()
        base = planar(*t.base_pose())
        d.qpos[t.ids.arm_qpos] = q
        mujoco.mj_forward(m, d)
        return f, base

    def _collides(self) -> bool:
        t = self.twin
        ch = t.checker
        ch.sync(t.model, t.data)
        ch.data.mocap_pos[:] = t.data.mocap_pos
        ch.data.mocap_quat[:] = t.data.mocap_quat
        mujoco.mj_forward(ch.model, ch.data)
        # the base and the arm at this pose, against the compartment, stand, floor, distractors
        return bool(ch.in_collision(t.data.qpos[t.ids.arm_qpos][None])[0]) or _base_hits(t)

    def move_to(self, view):
        from manway.perception.dataset import place_camera, view_arm_q

        t, d = self.twin, self.twin.data
        saved = d.qpos.copy()
        place_camera(t, view.cam_xy, view.heading_rad, view_arm_q(t, 0.0, view.tilt_rad))
        if self._collides():
            d.qpos[:] = saved
            mujoco.mj_forward(t.model, d)
            return "the robot would collide there"
        self.moves += 1
        return None


def _base_hits(twin) -> bool:
    """Whether the base's footprint (grown by 5 cm) overlaps a distractor's or the
    compartment's (the checker's arm query does not move the base)."""
    from manway.twin.distractors import RADIUS_M

    x, y, yaw = twin.base_pose()
    tc = twin.compartment_transform()
    local = np.linalg.inv(tc) @ np.array([x, y, 0.0, 1.0])
    span = (-1.5, 1.5)
    if twin.site is not None:  # the site's whole front wall, in the job's C
        w, oy = twin.site.wall, twin.site.c_offset_y_m()
        span = (w.center_y_m - w.half_width_m - oy - 0.6, w.center_y_m + w.half_width_m - oy + 0.6)
    if local[0] > -0.55 and span[0] < local[1] < span[1]:  # within reach of the wall's face
        return True
    ds = twin.distractors
    if ds is None:
        return False
    for name, mid in ds.mocap.items():
        p = twin.data.mocap_pos[mid]
        if p[2] < -1.0 or RADIUS_M[name] == 0.0:
            continue
        if np.hypot(p[0] - x, p[1] - y) < RADIUS_M[name] + 0.55:
            return True
    return False


def _set_scene(twin, cond: Condition, rng: np.random.Generator, base_light, light0) -> None:
    from manway.twin import distractors as dis

    m = twin.model
    if cond.light != 1.0:  # the key light dimmed, the head light off
        m.light_diffuse[twin.ids.key_light] = light0 * cond.light
        m.vis.headlight.diffuse[:] = 0.0
        m.vis.headlight.ambient[:] = base_light[1] * cond.light
    if cond.wall == "seen":
        tex = str(rng.choice(list(dis.WALL_TEXTURES_TRAIN)))
        dis.set_wall_look(m, dis.WallLook(tex, tuple(rng.uniform(0.7, 1, 3))))
    elif cond.wall == "unseen":
        dis.set_wall_look(m, dis.WallLook(str(rng.choice(list(dis.WALL_TEXTURES_HELD_OUT))), (1.0, 1.0, 1.0)))
    elif cond.wall == "dark":
        dis.set_wall_look(m, dis.WallLook(None, tuple(rng.uniform(0.04, 0.1) * np.ones(3))))
    else:
        dis.set_wall_look(m, dis.WallLook(None, tuple(twin.scenario.wall_rgb)))


def _error(t_est: np.ndarray, t_gt: np.ndarray) -> tuple[float, float]:
    from manway.twin.transforms import wrap_angle

    d = float(np.linalg.norm(t_est[:2, 3] - t_gt[:2, 3]))
    yaw = float(np.arctan2(t_est[1, 0], t_est[0, 0]) - np.arctan2(t_gt[1, 0], t_gt[0, 0]))
    return d, abs(float(np.degrees(wrap_angle(yaw))))


def _ok(err) -> bool:
    return err[0] <= TOL_M and err[1] <= TOL_DEG


def run_session(twin, cond: Condition, seed: int, k: int, net, model, site=None, asked: str | None = None,
                other_m: float = 0.0) -> dict:
    """One frame of the suite: place, fault, perceive, score. Returns its record. With a
    ``site`` of two man-ways the session identifies the ``asked`` one (the twin's C), the
    other ``other_m`` [m] along the wall, and the first view aims between them."""
    from manway.perception import active
    from manway.perception.dataset import place_view
    from manway.perception.estimator import estimate_compartment_pose
    from manway.perception.wallfit import WallLayout

    rng = np.random.default_rng([seed, k, 99])
    twin.reset(seed)
    base_light = (twin.model.vis.headlight.diffuse.copy(), twin.model.vis.headlight.ambient.copy())
    light0 = twin.model.light_diffuse[twin.ids.key_light].copy()
    try:
        _set_scene(twin, cond, rng, base_light, light0)
        for _ in range(30):  # a first view clear of the distractors
            sign = rng.choice([-1.0, 1.0])
            aim = rng.uniform(-0.3, 0.3) if site is None else float(rng.uniform(-0.2, 1.0)) * other_m
            cam = place_view(twin, rng.uniform(*cond.dist_m), sign * np.radians(rng.uniform(*cond.bearing_deg)),
                             np.radians(rng.uniform(-10, 10)), aim,
                             np.radians(rng.uniform(-6, 6)), np.radians(rng.uniform(-15, 8)))
            if twin.distractors is None or not _base_hits(twin):
                break
        if twin.distractors is not None:
            if cond.scene == "distractors":
                twin.distractors.lay_out(twin.data, rng, twin.compartment_transform(),
                                         keep_clear=[(*twin.base_pose()[:2], 0.9)])
            else:
                twin.distractors.park(twin.data)
            if cond.occluder > 0:
                name = "cabinet" if cond.occluder > 0.3 else str(rng.choice(["cabinet", "column"]))
                twin.distractors.place_occluder(twin.data, name, cam, twin.compartment_transform(), cond.occluder,
                                                float(rng.choice([-1.0, 1.0])), rng.uniform(0.5, 0.9))
            mujoco.mj_forward(twin.model, twin.data)
        gt = twin.compartment_transform()
        obs = BenchObserver(twin, cond, rng)
        t0 = time.perf_counter()
        ident = None
        if site is not None:
            from manway.perception.openings import identify

            def ident(t_w_c, frame):
                return identify(site, asked, t_w_c, frame)

            ident.site = site
        # the as-built fit models the site's wall about the asked man-way (issue #25)
        wall = None if site is None else WallLayout.of_site(site, asked)
        sess = active.perceive(obs, lambda f, calibration=None: estimate_compartment_pose(
            f, model=model, net=net, calibration=calibration, wall=wall), twin.model, identify=ident)
        wall_s = time.perf_counter() - t0
    finally:
        twin.model.light_diffuse[twin.ids.key_light] = light0
        twin.model.vis.headlight.diffuse[:], twin.model.vis.headlight.ambient[:] = base_light
    rec = {"condition": cond.name, "seed": seed, "found": sess.estimate is not None, "reason": sess.reason,
           "frames": sess.frames, "fused": sess.fused, "moves": len(sess.views), "views": sess.views,
           "camera": sess.camera, "session_s": round(wall_s, 2), "log": sess.log}
    if sess.estimate is not None:
        e = _error(sess.estimate.transform(), gt)
        rec.update(err_m=e[0], err_deg=e[1], correct=_ok(e), as_built=sess.estimate.checks.get("as_built"))
    if site is not None:
        idn = sess.identification
        rec.update(site=site.name, asked=asked, other_m=round(other_m, 3),
                   identification=None if idn is None else idn.model_dump())
    f = sess.first
    if f is not None:
        rec["single"] = {"found": f.found, "latency_ms": f.timing_ms.get("total"), "cpu_ms": f.timing_ms.get("cpu"),
                         "reasons": f.checks.get("gate", {}).get("reasons", [f.reason])}
        if f.found:
            e = _error(f.transform(), gt)
            rec["single"].update(err_m=e[0], err_deg=e[1], correct=_ok(e))
    rec["accepted_wrong"] = sum(not _ok(_error(a.transform(), gt)) for a in sess.accepted)
    rec["_session"], rec["_truth"] = sess, gt
    return rec


def _print(cond: Condition, i: int, n: int, seed: int, rec: dict) -> None:
    e = f"{rec['err_m'] * 1000:.1f} mm" if rec["found"] else "refused"
    print(f"bench perception shift: {cond.name} {i + 1}/{n} seed {seed}: {e}, {rec['frames']} frames, "
          f"{rec['moves']} moves ({rec['session_s']:.1f} s){'' if rec['found'] else ': ' + rec['reason']}",
          file=sys.stderr, flush=True)


def _site_sessions(cond: Condition, k: int, seed0: int, n: int, net, model) -> list[dict]:
    """A two-man-way condition's sessions, grouped by plant (one twin each, closed after)."""
    geoms = {i: site_geometry(cond, seed0 + i, k) for i in range(n)}
    out: dict[int, dict] = {}
    for g in sorted(set(geoms.values())):
        twin, site = site_twin(g)
        try:
            for i in (i for i in range(n) if geoms[i] == g):
                rec = run_session(twin, cond, seed0 + i, k, net, model, site=site, asked=g[1], other_m=g[2])
                out[i] = rec
                _print(cond, i, n, seed0 + i, rec)
        finally:
            twin.close()
    return [out[i] for i in range(n)]


def _summary(recs: list[dict]) -> dict:
    n = len(recs)
    found = [r for r in recs if r["found"]]
    ok = [r for r in found if r["correct"]]
    errs_m = [r["err_m"] for r in found]
    errs_d = [r["err_deg"] for r in found]
    single = [r["single"] for r in recs if "single" in r]
    s_found = [s for s in single if s["found"]]
    lat = [s["latency_ms"] for s in single if s.get("latency_ms") is not None]
    cpu = [s["cpu_ms"] for s in single if s.get("cpu_ms") is not None]
    return {
        "frames": n, "correct": len(ok), "refused": n - len(found), "wrong_confident": len(found) - len(ok),
        "accepted_wrong": int(sum(r["accepted_wrong"] for r in recs)),
        "error_mean_m": _r(np.mean(errs_m)) if errs_m else None, "error_max_m": _r(np.max(errs_m)) if errs_m else None,
        "error_mean_deg": _r(np.mean(errs_d)) if errs_d else None,
        "error_max_deg": _r(np.max(errs_d)) if errs_d else None,
        "latency_ms": {"median": _r(np.median(lat), 1), "max": _r(np.max(lat), 1)} if lat else None,
        "cpu_ms": {"median": _r(np.median(cpu), 1), "max": _r(np.max(cpu), 1)} if cpu else None,
        "single": {"correct": sum(bool(s.get("correct")) for s in s_found), "refused": len(single) - len(s_found),
                   "wrong_confident": sum(not s.get("correct") for s in s_found)},
        "frames_used_mean": _r(np.mean([r["frames"] for r in recs]), 2),
        "moves_mean": _r(np.mean([r["moves"] for r in recs]), 2),
    }


def _r(x, nd: int = 5):
    return None if x is None else round(float(x), nd)


def bench_shift(args) -> dict:
    from manway.perception.estimator import default_model, default_network
    from manway.twin.errors import UnknownNameError
    from manway.twin.plant import scene_path
    from manway.twin.twin import Twin

    n = 24 if getattr(args, "scenes", None) is None else int(args.scenes)
    seed0 = int(getattr(args, "seed", 0) or 0)
    names = getattr(args, "conditions", None)
    conds = CONDITIONS
    if names:
        want = [x.strip() for x in str(names).split(",") if x.strip()]
        unknown = [w for w in want if w not in {cd.name for cd in CONDITIONS}]
        if unknown:
            raise UnknownNameError(f"no condition(s) {unknown}; valid: {[cd.name for cd in CONDITIONS]}")
        conds = tuple(cd for cd in CONDITIONS if cd.name in want)
    net, model = default_network(), default_model()
    load0 = os.getloadavg()
    twins: dict = {}
    recs: list[dict] = []
    t_start = time.perf_counter()
    try:
        for cond in conds:
            k = CONDITIONS.index(cond)  # a session's randomness does not depend on which others run
            if cond.site is not None:
                recs += _site_sessions(cond, k, seed0, n, net, model)
                continue
            key = (*cond.as_built, True)
            if key not in twins:
                twins[key] = Twin(scene_path(cond.as_built[0], cond.as_built[1], distractors=True))
            twin = twins[key]
            for i in range(n):
                rec = run_session(twin, cond, seed0 + i, k, net, model)
                recs.append(rec)
                e = f"{rec['err_m'] * 1000:.1f} mm" if rec["found"] else "refused"
                print(f"bench perception shift: {cond.name} {i + 1}/{n} seed {seed0 + i}: {e}, {rec['frames']} frames, "
                      f"{rec['moves']} moves ({rec['session_s']:.1f} s){'' if rec['found'] else ': ' + rec['reason']}",
                      file=sys.stderr, flush=True)
    finally:
        for tw in twins.values():
            tw.close()
    out_path = getattr(args, "out", None)
    fig = None
    if out_path:
        from pathlib import Path

        from manway.bench.perception_figures import figure_sessions

        fig = figure_sessions(Path(out_path) / "perception_shift.png", recs, model)  # --out: a folder, as planners'
        fig = None if fig is None else str(fig)
    per = {cd.name: {"what": cd.what, **_summary([r for r in recs if r["condition"] == cd.name])} for cd in conds}
    tot = _summary(recs)
    sg = tot["single"]
    return {
        "suite": "shift", "scenes_per_condition": n, "seeds": [seed0, seed0 + n - 1],
        "conditions": per,
        "totals": {"frames": tot["frames"], "correct_pct": round(100 * tot["correct"] / max(tot["frames"], 1), 2),
                   "refused_pct": round(100 * tot["refused"] / max(tot["frames"], 1), 2),
                   "wrong_confident": tot["wrong_confident"], "accepted_wrong": tot["accepted_wrong"]},
        "single_frame": {"correct_pct": round(100 * sg["correct"] / max(tot["frames"], 1), 2),
                         "refused_pct": round(100 * sg["refused"] / max(tot["frames"], 1), 2),
                         "wrong_confident": sg["wrong_confident"], "latency_ms": tot["latency_ms"],
                         "cpu_ms": tot["cpu_ms"]},
        "tolerance": {"m": TOL_M, "deg": TOL_DEG},
        "figure": fig,
        "wall_s": round(time.perf_counter() - t_start, 1),
        "load": {"start": [round(x, 2) for x in load0], "end": [round(x, 2) for x in os.getloadavg()]},
        "machine": f"{platform.machine()} CPU, {os.cpu_count()} cores",
        "records": [{k: v for k, v in r.items() if not k.startswith("_") and k != "log"} for r in recs]
        if getattr(args, "records", False) else None,
    }

