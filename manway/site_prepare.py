"""``manway site prepare FILE [--out DIR] [--resume]``: make a site ready for the console.

Steps, each timed, each result saved as ``steps/<step>.json`` in the site directory (with
the hash of its inputs, so that ``--resume`` skips a step done with the same inputs):

1. ``check``: validate the file (every problem at once, before anything is written), build
   the twin of every man-way, render the overview (:func:`manway.site_check.check_site`
   without its IRM);
2. per man-way ``irm.<id>``: the task's own IRM search (the design prior of that man-way,
   the console's margin, the passage policy's base pose preferred, the paper's grid), kept
   in the directory's IRM cache (``irm/``, :func:`planning.irm.cached_search`); ``manway
   serve --site`` and ``manway evaluate --site`` read it (``MANWAY_IRM_CACHE``);
3. per man-way ``coverage.<id>``: whether the committed passage policy covers the man-way
   and its seat (:func:`planning.coverage.uncovered`);
4. per man-way ``policy.<id>``: covered: the committed policy, training skipped and why;
   not covered: a policy trained for that man-way and seat
   (:func:`planning.train_policy.train_site_policy`: DAgger on its
   :class:`planning.passage.PassageGeometry`, warm-started from the committed policy) into
   ``policies/passage_dagger_<id>.*`` of the site directory (``--resume`` keeps one trained
   there before for the same file and man-way); ``train=False`` (``--no-train``): ``blocked``
   with the gaps named;
5. per man-way with a policy ``verify.<id>``: ``rollouts`` passages of the policy to targets
   of its region, each path verified on the site's model (:func:`planning.trajectory.verify`
   at the console's margin, the dam held, the base at the policy's pose in C); a trained
   policy runs to INSERT's stop (3 mm / 1 deg) and the passages ending within it are counted;
6. per covered man-way ``campaign.<id>``: a short campaign (``campaign_trials`` trials on
   ``workers`` workers, :func:`manway.campaign.evaluate.evaluate` with the site); skipped for
   a trained man-way (``manway evaluate --site FILE --site-dir DIR`` after prepare runs one
   on its policy).

The directory defaults to ``$XDG_DATA_HOME/manway/sites/<name>-<sha8>/`` (``~/.local/share``
without XDG_DATA_HOME); never the source tree. Units: seconds, metres.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path

from manway.twin.errors import InvalidInputError

PREPARE_VERSION = 2  # bump when a step's meaning changes: every step is then redone
MARGIN_M = 0.01  # the console's collision margin (server/settings.py collision_margin_m)
STEP_DONE, STEP_SKIPPED, STEP_BLOCKED = "done", "skipped", "blocked"


SITE_DIR_ENV = "MANWAY_SITE_DIR"  # the prepared directory this process (and its workers) uses (use_prepared)


def site_policy_dir(site) -> Path | None:
    """``policies/`` of the prepared directory this process uses (:data:`SITE_DIR_ENV`, set by
    :func:`use_prepared`) when it is ``site``'s (its ``prepare.json`` names the file's sha256)."""
    env = os.environ.get(SITE_DIR_ENV)
    d = prepared_dir(site, env) if env else None
    return None if d is None else d / "policies"


def default_dir(site) -> Path:
    """``$XDG_DATA_HOME/manway/sites/<name>-<sha8>`` (``~/.local/share`` by default)."""
    base = Path(os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share")
    return base / "manway" / "sites" / f"{site.name}-{site.sha256[:8]}"


def _source_root() -> Path:
    return Path(__file__).resolve().parents[1]


def prepared_dir(site, site_dir: str | Path | None = None) -> Path | None:
    """The prepared directory of ``site`` (``site_dir``, else :func:`default_dir`) when its
    ``prepare.json`` names this file's sha256; None otherwise."""
    d = Path(site_dir) if site_dir is not None else default_dir(site)
    try:
        rec = json.loads((d / "prepare.json").read_text())
    except (OSError, ValueError):
        return None
    return d if rec.get("sha256") == site.sha256 else None


