"""``manway evaluate``: a campaign of trials, its JSON, the run-log records and the report."""

from __future__ import annotations

import sys

from tqdm import tqdm

from manway.campaign.faults import FAULTS
from manway.campaign.run import run_campaign
from manway.campaign.summary import summarise
from manway.twin.stack import versions

FAULT_SEED_STRIDE = 10_000  # fault k's trials use seeds seed + (k + 1) * stride onwards


def evaluate(trials: int, seed: int = 0, workers: int | None = None, fault: str = "none",
             ray_address: str | None = None, report: str | None = None, db_path: str | None = None,
             fault_trials: int = 0, site: str | None = None, manway: str | None = None,
             job: str | None = None) -> dict:
    """Run ``trials`` trials with seeds ``seed .. seed + trials - 1`` and summarise them.
    With ``fault_trials`` > 0, every fault of :data:`manway.campaign.faults.FAULTS` is then injected
    into that many further trials each (fault k on seeds ``seed + (k + 1) * 10000`` on), and
    ``faults`` in the result says how each ended. ``workers``: parallel trials (default: the
    local cores, or the Ray cluster's CPUs with ``ray_address``).

    ``site`` (a site file's path or a shipped site's name) and ``manway`` (its man-way; None:
    the file's job): the twin of every trial is built from the site. Refused, with what is
    outside and by how much, where the job's man-way or seat is outside what the committed
    passage policy covers (:func:`planning.coverage.uncovered`): such a site needs a policy
    of its own. The summary names the site and its file's sha256; the as-built faults do
    not apply (the site file describes the plant) and are left out of ``fault_trials``.

    ``job`` (``install``): each trial a whole job, every segment of the site's dam
    (:mod:`manway.campaign.jobs`); the summary is Table 4 per job (no fault, no report yet)."""
    from manway.twin.errors import InvalidInputError

    if job is not None:
        from manway.campaign.jobs import JOB_KINDS

        if job not in JOB_KINDS:
            raise InvalidInputError(f"job must be one of {list(JOB_KINDS)}, got {job!r}")
        if job != "install":
            raise InvalidInputError(f"job: only 'install' jobs run yet (the removal is not implemented); got {job!r}")
        if fault != "none" or fault_trials:
            raise InvalidInputError("a job campaign injects no fault yet: leave out --fault and --fault-trials")
        if report:
            raise InvalidInputError("a job campaign writes no report yet: leave out --report")

    if trials < 1:
        raise InvalidInputError(f"trials must be >= 1, got {trials}")
    if fault not in FAULTS:
        raise InvalidInputError(f"unknown fault {fault!r}; valid: {list(FAULTS)}")
    if fault_trials < 0:
        raise InvalidInputError(f"fault_trials must be >= 0, got {fault_trials}")
    site_rec = None
    if site is not None:
        from manway.campaign.faults import FAULT_PLANT
        from manway.planning.coverage import uncovered
        from manway.twin.site import load_site, site_record

        s = load_site(site)
        gaps = uncovered(s, manway)
        site_policy = None
        if gaps:
            from manway.planning.train_policy import site_policy_name
            from manway.site_prepare import site_policy_dir

            pdir = site_policy_dir(s)
            name = site_policy_name(s.manway(manway).id)
            if pdir is None or not (pdir / f"{name}.json").is_file():
                where = "no prepared directory is in use" if pdir is None else f"none in {pdir}"
                raise InvalidInputError(
                    f"site {s.name!r} (man-way {s.manway(manway).id!r}) is not covered by the committed passage "
                    "policy: " + "; ".join(gaps) + ". A policy for it must be trained first (manway site prepare "
                    f"trains one into the site's directory; {where}); nothing was run")
            site_policy = str(pdir / name)
        if fault in FAULT_PLANT:
            raise InvalidInputError(f"fault {fault!r} builds the twin as-built; with a site file the file describes "
                                    "the plant")
        site_rec = {**site_record(s), "manway": s.manway(manway).id, "policy": site_policy or "passage_dagger"}
    seeds = list(range(seed, seed + trials))
    if job is not None:
        from manway.campaign.jobs import summarise_jobs

        records = _campaign(seeds, workers, ray_address, fault, "jobs", site, manway, job)
        summary = summarise_jobs(records)
        summary.update(seeds=[seeds[0], seeds[-1]], versions=versions(), records=records)
        if site_rec is not None:
            summary["site"] = site_rec
        _log(records, {k: v for k, v in summary.items() if k != "records"}, db_path)
        return summary
    records = _campaign(seeds, workers, ray_address, fault, "trials", site, manway)
    summary = summarise(records)
    summary["fault"] = fault
    summary["seeds"] = [seeds[0], seeds[-1]]
    summary["versions"] = versions()
    if site_rec is not None:
        summary["site"] = site_rec
    _log(records, summary, db_path)
    if fault_trials:
        from manway.campaign.faults import FAULT_PLANT

        summary["faults"] = {}
        for k, f in enumerate(FAULTS[1:]):
            if site is not None and f in FAULT_PLANT:
                continue  # the site file describes the plant (docstring)
            s0 = seed + (k + 1) * FAULT_SEED_STRIDE
            recs = _campaign(list(range(s0, s0 + fault_trials)), workers, ray_address, f, f, site, manway)
            summary["faults"][f] = fault_summary(recs)
            _log(recs, {"fault": f, **summary["faults"][f]}, db_path)
    if report:
        from manway.campaign.report import write_report

        write_report(report, records, summary)
    return summary


