"""The campaign report: ``docs/evaluation.md`` with Table 4 beside the paper's, the failure
breakdown and plots, all written by ``manway evaluate --report``."""

from __future__ import annotations

import platform
from pathlib import Path

from matplotlib.figure import Figure

from manway.campaign.faults import FAULT_WHAT
from manway.twin.stack import describe


def _fmt(v, unit: str = "") -> str:
    if v is None:
        return "n/a"
    return f"{v:.2f}{unit}" if isinstance(v, float) else f"{v}{unit}"


def write_report(path: str | Path, records: list[dict], summary: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stem = path.stem
    fig_path = path.parent / f"{stem}_errors.png"
    _plots(fig_path, records)
    p, s = summary["paper"], summary
    lo, hi = s["task_success_ci95"]
    ab = s["absolute_errors"]
    lines = [
        "# Evaluation: the whole task in the twin",
        "",
        f"Written by `manway evaluate --trials {s['trials']} --seed {s['seeds'][0]} --fault {s['fault']} "
        + (f"--site {s['site']['name']} " if s.get("site") else "")
        + (f"--fault-trials {next(iter(s['faults'].values()))['trials']} " if s.get("faults") else "")
        + f"--report {path}` on {platform.node() or 'this machine'} ({platform.processor() or platform.machine()}, "
        "2 CPU cores, software rendering). Each trial is a fresh randomised scene (compartment pose, robot start, "
        "lighting, sensor noise) run headless through the console's own task state machine in lockstep "
        "simulation; the phases see only their own estimates, the twin's truth is used for scoring. "
        "Replay any trial in the console: `POST /api/scene/reset {\"seed\": S}`, then run the task.",
        "",
        f"Software: {describe()}.",
        "",
        *([f"Site: `{s['site']['name']}` (man-way `{s['site']['manway']}`; the file's sha256 "
           f"`{s['site']['sha256']}`): every trial's twin built from it.", ""] if s.get("site") else []),
        "## Table 4",
        "",
        "| | this twin | paper (twin) |",
        "|---|---|---|",
        f"| perception error rate, translation | {_fmt(s['perception_error_rate']['translation_pct'], ' %')} | "
        f"{p['perception_translation_pct']} % |",
        f"| perception error rate, orientation | {_fmt(s['perception_error_rate']['orientation_pct'], ' %')} | "
        f"{p['perception_orientation_pct']} % |",
        f"| navigation error rate, translation | {_fmt(s['navigation_error_rate']['translation_pct'], ' %')} | "
        f"{p['navigation_translation_pct']} % |",
        f"| navigation error rate, orientation | {_fmt(s['navigation_error_rate']['orientation_pct'], ' %')} | "
        f"{p['navigation_orientation_pct']} % |",
        f"| trajectory success | {_fmt(s['trajectory_success_pct'], ' %')} | {p['trajectory_success_pct']} % |",
        f"| task success (95 % CI) | {_fmt(s['task_success_pct'], ' %')} ({lo}-{hi} %) | "
        f"{p['task_success_pct']} % |",
        f"| simulated task time, median / max | {_fmt(s['sim_task_s']['median'], ' s')} / "
        f"{_fmt(s['sim_task_s']['max'], ' s')} | within 60 s |",
        "",
        "Error rates are the paper's: |d* - d| / d for the distance from the robot's start to the "
        "compartment (perception) or to the planned base pose (navigation), and |psi* - psi| / |psi| for "
        "the yaw (trials where |psi| < 1 deg leave the yaw rate out).",
        "",
        "## Absolute errors",
        "",
        "| | mean | median | max |",
        "|---|---|---|---|",
    ]
    for key, label, scale, unit in (("perception_translation_m", "perception, translation", 1000, " mm"),
                                    ("perception_yaw_deg", "perception, yaw", 1, " deg"),
                                    ("navigation_translation_m", "navigation, translation", 1000, " mm"),
                                    ("navigation_yaw_deg", "navigation, yaw", 1, " deg"),
                                    ("placement_vs_true_b_opt_m", "base vs the true b_opt", 1000, " mm"),
                                    ("attach_error_m", "dam vs its attach pose", 1000, " mm")):
        st = ab[key]
        cells = [_fmt(st[k] * scale if st[k] is not None else None, unit) for k in ("mean", "median", "max")]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "## Failures", "", "| phase | trials that stopped there |", "|---|---|"]
    for phase, n in s["phase_failures"].items():
        lines.append(f"| {phase} | {n} |")
    lines += ["", f"Trials with any contact between the robot (or the held dam) and the environment: "
              f"{s['collisions']}. Trials faster than real time: {s['faster_than_real_time']} of {s['trials']}.", ""]
    reasons: dict[str, list[int]] = {}
    for r in records:
        if not r.get("task_success"):
            reasons.setdefault(str(r.get("reason"))[:160], []).append(r["seed"])
    if reasons:
        lines += ["| reason | seeds |", "|---|---|"]
        for why, seeds in sorted(reasons.items(), key=lambda kv: -len(kv[1])):
            lines.append(f"| {why.replace('|', '/')} | {', '.join(map(str, seeds[:12]))}"
                         f"{' ...' if len(seeds) > 12 else ''} |")
    faults = summary.get("faults") or {}
    if faults:
        n = next(iter(faults.values()))["trials"]
        lines += ["", "## Faults", "",
                  f"`--fault-trials {n}`: each fault injected into {n} further fresh trials. Every trial must end "
                  "in success (after recovery) or a safe stop with its reason, never in a contact or an "
                  "unnoticed drop.", "",
                  "| fault | what | success | recovered | safe stop | unsafe | contacts | unnoticed drops | stopped in "
                  "| most common reason |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for f, fs in faults.items():
            o = fs["outcomes"]
            where = ", ".join(f"{k} {v}" for k, v in fs["stopped_in"].items()) or "-"
            why = next(iter(fs["reasons"]), "-").replace("|", "/")
            lines.append(f"| `{f}` | {FAULT_WHAT.get(f, '')} | {o['success']} | {o.get('recovered', 0)} | "
                         f"{o['safe_stop']} | {o['unsafe']} | "
                         f"{fs['collisions']} | {fs['unnoticed_drops']} | {where} | {why} |")
    lines += ["", f"![errors]({fig_path.name})", ""]
    path.write_text("\n".join(lines))
    return path


def _plots(path: Path, records: list[dict]) -> None:
    per = [r["perception"] for r in records if "perception" in r]
    nav = [r["navigation"] for r in records if "navigation" in r]
    times = [r["sim_task_s"] for r in records if r.get("outcome") == "DONE" and r.get("sim_task_s")]
    fig = Figure(figsize=(13, 3.6))  # its own figure: no pyplot state
    ax = fig.subplots(1, 3)
    ax[0].hist([p["translation_m"] * 1000 for p in per], bins=20, color="#3b7dd8")
    ax[0].set(title="perception translation error", xlabel="mm", ylabel="trials")
    ax[1].hist([x["translation_m"] * 1000 for x in nav], bins=20, color="#2a9d5c")
    ax[1].set(title="navigation translation error", xlabel="mm")
    ax[2].hist(times, bins=20, color="#d8843b")
    ax[2].set(title="simulated task time (DONE trials)", xlabel="s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