def use_prepared(site, site_dir: str | Path | None = None) -> Path | None:
    """Point this process (and the ones it starts) at the prepared directory's IRM cache
    (``MANWAY_IRM_CACHE``) when there is one; returns the directory or None."""
    from manway.planning.irm import DISK_CACHE_ENV

    d = prepared_dir(site, site_dir)
    if d is not None:
        os.environ[DISK_CACHE_ENV] = str(d / "irm")
        os.environ[SITE_DIR_ENV] = str(d)
    elif site_dir is not None:
        raise InvalidInputError(f"{site_dir} is not a prepared directory of site {site.name!r} "
                                f"(sha256 {site.sha256[:12]}): run manway site prepare first")
    return d


def _hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _file_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


class _Progress:
    """The steps' progress bar on stderr: tqdm where it is installed, else one line a step."""

    def __init__(self, total: int, stream=None):
        stream = sys.stderr if stream is None else stream
        self.stream, self.n, self.total = stream, 0, total
        try:
            from tqdm import tqdm

            self.bar = tqdm(total=total, file=stream, unit="step", dynamic_ncols=True)
        except ImportError:
            self.bar = None

    def start(self, name: str) -> None:
        if self.bar is not None:
            self.bar.set_description(name)
        else:
            self.stream.write(f"[{self.n}/{self.total}] {name}...\n")

    def done(self, name: str, status: str, seconds: float, resumed: bool) -> None:
        self.n += 1
        note = f"{name}: {status}{' (resumed)' if resumed else ''} {seconds:.1f} s"
        if self.bar is not None:
            self.bar.write(note, file=self.stream)
            self.bar.update(1)
        else:
            self.stream.write(f"[{self.n}/{self.total}] {note}\n")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _run_step(steps_dir: Path, name: str, inputs: dict, fn: Callable[[], tuple[str, dict]], resume: bool,
              progress: _Progress) -> dict:
    """Run ``fn`` (returns (status, result)) unless ``resume`` and ``steps/<name>.json``
    holds a finished run with the same inputs; save and return the step's record."""
    path = steps_dir / f"{name}.json"
    key = _hash({"v": PREPARE_VERSION, "step": name, **inputs})
    progress.start(name)
    if resume and path.is_file():
        try:
            rec = json.loads(path.read_text())
        except ValueError:
            rec = {}
        if rec.get("inputs_hash") == key and rec.get("status") in (STEP_DONE, STEP_SKIPPED, STEP_BLOCKED):
            rec = {**rec, "resumed": True}
            progress.done(name, rec["status"], 0.0, True)
            return rec
    t0 = time.perf_counter()
    load0 = os.getloadavg()[0]
    status, result = fn()
    rec = {"step": name, "inputs_hash": key, "inputs": inputs, "status": status, "result": result,
           "seconds": round(time.perf_counter() - t0, 2), "load_1min_start_end": [round(load0, 2),
                                                                                 round(os.getloadavg()[0], 2)],
           "resumed": False}
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps(rec, indent=2, default=str) + "\n")
    tmp.replace(path)
    progress.done(name, status, rec["seconds"], False)
    return rec


def _site_for(site, manway_id: str):
    """``site`` with its job at ``manway_id`` (the file's seat there, else seat 0, as the
    console's ``--manway`` does)."""
    if manway_id == site.job.manway:
        return site
    return site.model_copy(update={"job": site.job.model_copy(update={"manway": manway_id, "seat": 0})})


def _twin(site_m, workdir: Path):
    from manway.twin.plant import site_scene_path
    from manway.twin.twin import Twin

    twin = Twin(site_scene_path(site_m, workdir=workdir), site=site_m)
    twin.reset(seed=0)
    return twin


# what PERCEIVE's fit hands the plant model when it sees the design (perception/wallfit.py
# AsBuilt: the design's wall at the perceived pose, the along-wall spread under its 1 mm floor)
PERCEIVED_AT_DESIGN = {"model": "design", "y_spread_m": 0.0, "seen": {}}


