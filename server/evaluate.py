"""``manway evaluate``: a campaign of trials, its JSON, the run-log records and the report."""

from __future__ import annotations

import os
import sys

from tqdm import tqdm

from server.campaign import run_campaign, summarise
from server.faults import FAULTS


def evaluate(trials: int, seed: int = 0, workers: int | None = None, fault: str = "none",
             ray_address: str | None = None, report: str | None = None, db_path: str | None = None) -> dict:
    """Run ``trials`` trials with seeds ``seed .. seed + trials - 1`` and summarise them."""
    from twin.errors import InvalidInputError

    if trials < 1:
        raise InvalidInputError(f"trials must be >= 1, got {trials}")
    if fault not in FAULTS:
        raise InvalidInputError(f"unknown fault {fault!r}; valid: {list(FAULTS)}")
    workers = workers or min(os.cpu_count() or 1, trials)
    seeds = list(range(seed, seed + trials))
    bar = tqdm(total=trials, desc="trials", file=sys.stderr, unit="trial")
    ok = {"success": 0, "failure": 0}

    def progress(rec: dict) -> None:
        ok["success" if rec.get("task_success") else "failure"] += 1
        bar.set_postfix(ok)
        bar.update(1)

    records = run_campaign(seeds, workers=workers, ray_address=ray_address, progress=progress, fault=fault)
    bar.close()
    summary = summarise(records)
    summary["fault"] = fault
    summary["seeds"] = [seeds[0], seeds[-1]]
    _log(records, summary, db_path)
    if report:
        from server.report import write_report

        write_report(report, records, summary)
    return summary


def _log(records: list[dict], summary: dict, db_path: str | None) -> None:
    """Every trial's record into the run log (replay: reset the scene with its seed)."""
    from server.runlog import RunLog
    from server.settings import Settings

    log = RunLog(db_path or Settings().db_path)
    try:
        for rec in records:
            log.append("result", "trial", rec)
        log.append("result", "campaign", {k: v for k, v in summary.items() if k != "paper"})
    finally:
        log.close()
