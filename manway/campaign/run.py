"""Running many trials: in worker processes on the local cores, or on a Ray cluster."""

from __future__ import annotations

import os

from manway.campaign.trials import TrialRunner

_RUNNER: TrialRunner | None = None


def _init_worker(perception_method: str, fault: str = "none") -> None:
    global _RUNNER
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    from manway.campaign.faults import FAULT_SCENE

    _RUNNER = TrialRunner(perception_method=perception_method, scene=FAULT_SCENE.get(fault, "nominal"))
    _RUNNER.fault = fault


def _run_one(seed: int) -> dict:
    assert _RUNNER is not None
    try:
        return _RUNNER.run(seed, getattr(_RUNNER, "fault", "none"))
    except Exception as e:  # a trial that breaks the harness is a failed trial, with its reason
        return {"seed": int(seed), "outcome": "ERROR", "reason": f"{type(e).__name__}: {e}", "failed_phase": None,
                "task_success": False, "trajectory_success": False, "contact_ticks": 0, "sim_task_s": None,
                "wall_s": None}


def run_campaign(seeds: list[int], workers: int = 2, perception_method: str = "hybrid",
                 ray_address: str | None = None, progress=None, fault: str = "none") -> list[dict]:
    """Run the trials of ``seeds``; ``progress(record)`` is called as each one ends."""
    records: list[dict] = []
    if ray_address:
        return _run_ray(seeds, workers, perception_method, ray_address, progress, fault)
    if workers <= 1:
        _init_worker(perception_method, fault)
        for s in seeds:
            records.append(_run_one(s))
            if progress:
                progress(records[-1])
        return records
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # GL contexts and threads do not survive a fork
    with ctx.Pool(workers, initializer=_init_worker, initargs=(perception_method, fault)) as pool:
        for rec in pool.imap_unordered(_run_one, seeds):
            records.append(rec)
            if progress:
                progress(rec)
    return sorted(records, key=lambda r: r["seed"])


def _run_ray(seeds, workers, perception_method, address, progress, fault="none") -> list[dict]:
    import ray

    if address == "local":
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    else:
        ray.init(address=address, log_to_driver=False)

    @ray.remote(num_cpus=1)
    class Worker:
        def __init__(self, method, fault):
            _init_worker(method, fault)

        def run(self, seed):
            return _run_one(seed)

    try:
        actors = [Worker.remote(perception_method, fault) for _ in range(workers)]
        pending = {actors[i % workers].run.remote(s): s for i, s in enumerate(seeds)}
        records = []
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                pending.pop(ref)
                records.append(ray.get(ref))
                if progress:
                    progress(records[-1])
        return sorted(records, key=lambda r: r["seed"])
    finally:
        ray.shutdown()