def _irm_plants(site_m) -> dict:
    """The compartment geometries a prepared site's IRM is searched for: ``design`` (the
    design prior: the console's overview, ``POST /api/irm/compute``) and ``perceived`` (the
    plant model PERCEIVE leaves when it sees the design: PLAN_BASE of a run,
    :func:`twin.plant_model.PlantModel.from_perception`; its sigmas shrink the opening less
    than the prior's, so its geometry, and its search, differ)."""
    from manway.twin.plant_model import PlantModel

    prior = PlantModel.design_prior(site=site_m)
    return {"design": prior,
            "perceived": PlantModel.from_perception(prior.compartment_w, PERCEIVED_AT_DESIGN, site=site_m)}


def _irm_step(site_m, workdir: Path, cache_dir: Path) -> tuple[str, dict]:
    """The task's PLAN_BASE search (server/task/phases/plan_base.py) for each geometry of
    :func:`_irm_plants`, through the disk cache: the design prior's result at the top level,
    the perceived model's under ``perceived``."""
    import numpy as np

    from manway.planning import irm
    from manway.planning.passage import BASE_POSE_C
    from manway.twin.collision import CollisionChecker

    twin = _twin(site_m, workdir)
    out = {}
    try:
        target = irm.target_in_compartment(twin)
        for name, plant in _irm_plants(site_m).items():
            checker = CollisionChecker(twin.model, MARGIN_M)
            checker.sync(twin.model, twin.data, plant.compartment_w)
            checker.apply_plant(plant)
            key = irm.disk_key(checker, target, irm.BaseGrid(), BASE_POSE_C)
            had = (cache_dir / f"{key}.npz").is_file()
            t0 = time.perf_counter()
            res = irm.cached_search(checker, target, None, prefer_c=BASE_POSE_C, disk_dir=cache_dir)
            wall = time.perf_counter() - t0
            x, y, yaw = res.b_opt
            out[name] = {"cache_file": f"irm/{key}.npz", "plant_geometry_id": plant.geometry_id,
                         "opening_diameter_m": plant.opening_diameter_m, "from_cache": had,
                         "seconds": round(wall, 3), "search_seconds": res.stats.seconds,
                         "feasible_poses": res.stats.feasible_poses, "poses": res.stats.poses_evaluated,
                         "best_count": res.stats.best_count,
                         "b_opt_c": [round(float(x), 4), round(float(y), 4), round(float(np.rad2deg(yaw)), 2)]}
    finally:
        twin.close()
    return STEP_DONE, {**out["design"], "perceived": out["perceived"]}


def passage_geometry(site_m, workdir: Path, cache_dir: Path | None = None):
    """The passage task's geometry for ``site_m``'s job man-way and seat
    (:class:`planning.passage.PassageGeometry`), the base at the b_opt of PLAN_BASE's search
    on the design prior (the console's margin, the committed policy's base pose preferred;
    through the IRM cache ``cache_dir`` when given), so that a policy trained on it stands
    where the task puts the base."""
    from manway.planning import irm
    from manway.planning import passage as ps
    from manway.twin.collision import CollisionChecker

    twin = _twin(site_m, workdir)
    try:
        target = irm.target_in_compartment(twin)
        plant = _irm_plants(site_m)["design"]
        checker = CollisionChecker(twin.model, MARGIN_M)
        checker.sync(twin.model, twin.data, plant.compartment_w)
        checker.apply_plant(plant)
        res = irm.cached_search(checker, target, None, prefer_c=ps.BASE_POSE_C, disk_dir=cache_dir)
    finally:
        twin.close()
    b = tuple(round(float(v), 6) for v in res.b_opt)
    return ps.PassageGeometry.from_site(site_m, site_m.job.manway, b, workdir=workdir)


# INSERT's stop for the goal-relative policy (server/task/phases/insert.py Policy.STOP_M/DEG):
# a trained site policy is verified as INSERT would run it
INSERT_STOP_M, INSERT_STOP_DEG = 0.003, 1.0


