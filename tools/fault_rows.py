"""Fault rows run one at a time (``manway evaluate --trials N --fault F --db LOG``) into
one results file for the docs' faults table: each run log's trial records summarised by
the campaign's own :func:`manway.campaign.evaluate.fault_summary`, with the largest seated
error of the trials that seated, the machine's software stack and where each log came
from.

    python tools/fault_rows.py LOG.sqlite3 [LOG.sqlite3 ...] --out docs/FILE.json
"""

from __future__ import annotations

import argparse
import json
import sqlite3
from pathlib import Path


def attach_vs_truth(recs: list[dict]) -> dict | None:
    """ATTACH's estimates beside the truth, over the trials that reached its look [mm]: where
    INSERT ended (the truth; as the close-range look saw it; as the pose chain had it) and
    once seated (the truth; the console's estimate)."""
    rs = [r for r in recs if r.get("attach_estimate") and r.get("insert_attach_error_m") is not None]
    if not rs:
        return None

    def mx(v):
        return round(1000 * max(v), 2)

    return {"trials": len(rs),
            "insert_end_true_mm_max": mx([r["insert_attach_error_m"] for r in rs]),
            "insert_end_seen_minus_true_mm_max": mx([abs(r["attach_estimate"]["insert_end_seen_m"]
                                                         - r["insert_attach_error_m"]) for r in rs]),
            "insert_end_pose_chain_minus_true_mm_max": mx([abs(r["attach_estimate"]["insert_end_pose_chain_m"]
                                                               - r["insert_attach_error_m"]) for r in rs]),
            "seated_true_mm_max": mx([r["attach_error_m"] for r in rs if r.get("dam_state") == "attached"] or [0.0]),
            "seated_estimate_mm_max": mx([r["attach_estimate"]["seated_m"] for r in rs])}


def rows(paths: list[Path]) -> dict:
    from manway.campaign.evaluate import fault_summary
    from manway.twin.stack import versions

    faults = {}
    for p in paths:
        with sqlite3.connect(p) as db:
            recs = [json.loads(x) for (x,) in db.execute("SELECT payload FROM log WHERE name = 'trial' ORDER BY id")]
        if not recs:
            raise SystemExit(f"{p}: no trial records (was it written by manway evaluate --db?)")
        names = {(r.get("fault") or {}).get("fault", "none") for r in recs}
        if len(names) != 1:
            raise SystemExit(f"{p}: trials of several faults {sorted(names)}; one fault per log")
        seated = [r["attach_error_m"] for r in recs if r.get("task_success") and r.get("attach_error_m") is not None]
        faults[names.pop()] = {**fault_summary(recs), "seated_error_mm_max": round(max(seated) * 1000, 2)
                               if seated else None, "attach_vs_truth": attach_vs_truth(recs), "log": p.name}
    return {"faults": faults, "versions": versions()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", nargs="+", type=Path)
    ap.add_argument("--out", required=True, type=Path)
    a = ap.parse_args()
    a.out.write_text(json.dumps(rows(a.logs), indent=1) + "\n")
    print(f"{len(a.logs)} rows -> {a.out}")


if __name__ == "__main__":
    main()
