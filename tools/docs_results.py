"""The results pages' tables and figures, read from the benches' JSON files in ``docs/``
(an mkdocs hook: ``hooks:`` in ``mkdocs.yml``). Standard library only.

A page writes a placeholder where a number or a table goes, and the JSON is the only
place the number is written:

- ``{{ table NAME FILE }}``: a whole table (``TABLES``: planners, shift, evaluation, faults, insert);
- ``{{ value FILE PATH [xSCALE] [FMT] }}``: one number, ``PATH`` dotted into the JSON
  (``methods.passage_dagger.success_rate``), ``xSCALE`` a factor (``x1000`` for mm), ``FMT``
  a format spec (``.1f``);
- ``{{ ratio FILE PATH_A PATH_B [FMT] }}``: ``A / B``.

A placeholder that names a missing file, key or table fails the build (``PlaceholderError``).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

DOCS = Path(__file__).resolve().parents[1] / "docs"
PLACEHOLDER = re.compile(r"\{\{\s*(table|value|ratio)\s+([^}]*?)\s*\}\}")


class PlaceholderError(ValueError):
    """A placeholder that cannot be filled: what it named and what exists."""


def load(name: str, docs: Path = DOCS) -> dict:
    path = docs / name
    if not path.is_file():
        found = sorted(p.name for p in docs.glob("*.json"))
        raise PlaceholderError(f"no results file {name!r} in {docs}; there are {found}")
    return json.loads(path.read_text())


def lookup(data: Any, dotted: str) -> Any:
    node = data
    for i, key in enumerate(dotted.split(".")):
        if isinstance(node, list) and key.isdigit() and int(key) < len(node):  # a list's item by index
            node = node[int(key)]
            continue
        if not isinstance(node, dict) or key not in node:
            where = ".".join(dotted.split(".")[:i]) or "the top level"
            keys = sorted(node) if isinstance(node, dict) else type(node).__name__
            raise PlaceholderError(f"{dotted!r}: no {key!r} under {where} (there: {keys})")
        node = node[key]
    return node


def _num(value: Any, fmt: str = "", scale: float = 1.0, missing: str = "-") -> str:
    if value is None:
        return missing
    return format(value * scale, fmt) if scale != 1.0 else format(value, fmt)


def _row(cells: list[Any]) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _table(head: list[str], rows: list[list[Any]]) -> str:
    return "\n".join([_row(head), _row(["---"] * len(head)), *(_row(r) for r in rows)])


# --- the tables ------------------------------------------------------------------------------------
def planners(d: dict) -> str:
    """``manway bench planners --json``: one row per method."""
    rows = []
    for name, m in d["methods"].items():
        used = m.get("method_used")
        rows.append([
            f"`{name}`", m["targets"], _num(m["success_rate"], ".2f"),
            _num(m.get("policy_alone_success_rate"), ".2f"),
            " / ".join(str(used[k]) for k in ("policy", "final_approach", "rrtconnect")) if used else "-",
            m["collisions"],
            f"{_num(m['planning_ms']['median'], '.0f')} / {_num(m['planning_ms']['max'], '.0f')}",
            _num(m["path_length_rad"]["median"], ".2f"), _num(m["min_clearance_m"], ".0f", 1000.0),
        ])
    return _table(["method", "targets", "success", "policy alone",
                   "method_used (policy / final approach / RRTConnect)", "collisions",
                   "planning median / max [ms]", "path [rad]", "min clearance [mm]"], rows)


def shift(d: dict) -> str:
    """``manway bench perception --shift --json``: one row per condition, then all of them."""
    rows = []
    for name, c in d["conditions"].items():
        s = c["single"]
        rows.append([
            f"`{name}`: {c['what']}", c["frames"], c["correct"], c["refused"], c["wrong_confident"],
            f"{_num(c['error_mean_m'], '.1f', 1000.0)} / {_num(c['error_max_m'], '.1f', 1000.0)}",
            f"{s['correct']} / {s['refused']} / {s['wrong_confident']}", _num(c["moves_mean"], ".2f"),
            _num(c["latency_ms"]["median"], ".0f"),
        ])
    t, sf = d["totals"], d["single_frame"]
    rows.append([
        "**all**", f"**{t['frames']}**", f"**{t['correct_pct']:.1f} %**", f"{t['refused_pct']:.1f} %",
        f"**{t['wrong_confident']}**", "",
        f"{sf['correct_pct']:.1f} % / {sf['refused_pct']:.1f} % / {sf['wrong_confident']}", "",
        f"{sf['latency_ms']['median']:.0f} (CPU {sf['cpu_ms']['median']:.0f})",
    ])
    return _table(["condition", "sessions", "correct", "refused", "wrong confident", "error mean / max [mm]",
                   "first frame alone: correct / refused / wrong", "moves (mean)", "first-frame latency median [ms]"],
                  rows)


def _mm(stat: dict) -> str:
    return f"{stat['mean'] * 1000:.1f} mm mean, {stat['max'] * 1000:.1f} mm max"


def evaluation(d: dict) -> str:
    """``manway evaluate --json``: the task measured beside the paper's Table 4."""
    e, p, a = d, d["paper"], d["absolute_errors"]
    used = d["method_used"]["counts"]
    lo, hi = d["task_success_ci95"]
    done = round(d["task_success_pct"] * d["trials"] / 100)
    rows = [
        ["perception error rate, translation / orientation",
         f"**{e['perception_error_rate']['translation_pct']} % / {e['perception_error_rate']['orientation_pct']} %** "
         f"({_mm(a['perception_translation_m'])}; {a['perception_yaw_deg']['mean']:.3f} deg mean, "
         f"{a['perception_yaw_deg']['max']:.3f} deg max)",
         f"{p['perception_translation_pct']} % / {p['perception_orientation_pct']} %"],
        ["navigation error rate, translation / orientation",
         f"**{e['navigation_error_rate']['translation_pct']} % / {e['navigation_error_rate']['orientation_pct']} %** "
         f"({_mm(a['navigation_translation_m'])})", f"{p['navigation_translation_pct']} % / "
                                                 f"{p['navigation_orientation_pct']} %"],
        ["trajectory success", f"**{e['trajectory_success_pct']:g} %**", f"{p['trajectory_success_pct']:g} %"],
        ["task success", f"**{done} / {d['trials']} = {e['task_success_pct']:g} %** (95 % CI {lo:g}-{hi:g} %)",
         f"{p['task_success_pct']} %"],
        ["who carried the dam through the man-way (`method_used`)",
         f"the policy alone in **{used['policy']} / {d['trials']}**, final approach {used['final_approach']}, "
         f"RRTConnect {used['rrtconnect']}", "-"],
        ["simulated task time, median / max", f"**{e['sim_task_s']['median']:.1f} s** / {e['sim_task_s']['max']:.1f} s",
         "within 60 s"],
        ["dam vs its attach pose", f"{a['attach_error_m']['mean'] * 1000:.1f} mm mean, "
                                   f"{a['attach_error_m']['max'] * 1000:.1f} mm max (tolerance 10 mm / 3 deg)", "-"],
        ["contacts with the environment", f"{d['collisions']} trials", "-"],
        ["wall time per trial, median / max",
         f"{e['wall_s_per_trial']['median']:.1f} s / {e['wall_s_per_trial']['max']:.1f} s", "-"],
    ]
    return _table(["", f"this twin ({d['trials']} trials)", "paper (twin)"], rows)