def _verify_step(site_m, workdir: Path, rollouts: int, seed: int, policy_dir: Path | None = None
                 ) -> tuple[str, dict]:
    """``rollouts`` policy passages, each verified on the site's model (module docstring):
    the committed policy, or (``policy_dir``) the one trained there for the man-way, run to
    INSERT's stop (3 mm / 1 deg) on its own geometry, its end within 3 mm / 1 deg counted."""
    import numpy as np

    from manway.planning import passage as ps
    from manway.planning.ppo_planner import PolicyPlanner
    from manway.planning.train_policy import load_policy, load_site_policy, site_policy_name
    from manway.planning.trajectory import verify
    from manway.twin.errors import PlanningError, VerificationError

    if policy_dir is None:
        policy, cfg = load_policy("passage_dagger")
        planner, geometry, name = PolicyPlanner(policy, cfg), None, "passage_dagger"
    else:
        policy, cfg, geometry = load_site_policy(site_m, site_m.job.manway, policy_dir)
        planner = PolicyPlanner(policy, cfg, stop_radius_m=INSERT_STOP_M, stop_angle_deg=INSERT_STOP_DEG,
                                geometry=geometry)
        name = str(policy_dir / site_policy_name(site_m.job.manway))
    twin = _twin(site_m, workdir)
    try:
        checker = twin.checker
        checker.set_margin(MARGIN_M)
        t_wc = twin.compartment_transform()
        scene = ps.PassageScene.at(t_wc, geometry=geometry)
        checker.set_base_pose(*scene.base_pose_world())
        checker.set_holding(True)
        rows = []
        for p in scene.sample_targets(np.random.default_rng(seed), rollouts):
            ro = planner.rollout(p)
            path = planner.policy_path(ro)
            how = "policy"
            if path is None:
                how = "final_approach"
                try:
                    path = planner.approach_path(ro)
                except PlanningError:
                    path = None
            if path is None:
                rows.append({"target_c": np.round(p, 4).tolist(), "ok": False, "reason": "no policy path"})
                continue
            j = len(path[0]) - 1 if how == "policy" else int(np.argmin(ro.dists))
            end = {"end_mm": round(float(ro.dists[min(j, len(ro.dists) - 1)]) * 1000, 2),
                   "end_deg": round(float(ro.angles[min(j, len(ro.angles) - 1)]), 3)}
            if how == "final_approach":
                end = {"end_mm": 0.0, "end_deg": 0.0, "policy_closest_mm": end["end_mm"]}
            try:
                verify(path[0], checker)
                rows.append({"target_c": np.round(p, 4).tolist(), "ok": True, "method": how, **end})
            except VerificationError as e:
                rows.append({"target_c": np.round(p, 4).tolist(), "ok": False, "method": how, "reason": str(e),
                             **end})
    finally:
        twin.close()
    passed = sum(r["ok"] for r in rows)
    alone = [r for r in rows if r["ok"] and r.get("method") == "policy"]
    tight = sum(r["end_mm"] <= INSERT_STOP_M * 1000 and r["end_deg"] <= INSERT_STOP_DEG for r in alone)
    return (STEP_DONE if passed == len(rows) else STEP_BLOCKED), {
        "rollouts": len(rows), "verified": passed, "margin_m": MARGIN_M, "policy": name,
        "policy_alone": len(alone), "within_3mm_1deg": tight,
        "end_mm_max": max((r["end_mm"] for r in alone), default=None),
        "end_deg_max": max((r["end_deg"] for r in alone), default=None),
        "failures": [r for r in rows if not r["ok"]][:5]}