def _campaign(seeds: list[int], workers: int | None, ray_address: str | None, fault: str, label: str,
              site: str | None = None, manway: str | None = None, job: str | None = None) -> list[dict]:
    bar = tqdm(total=len(seeds), desc=label, file=sys.stderr, unit="job" if job else "trial")
    ok = {"success": 0, "failure": 0}

    def progress(rec: dict) -> None:
        ok["success" if rec.get("job_success" if job else "task_success") else "failure"] += 1
        bar.set_postfix(ok)
        bar.update(1)

    try:
        return run_campaign(seeds, workers=workers, ray_address=ray_address, progress=progress, fault=fault,
                            site=site, manway=manway, job=job)
    finally:
        bar.close()


def fault_summary(records: list[dict]) -> dict:
    """How a fault's trials ended: outcome counts (``success``, ``safe_stop``, ``unsafe``),
    trials with a contact, drops nobody noticed, where the safe stops happened and why."""
    from collections import Counter

    unnoticed = sum(1 for r in records if r.get("dam_state") == "loose" and "drop" not in str(r.get("reason")))
    stops = Counter(str(r.get("failed_phase") or r.get("outcome")) for r in records if not r.get("task_success"))
    reasons = Counter(str(r.get("reason"))[:120] for r in records if not r.get("task_success"))
    return {"trials": len(records),
            "outcomes": {k: sum(1 for r in records if r.get("fault_outcome") == k)
                         for k in ("success", "recovered", "safe_stop", "unsafe")},
            "collisions": sum(1 for r in records if r.get("contact_ticks")),
            "unnoticed_drops": unnoticed,
            "stopped_in": dict(stops),
            "recoveries": dict(Counter(f"{r['recovery']['way']}: {'recovered' if r['recovery']['recovered'] else 'not'}"
                                       for r in records if r.get("recovery"))),
            "reasons": dict(reasons.most_common(3)),
            "seeds": [records[0]["seed"], records[-1]["seed"]] if records else []}


def _log(records: list[dict], summary: dict, db_path: str | None) -> None:
    """Every trial's record into the run log (replay: reset the scene with its seed)."""
    from manway.server.runlog import RunLog
    from manway.server.settings import Settings

    log = RunLog(db_path or Settings().db_path)
    try:
        for rec in records:
            log.append("result", "trial", rec)
        log.append("result", "campaign", {k: v for k, v in summary.items() if k != "paper"})
    finally:
        log.close()