def faults(d: dict) -> str:
    """``manway evaluate --fault-trials M --json``: one row per injected fault."""
    rows = []
    for name, f in d["faults"].items():
        o = f["outcomes"]
        stops = f["stopped_in"]
        where = ", ".join(p if len(stops) == 1 else f"{p} {n}" for p, n in stops.items())
        rows.append([f"`{name}`", f["trials"], o["success"], o["recovered"],
                     f"{o['safe_stop']} ({where})" if o["safe_stop"] else 0, o["unsafe"], f["collisions"],
                     f["unnoticed_drops"], f"{f['seeds'][0]}-{f['seeds'][1]}"])
    return _table(["fault", "trials", "success", "recovered", "safe stop", "unsafe", "contacts", "unnoticed drops",
                   "seeds"], rows)


def insert(d: dict) -> str:
    """``manway bench insert --json``: per as-built geometry, summed over its base offsets
    (those within 20 mm / 1.0 deg: every offset the bench tries); "passed after re-placing for
    clearance": the plans whose method is ``replaced+...`` (INSERT's re-placement to the
    clearest base pose after a refusal inside the envelope). The last column is the returned
    path's verification alone (``PassageMotion.verify_s``); a file from before it was
    recorded (no ``outside_planning_ms_median``) measured the plan's wall time less its
    planning as ``verification_ms_median``, and its header says so. A file scored where the
    task seats the dam (rows' ``scored``: "seated after ATTACH") counts success by the seat's
    lock after ATTACH, with ATTACH's refusals and the worst INSERT end and seated error beside."""
    if d["rows"] and all(r.get("scored") == "seated after ATTACH" for r in d["rows"]):
        return _insert_seated(d)
    rows, order = {}, []
    for r in d["rows"]:
        g = r["geometry"]
        if g not in rows:
            order.append(g)
            rows[g] = {"n": 0, "success": 0, "refused": 0, "miss": 0, "replace": 0, "unsafe": 0, "ver": [], "err": [],
                       "replaced": 0}
        t = rows[g]
        for k in ("success", "refused", "miss", "replace", "unsafe"):
            t[k] += r[k]
        t["replaced"] += sum(v for m, v in r["methods"].items() if m.startswith("replaced+"))
        t["n"] += r["targets"]
        if r["verification_ms_median"] is not None:
            t["ver"].append(r["verification_ms_median"])
        if r["dam_error_mm_max"] is not None:
            t["err"].append(r["dam_error_mm_max"])
    out = []
    for g in order:
        t = rows[g]
        ver = sorted(t["ver"])
        out.append([f"`{g}`", t["n"], f"{t['success']} ({100.0 * t['success'] / t['n']:.2f} %)", t["refused"],
                    t["miss"], t["replace"], t["replaced"], t["unsafe"], _num(max(t["err"], default=None), ".2f"),
                    _num(ver[len(ver) // 2] if ver else None, ".1f")])
    own = all("outside_planning_ms_median" in r for r in d["rows"])
    return _table(["geometry", "plans", "within 3 mm / 1 deg", "refused", "missed the tolerance", "re-place",
                   "passed after re-placing for clearance", "unsafe", "worst end error [mm]",
                   "verification [ms], median of cells" if own else
                   "plan wall less planning [ms] (verification and more), median of cells"], out)


def _insert_seated(d: dict) -> str:
    rows, order = {}, []
    for r in d["rows"]:
        g = r["geometry"]
        if g not in rows:
            order.append(g)
            rows[g] = {"n": 0, "success": 0, "refused": 0, "attach_refused": 0, "replace": 0, "unsafe": 0,
                       "replaced": 0, "ver": [], "end": [], "seated": []}
        t = rows[g]
        for k in ("success", "refused", "attach_refused", "replace", "unsafe"):
            t[k] += r[k]
        t["replaced"] += sum(v for m, v in r["methods"].items() if "replaced+" in m)  # also after re-placed+
        t["n"] += r["targets"]
        for k, key in (("ver", "verification_ms_median"), ("end", "insert_end_true_mm_max"),
                       ("seated", "seated_mm_max")):
            if r[key] is not None:
                t[k].append(r[key])
    out = []
    for g in order:
        t = rows[g]
        ver = sorted(t["ver"])
        out.append([f"`{g}`", t["n"], f"{t['success']} ({100.0 * t['success'] / t['n']:.2f} %)", t["refused"],
                    t["attach_refused"], t["replace"], t["replaced"], t["unsafe"],
                    _num(max(t["end"], default=None), ".2f"), _num(max(t["seated"], default=None), ".2f"),
                    _num(ver[len(ver) // 2] if ver else None, ".1f")])
    return _table(["geometry", "plans", "seated within 3 mm / 1 deg (seat's lock, after ATTACH)", "refused in INSERT",
                   "refused in ATTACH", "re-place", "passed after re-placing for clearance", "unsafe",
                   "worst INSERT end [mm]", "worst seated [mm]", "verification [ms], median of cells"], out)


TABLES: dict[str, Callable[[dict], str]] = {"planners": planners, "shift": shift, "evaluation": evaluation,
                                            "faults": faults, "insert": insert}


# --- the placeholders ------------------------------------------------------------------------------
def _fill(kind: str, args: list[str], docs: Path) -> str:
    if kind == "table":
        if len(args) != 2 or args[0] not in TABLES:
            raise PlaceholderError(f"table needs NAME FILE with NAME one of {sorted(TABLES)}, got {args}")
        return TABLES[args[0]](load(args[1], docs))
    n_paths = 1 if kind == "value" else 2
    if len(args) < 1 + n_paths:
        raise PlaceholderError(f"{kind} needs FILE and {n_paths} path(s), got {args}")
    data = load(args[0], docs)
    values = [lookup(data, p) for p in args[1:1 + n_paths]]
    rest = args[1 + n_paths:]
    scale = 1.0
    if rest and rest[0].startswith("x"):
        scale, rest = float(rest[0][1:]), rest[1:]
    fmt = rest[0] if rest else ""
    if len(rest) > 1:
        raise PlaceholderError(f"{kind}: unexpected {rest[1:]} (after the format {fmt!r})")
    value = values[0] / values[1] if kind == "ratio" else values[0]
    return _num(value, fmt, scale)


def render(markdown: str, docs: Path = DOCS) -> str:
    """The page with every placeholder filled from the JSON files in ``docs``."""
    return PLACEHOLDER.sub(lambda m: _fill(m.group(1), m.group(2).split(), docs), markdown)


def on_page_markdown(markdown: str, **_: Any) -> str:  # the mkdocs hook
    return render(markdown)