def _campaign_step(site, manway_id: str, trials: int, workers: int, seed: int, db: Path) -> tuple[str, dict]:
    from manway.campaign.evaluate import evaluate
    from manway.planning.irm import DISK_CACHE_ENV

    t0 = time.perf_counter()
    cache_dir = db.parent / "irm"
    before = set(os.listdir(cache_dir)) if cache_dir.is_dir() else set()
    saved = os.environ.get(DISK_CACHE_ENV)
    os.environ[DISK_CACHE_ENV] = str(cache_dir)  # the trials' PLAN_BASE reads (and adds to) the directory's
    try:
        res = evaluate(trials=trials, seed=seed, workers=workers, site=site.path, manway=manway_id,
                       db_path=str(db))
    finally:
        if saved is None:
            os.environ.pop(DISK_CACHE_ENV, None)
        else:
            os.environ[DISK_CACHE_ENV] = saved
    added = sorted(set(os.listdir(cache_dir)) - before) if cache_dir.is_dir() else []
    keep = {"trials": res["trials"], "task_success_pct": res["task_success_pct"],
            "trajectory_success_pct": res["trajectory_success_pct"], "phase_failures": res["phase_failures"],
            "wall_s_per_trial": res["wall_s_per_trial"], "wall_s": round(time.perf_counter() - t0, 1),
            "workers": workers, "seeds": res["seeds"], "run_log": str(db),
            "irm_searched": added}  # geometries the prepared searches did not hold (each a new search)
    return (STEP_DONE if res["task_success_pct"] == 100.0 else STEP_BLOCKED), keep


