"""The ``manway`` console command: ``manway serve``, ``manway bench ...``, ``manway log verify FILE``,
``manway site check FILE``, ``manway site prepare FILE``.

Every ``--json`` benchmark prints exactly one JSON object on stdout; progress goes to
stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def _emit(result: dict, as_json: bool) -> None:
    from manway.twin.stack import versions

    result = {**result, "versions": versions()}  # every record names the stack it ran on
    if as_json:
        sys.stdout.write(json.dumps(result) + "\n")
    else:
        for k, v in result.items():
            print(f"{k}: {v}")


def cmd_serve(args: argparse.Namespace) -> int:
    from manway.server.api.serve import serve

    if args.site is not None:  # the console's settings read MANWAY_SITE (server/settings.py)
        from manway.twin.site import load_site

        site = load_site(args.site)  # a bad file: every problem now, before anything starts
        os.environ["MANWAY_SITE"] = site.path
        _use_prepared(site, args.site_dir)
        if args.manway is not None:
            os.environ["MANWAY_SITE_MANWAY"] = site.manway(args.manway).id
    return serve(host=args.host, port=args.port, viser_port=args.viser_port)


def _use_prepared(site, site_dir: str | None) -> None:
    """The site's prepared directory (``manway site prepare``), when there is one: its IRM
    cache serves the searches of this process and its workers."""
    from manway.site_prepare import use_prepared

    d = use_prepared(site, site_dir)
    print(f"site {site.name}: " + (f"prepared directory {d} (its IRM cache)" if d is not None else
                                   "not prepared (manway site prepare): the IRM is searched here"), file=sys.stderr)


def cmd_site_prepare(args: argparse.Namespace) -> int:
    """Prepare a site (manway/site_prepare.py): exit 0 when every man-way is ready, 1 when
    one is blocked, 2 when the file is not valid."""
    from manway.site_prepare import prepare_site, print_table

    summary = prepare_site(args.file, out=args.out, resume=args.resume, rollouts=args.rollouts,
                           campaign_trials=args.campaign_trials, workers=args.workers, seed=args.seed,
                           train=not args.no_train, manways=args.manway)
    if args.json:
        sys.stdout.write(json.dumps(summary, default=str) + "\n")
    else:
        print_table(summary)
    return 0 if summary["ready"] else 1


def cmd_site_check(args: argparse.Namespace) -> int:
    """Validate a site file, build its twin, render the overview; exit 0 when it holds,
    1 when a man-way has no base pose to work from, 2 when the file is not valid."""
    from manway.site_check import check_site, print_summary

    summary = check_site(args.file, out=args.out, irm=not args.no_irm)
    if args.json:
        sys.stdout.write(json.dumps(summary) + "\n")
    else:
        print_summary(summary)
    return 0 if summary["ok"] else 1


def cmd_bench(args: argparse.Namespace) -> int:
    from manway.bench import BENCHES

    result = BENCHES[args.what](args)
    _emit(result, args.json)
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from manway.twin.overview import render_overview

    path = render_overview(args.out, seed=args.seed)
    print(f"wrote {path}", file=sys.stderr)
    return 0


def cmd_train_policy(args: argparse.Namespace) -> int:
    from manway.planning.train_policy import config_from_args, train, train_dagger_policy

    if getattr(args, "site", None) or getattr(args, "manway", None):
        from manway.planning.train_policy import SITE_MINUTES, train_site_policy
        from manway.twin.errors import InvalidInputError

        if not args.dagger or not args.site or not args.out_dir:
            raise InvalidInputError("a site's policy is trained with --dagger --site FILE [--manway ID] --out-dir DIR "
                                    "(a folder outside the source tree, e.g. the site's prepared directory)")
        over = {} if args.rounds is None else {"rounds": int(args.rounds)}
        if args.envs is not None:
            over["envs"] = int(args.envs)
        summary = train_site_policy(args.site, args.manway, Path(args.out_dir),
                                    command="manway " + " ".join(sys.argv[1:]),
                                    max_minutes=SITE_MINUTES if args.minutes is None else args.minutes,
                                    dagger_overrides=over)
        print(json.dumps({k: summary[k] for k in ("name", "trained_steps", "training_wall_s", "training_cpu_s")}),
              file=sys.stderr)
        return 0
    if args.dagger:
        from manway.planning.dagger import DaggerConfig
        from manway.planning.train_policy import POLICY_DIR

        summary = train_dagger_policy(DaggerConfig(), args.name or "passage_dagger",
                                      out_dir=Path(args.out_dir) if args.out_dir else POLICY_DIR,
                                      command="manway " + " ".join(sys.argv[1:]), max_minutes=args.minutes)
        print(json.dumps({k: summary[k] for k in ("name", "trained_steps", "training_wall_s")}), file=sys.stderr)
        return 0
    name = args.name or ("ppo_no_waypoint" if args.no_waypoint else "ppo_waypoint")
    summary = train(config_from_args(args), name, command="manway " + " ".join(sys.argv[1:]), figure=args.figure)
    print(json.dumps({k: summary[k] for k in ("name", "trained_steps", "training_wall_s")}), file=sys.stderr)
    return 0


def cmd_pose_dataset(args: argparse.Namespace) -> int:
    from manway.perception.dataset import TRAIN_SEED0, generate

    path = generate(args.out, args.frames, seed0=TRAIN_SEED0 if args.seed0 is None else args.seed0)
    print(f"wrote {path}", file=sys.stderr)
    return 0


def cmd_train_pose(args: argparse.Namespace) -> int:
    from pathlib import Path

    from manway.perception.dataset import TRAIN_SEED0, generate
    from manway.perception.train import DEFAULT_CHECKPOINT, train

    if not Path(args.data).exists():
        generate(args.data, args.frames, seed0=TRAIN_SEED0)
    rec = train(args.data, args.out or DEFAULT_CHECKPOINT, minutes=args.minutes,
                command="manway " + " ".join(sys.argv[1:]))
    print(json.dumps({k: rec[k] for k in ("checkpoint", "epochs", "training_time_s", "validation")}),
          file=sys.stderr)
    return 0


def cmd_log_verify(args: argparse.Namespace) -> int:
    """Check a copy of a run log offline: its chain under the key, and the signed head file
    beside it (or ``--head``). One JSON object on stdout; exit 0 when it holds, 1 when not."""
    import sqlite3

    from manway.server import logchain
    from manway.twin.errors import NotFoundError

    path = Path(args.file)
    if not path.is_file():
        raise NotFoundError(f"no run log at {path}")
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        meta = dict(db.execute("SELECT k, v FROM meta").fetchall())
    except sqlite3.Error:
        meta = {}
    finally:
        db.close()
    key = logchain.load_key(str(path), args.key, args.key_file, create=False)
    head_path = Path(args.head) if args.head else logchain.head_file_for(str(path))
    state = logchain.read_head(head_path)
    out = logchain.verify(str(path), key, int(meta.get("keyed_from", 1)), 0, None, state)
    out["head"] = str(head_path) if state is not None else "none: a cut tail cannot be ruled out"
    print(json.dumps(out))
    return 0 if out["ok"] else 1


def cmd_evaluate(args: argparse.Namespace) -> int:
    from manway.campaign.evaluate import evaluate

    if args.site is not None:
        from manway.twin.site import load_site

        _use_prepared(load_site(args.site), args.site_dir)
    elif args.site_dir is not None:
        from manway.twin.errors import InvalidInputError

        raise InvalidInputError("--site-dir needs --site")
    result = evaluate(trials=args.trials, seed=args.seed, workers=args.workers, fault=args.fault,
                      ray_address=args.ray_address, report=args.report, db_path=args.db,
                      fault_trials=args.fault_trials, site=args.site, manway=args.manway, job=args.job)
    if args.job is not None and not args.json:
        from manway.campaign.jobs import table4_job

        print(table4_job(result))
        return 0
    _emit(result, args.json)
    return 0


def build_parser() -> argparse.ArgumentParser:
    from manway.bench import BENCHES

    p = argparse.ArgumentParser(prog="manway", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("serve", help="start the operator console")
    s.add_argument("--host", default=None, help="address to listen on (default: settings)")
    s.add_argument("--port", type=int, default=None, help="HTTP port (default: settings)")
    s.add_argument("--viser-port", type=int, default=None, help="3D view port (default: settings)")
    s.add_argument("--site", default=None, help="a site file, or a shipped site's name (twin/sites/; default: the "
                                                "testbed)")
    s.add_argument("--manway", default=None, help="with --site: the man-way the job is at (default: the file's job)")
    s.add_argument("--site-dir", default=None, help="with --site: its prepared directory (default: manway site "
                                                    "prepare's, used when there)")
    s.set_defaults(func=cmd_serve)
    st = sub.add_parser("site", help="site files (twin/site.py, docs/site.md)")
    stsub = st.add_subparsers(dest="what", required=True)
    sc = stsub.add_parser("check", help="validate a site file, build its twin, render an overview, summarise")
    sc.add_argument("file", help="the site file (TOML), or a shipped site's name")
    sc.add_argument("--out", default=None, help="write the overview PNG here")
    sc.add_argument("--no-irm", action="store_true", help="skip the IRM search per man-way")
    sc.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    sc.set_defaults(func=cmd_site_check)
    sp = stsub.add_parser("prepare", help="make a site ready: the twin, IRM per man-way, the policy's coverage "
                                          "(training where not covered), verified passages, a short campaign")
    sp.add_argument("file", help="the site file (TOML), or a shipped site's name")
    sp.add_argument("--out", default=None, help="the site directory (default ~/.local/share/manway/sites/"
                                                "<name>-<sha8>; never the source tree)")
    sp.add_argument("--resume", action="store_true", help="skip the steps already done with the same inputs")
    sp.add_argument("--rollouts", type=int, default=10, help="policy passages verified on the site's model")
    sp.add_argument("--campaign-trials", type=int, default=2, help="trials of the short campaign per covered "
                                                                   "man-way (0: none)")
    sp.add_argument("--workers", type=int, default=2, help="the campaign's workers")
    sp.add_argument("--seed", type=int, default=0, help="first seed of the rollouts and the campaign")
    sp.add_argument("--manway", action="append", default=None,
                    help="prepare this man-way only (repeatable; default: every man-way of the file)")
    sp.add_argument("--no-train", action="store_true",
                    help="do not train a policy for a man-way the committed one does not cover (it ends blocked)")
    sp.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    sp.set_defaults(func=cmd_site_prepare)
    r = sub.add_parser("render", help="render the scene's overview camera to a PNG")
    r.add_argument("--out", default="docs/overview.png")
    r.add_argument("--seed", type=int, default=None, help="scenario seed (default: nominal)")
    r.set_defaults(func=cmd_render)
    t = sub.add_parser("train", help="train a learned component")
    tsub = t.add_subparsers(dest="what", required=True)
    tp = tsub.add_parser("policy", help="PPO passage policy (planning/train_policy.py)")
    tp.add_argument("--no-waypoint", action="store_true", help="ablation: no waypoint reward")
    tp.add_argument("--charge-remaining", action="store_true",
                    help="a collision also charges the distance term for the remaining steps")
    tp.add_argument("--demos", action="store_true",
                    help="clone optimised demonstrations first, then PPO (planning/pretrain.py)")
    tp.add_argument("--dagger", action="store_true",
                    help="the learned passage policy: DAgger from the windowed-RRTConnect expert (planning/dagger.py)")
    tp.add_argument("--finetune", action="store_true",
                    help="PPO fine-tuning settings (as after --demos) for the policy named by --resume")
    tp.add_argument("--success-bonus", type=float, default=None,
                    help="weight of the success term r4 (default 0, the paper's; 1000 with --demos/--finetune)")
    tp.add_argument("--robot-alone", action="store_true",
                    help="ablation: the collision query sees the robot alone, not the held dam")
    tp.add_argument("--margin", type=float, default=None, help="ablation: collision margin [m] (default 0.015)")
    tp.add_argument("--paper-targets", action="store_true",
                    help="ablation: train on the five fixed targets (planning.passage.FIXED_TARGETS_UVW)")
    tp.add_argument("--minutes", type=float, default=None, help="wall-time limit (default 12)")
    tp.add_argument("--steps", type=int, default=None, help="frame limit (default 20 M)")
    tp.add_argument("--lr", type=float, default=None, help="learning rate (default 1e-3)")
    tp.add_argument("--seed", type=int, default=None, help="training seed (default 1)")
    tp.add_argument("--name", default=None, help="file stem under planning/policies/")
    tp.add_argument("--out-dir", default=None,
                    help="with --dagger: write the policy, record and log here (default planning/policies/)")
    tp.add_argument("--site", default=None,
                    help="with --dagger: train for this site file's man-way (warm-started from passage_dagger)")
    tp.add_argument("--manway", default=None, help="with --site: the man-way id (default: the job's)")
    tp.add_argument("--rounds", type=int, default=None, help="with --site: DAgger rounds (default 5)")
    tp.add_argument("--envs", type=int, default=None, help="with --site: targets per round (default 512)")
    tp.add_argument("--resume", default=None, help="start from this saved policy (file stem)")
    tp.add_argument("--figure", default=None, help="draw every training log's reward curves into this PNG")
    tp.set_defaults(func=cmd_train_policy)
    pd = tsub.add_parser("pose-dataset", help="render the pose network's synthetic dataset")
    pd.add_argument("--out", default="data/pose_dataset.npz")
    pd.add_argument("--frames", type=int, default=3000)
    pd.add_argument("--seed0", type=int, default=None, help="first scenario seed (default 1000000)")
    pd.set_defaults(func=cmd_pose_dataset)
    pp = tsub.add_parser("pose", help="DOPE-style pose network (perception/train.py)")
    pp.add_argument("--data", default="data/pose_dataset.npz", help="dataset (rendered first if missing)")
    pp.add_argument("--frames", type=int, default=3000, help="frames when the dataset is rendered")
    pp.add_argument("--minutes", type=float, default=25.0, help="wall-time budget")
    pp.add_argument("--out", default=None, help="checkpoint (default perception/models/dope_compartment.pt)")
    pp.set_defaults(func=cmd_train_pose)
    lg = sub.add_parser("log", help="the run log")
    lsub = lg.add_subparsers(dest="what", required=True)
    lv = lsub.add_parser("verify", help="check a copy of a run log offline (exit 1 when it fails)")
    lv.add_argument("file", help="the SQLite run log")
    lv.add_argument("--key", default=None, help="the chain's key (default: the key file)")
    lv.add_argument("--key-file", default=None, help="the key file (default: FILE.key)")
    lv.add_argument("--head", default=None, help="the signed head file (default: FILE.head, if there)")
    lv.set_defaults(func=cmd_log_verify)
    ev = sub.add_parser("evaluate", help="the whole task over many randomised trials (Table 4)")
    ev.add_argument("--trials", type=int, default=20)
    ev.add_argument("--seed", type=int, default=0, help="first scenario seed; trial k uses seed + k")
    ev.add_argument("--workers", type=int, default=None,
                    help="parallel trials (default: the local cores; on Ray: the cluster's CPUs)")
    ev.add_argument("--fault", default="none", help="fault to inject in every trial (see docs/evaluation.md)")
    ev.add_argument("--fault-trials", type=int, default=0,
                    help="then inject every fault into this many further trials each (report: the Faults table)")
    ev.add_argument("--ray-address", default=None,
                    help="run on a Ray cluster: its head's HOST:PORT, or 'local' to start one here "
                         "(pip install 'manway[cluster]'; docs/cluster.md)")
    ev.add_argument("--report", default=None, help="write the Markdown report and plots here")
    ev.add_argument("--db", default=None, help="run log to record every trial in (default: settings)")
    ev.add_argument("--site", default=None, help="build every trial's twin from this site file (or shipped site); "
                                                 "refused where the committed policy does not cover it")
    ev.add_argument("--manway", default=None, help="with --site: the man-way the job is at (default: the file's job)")
    ev.add_argument("--site-dir", default=None, help="with --site: its prepared directory (default: manway site "
                                                     "prepare's, used when there)")
    ev.add_argument("--job", default=None, choices=["install", "remove", "full"],
                    help="each trial a whole job (every segment of the site's dam): Table 4 per job "
                         "(install only yet)")
    ev.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    ev.set_defaults(func=cmd_evaluate)
    b = sub.add_parser("bench", help="measure and print; goals live here, not in tests")
    b.add_argument("what", choices=sorted(BENCHES), help="what to measure")
    b.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--heatmap", default=None, help="irm: write the heat map PNG here")
    b.add_argument("--verify-samples", type=int, default=None,
                   help="irm: inferred poses to re-check exactly (default 1000)")
    b.add_argument("--trials", type=int, default=None, help="navigation: start poses to drive from (default 10)")
    b.add_argument("--targets", type=int, default=None,
                   help="planners: attach targets (default 100); verify: policy passages (default 40); "
                        "insert: per cell (default 10)")
    b.add_argument("--repeats", type=int, default=None,
                   help="verify: timed runs per passage (default 3); irm: timed searches (default 5: median, p90); "
                        "console: fresh pages whose first render is timed (default 5)")
    b.add_argument("--threads", type=int, default=None,
                   help="irm: the search's collision-check threads (default: two, or one on one core)")
    b.add_argument("--ompl-targets", type=int, default=None,
                   help="planners: targets for each OMPL row (default min(targets, 20); 0: none)")
    b.add_argument("--out", default=None,
                   help="planners: write the figures (success against time, bars, TCP paths, reward curves) into this "
                        "folder; perception --shift: perception_shift.png, a refused and a recovered session "
                        "(default: none); verify: verify_bench.json")
    b.add_argument("--scenes", type=int, default=None, help="perception: scenes (default 30)")
    b.add_argument("--cycles", type=int, default=None, help="soak: run/stop/reset cycles (default 100)")
    b.add_argument("--seconds", type=float, default=None, help="server: seconds per measure and flood (default 20)")
    b.add_argument("--cpu-load", type=int, default=None,
                   help="server: this many busy-loop processes (nice 0) run meanwhile; then only the stop path's "
                        "floods are measured")
    b.add_argument("--floods", default=None,
                   help="server: the stop path alone under these floods (comma-separated: quiet, pipelined, "
                        "long_polls, read_sockets, exhaustion, command_flood; default all)")
    b.add_argument("--figure", default=None,
                   help="perception: Fig. 8-like PNG (default: perception_icp.png in --out, else none)")
    b.add_argument("--shift", action="store_true",
                   help="perception: the shift suite (occluders, textures, sensor faults, as-built, views)")
    b.add_argument("--conditions", default=None, help="perception --shift: comma-separated condition names; "
                                                      "insert: comma-separated geometries (default all)")
    b.add_argument("--offsets", default=None,
                   help="insert: base offsets along_m,lateral_m,yaw_deg separated by ';' (default the table's); "
                        "one gives one cell per geometry, written to insert_bench_seedS_cells.json")
    b.add_argument("--records", action="store_true", help="perception --shift: every session's record in the JSON")
    b.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    from manway.twin.errors import ManwayError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ManwayError as e:  # bad input or state: one clear line, not a traceback
        print(f"manway: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