def prepare_site(name_or_path: str, out: str | Path | None = None, resume: bool = False, rollouts: int = 10,
                 campaign_trials: int = 2, workers: int = 2, seed: int = 0, stream=None, train: bool = True,
                 manways: list[str] | None = None) -> dict:
    """See the module docstring. Returns the summary (also written as ``prepare.json``);
    ``ready`` is False when a man-way is blocked (not covered and not trained, or a
    verification or campaign failed). Raises :class:`twin.site.SiteError` before anything is
    written when the file is not valid, InvalidInputError for a bad directory or count."""
    from manway.planning import coverage
    from manway.planning.train_policy import POLICY_DIR
    from manway.site_check import check_site
    from manway.twin.site import load_site

    for name, v, lo in (("rollouts", rollouts, 0), ("campaign_trials", campaign_trials, 0), ("workers", workers, 1)):
        if not isinstance(v, int) or v < lo:
            raise InvalidInputError(f"{name} must be an integer >= {lo}, got {v!r}")
    site = load_site(name_or_path)  # SiteError: every problem, nothing written
    bad = [m for m in (manways or []) if m not in [w.id for w in site.manways]]
    if bad:
        raise InvalidInputError(f"site {site.name!r} has no man-way {bad}; it has {[w.id for w in site.manways]}")
    d = Path(out) if out is not None else default_dir(site)
    d = d.expanduser().resolve()
    if d == _source_root() or _source_root() in d.parents:
        raise InvalidInputError(f"the site directory {d} is inside the source tree {_source_root()}; give --out "
                                "a folder elsewhere")
    if d.exists() and not d.is_dir():
        raise InvalidInputError(f"the site directory {d} is a file")
    steps_dir = d / "steps"
    if steps_dir.exists() and not resume:
        shutil.rmtree(steps_dir)  # a fresh run: every step again (the IRM cache still holds)
    steps_dir.mkdir(parents=True, exist_ok=True)
    (d / "site.toml").write_bytes(Path(site.path).read_bytes())
    workdir, cache_dir = d / "scenes", d / "irm"
    policy_hash = _file_hash(POLICY_DIR / "passage_dagger.pt")
    envelope = {"diameter_m": coverage.DIAMETER_M, "wall_m": coverage.WALL_THICKNESS_M,
                "z_m": coverage.MANWAY_Z_M, "seat_tol_m": coverage.SEAT_POSITION_TOL_M}
    ids = [m.id for m in site.manways]
    if manways:
        ids = [m for m in ids if m in manways]
    n_steps = 1 + 4 * len(ids) + len(ids) * (campaign_trials > 0)
    progress = _Progress(n_steps, stream)
    base = {"sha256": site.sha256}
    t_all = time.perf_counter()
    try:
        check = _run_step(steps_dir, "check", base, lambda: (
            STEP_DONE, check_site(site.path, out=str(d / "overview.png"), irm=False, workdir=workdir)), resume,
            progress)
        rows = []
        for mid in ids:
            site_m = _site_for(site, mid)
            recs = {"irm": _run_step(steps_dir, f"irm.{mid}", {**base, "manway": mid, "margin_m": MARGIN_M},
                                     lambda site_m=site_m: _irm_step(site_m, workdir, cache_dir), resume, progress)}
            recs["coverage"] = _run_step(
                steps_dir, f"coverage.{mid}", {**base, "manway": mid, "envelope": envelope, "policy": policy_hash},
                lambda mid=mid: (STEP_DONE, {"covered": not coverage.uncovered(site, mid),
                                     "gaps": coverage.uncovered(site, mid)}), resume, progress)
            covered = recs["coverage"]["result"]["covered"]
            gaps = recs["coverage"]["result"]["gaps"]

            def policy_step(covered=covered, gaps=gaps, mid=mid):
                if covered:
                    return STEP_SKIPPED, {"policy": "passage_dagger", "trained": False,
                                          "why": "the committed policy covers this man-way and seat (its envelope: "
                                                 "planning/coverage.py); training skipped"}
                if not train:
                    return STEP_BLOCKED, {"policy": None, "trained": False, "gaps": gaps,
                                          "why": "not covered, and --no-train was given"}
                from manway.planning.train_policy import site_policy_name, train_site_policy

                old = d / "policies" / f"{site_policy_name(mid)}.json"
                rec = None
                if resume and old.is_file():  # --resume: a policy trained here before for this file and man-way
                    try:
                        rec = json.loads(old.read_text())
                    except ValueError:
                        rec = None
                    if rec is not None and (rec.get("site", {}).get("sha256") != site.sha256
                                            or rec["site"].get("manway") != mid):
                        rec = None
                reused = rec is not None
                if rec is None:
                    from manway.twin.errors import PlanningError

                    try:
                        rec = train_site_policy(site.path, mid, d / "policies",
                                                command=f"manway site prepare {site.path} (policy.{mid})",
                                                cache_dir=cache_dir)
                    except PlanningError as e:  # the expert has no way there: said, not trained
                        return STEP_BLOCKED, {"policy": None, "trained": False, "gaps": gaps,
                                              "why": f"not covered, and no policy could be trained: {e}"}
                dag = rec["dagger"]
                last = dag["final_fit"] if dag["final_fit"] and dag["final_fit"]["kept"] else \
                    dag["rounds"][dag["kept_round"]]
                return STEP_DONE, {"policy": f"policies/{site_policy_name(mid)}", "trained": True, "gaps": gaps,
                                   "why": "not covered by the committed policy: trained for this man-way and seat "
                                          "(planning/dagger.py on its geometry), warm-started from passage_dagger",
                                   "training_wall_s": rec["training_wall_s"], "training_cpu_s": rec["training_cpu_s"],
                                   "rounds": len(dag["rounds"]), "kept_round": dag["kept_round"],
                                   "validation": last["validation"], "passage_margin_m": dag["passage"]["margin_m"],
                                   "load_1min_start_end": rec["load_1min_start_end"], "command": rec["command"],
                                   "reused": reused}

            recs["policy"] = _run_step(steps_dir, f"policy.{mid}", {**base, "manway": mid, "policy": policy_hash,
                                                                     "covered": covered, "train": train},
                                       policy_step, resume, progress)
            trained = recs["policy"]["status"] == STEP_DONE
            if covered or trained:
                pdir = None if covered else d / "policies"
                recs["verify"] = _run_step(
                    steps_dir, f"verify.{mid}", {**base, "manway": mid, "policy": policy_hash, "rollouts": rollouts,
                                                 "seed": seed, "trained": recs["policy"]["inputs_hash"]
                                                 if trained else None},
                    lambda site_m=site_m, pdir=pdir: _verify_step(site_m, workdir, rollouts, seed, pdir), resume,
                    progress)
            else:
                recs["verify"] = _run_step(steps_dir, f"verify.{mid}", {**base, "manway": mid, "covered": False},
                                           lambda: (STEP_SKIPPED, {"why": "no policy for this man-way"}), resume,
                                           progress)
            if campaign_trials > 0:
                if covered and recs["verify"]["status"] == STEP_DONE:
                    recs["campaign"] = _run_step(
                        steps_dir, f"campaign.{mid}", {**base, "manway": mid, "policy": policy_hash,
                                                       "trials": campaign_trials, "seed": seed},
                        lambda mid=mid: _campaign_step(site, mid, campaign_trials, workers, seed, d / "campaign.db"),
                        resume, progress)
                else:
                    why = ("a trained man-way: the directory is a prepared one only when prepare ends; run manway "
                           "evaluate --site FILE --site-dir DIR after it" if trained else
                           "no verified policy for this man-way")
                    recs["campaign"] = _run_step(
                        steps_dir, f"campaign.{mid}", {**base, "manway": mid, "covered": covered,
                                                       "trained": trained},
                        lambda why=why: (STEP_SKIPPED, {"why": why}), resume, progress)
            rows.append({"manway": mid, "job": mid == site.job.manway,
                         "wall_s": round(sum(r["seconds"] for r in recs.values() if not r["resumed"]), 2),
                         "ready": all(r["status"] != STEP_BLOCKED for r in recs.values()),
                         "steps": {k: {"status": r["status"], "seconds": r["seconds"], "resumed": r["resumed"],
                                       "result": r["result"]} for k, r in recs.items()}})
    finally:
        progress.close()
    summary = {"site": site.name, "file": site.path, "sha256": site.sha256, "dir": str(d),
               "ready": all(r["ready"] for r in rows), "job_ready": all(r["ready"] for r in rows if r["job"]),
               "check_ok": bool(check["result"].get("ok", True)), "wall_s": round(time.perf_counter() - t_all, 2),
               "load_1min_end": round(os.getloadavg()[0], 2), "manways": rows}
    (d / "prepare.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return summary


def print_table(summary: dict, stream=None) -> None:
    """The summary table: per man-way its wall time and what it trained or skipped and why."""
    w = (sys.stdout if stream is None else stream).write
    w(f"site {summary['site']} (sha256 {summary['sha256'][:12]}) prepared in {summary['dir']} "
      f"in {summary['wall_s']:.1f} s (load {summary['load_1min_end']})\n")
    w(f"{'man-way':<10}{'wall s':>8}  {'IRM':<22}{'policy':<34}{'verify':<14}{'campaign':<12}\n")
    for r in summary["manways"]:
        st = r["steps"]
        irm = st["irm"]["result"]
        per = irm.get("perceived", {})
        irm_s = (f"{irm['seconds']:.1f}+{per.get('seconds', 0):.1f} s"
                 + (" (cache)" if irm.get("from_cache") or st["irm"]["resumed"] else ""))
        pol = st["policy"]
        pol_s = ("committed, training skipped" if pol["status"] == STEP_SKIPPED else
                 f"trained {pol['result']['training_wall_s']:.0f} s" if pol["status"] == STEP_DONE else
                 "NOT COVERED, not trained")
        ver = st["verify"]
        ver_s = (f"{ver['result']['verified']}/{ver['result']['rollouts']}" if "verified" in ver["result"]
                 else "skipped")
        camp = st.get("campaign")
        if camp is None:
            camp_s = "-"
        elif camp["status"] == STEP_SKIPPED:
            camp_s = "skipped"
        else:
            camp_s = f"{camp['result']['task_success_pct']:.0f}% of {camp['result']['trials']}"
        name = r["manway"] + (" (job)" if r["job"] else "")
        w(f"{name:<10}{r['wall_s']:>8.1f}  {irm_s:<22}{pol_s:<34}{ver_s:<14}{camp_s:<12}\n")
        if pol["status"] == STEP_BLOCKED:
            w(f"    why: {'; '.join(pol['result']['gaps'])}\n")
    if summary["ready"]:
        w("ready: every man-way\n")
    else:
        w(("the job's man-way is ready; " if summary["job_ready"] else "")
          + "NOT READY: a man-way is blocked (see its row)\n")
