"""Running many trials: in worker processes on the local cores, or on a Ray cluster.

On a cluster (``ray_address`` ``HOST:PORT``, the head's address; ``pip install
'manway[cluster]'``), one worker per CPU of the cluster (at most one per trial) runs trial
after trial as it frees up; the driver ships this ``manway`` package, its policies and its
pose network to every node in Ray's runtime environment (``py_modules``), so a node needs
only the same dependencies installed (the same ``constraints.txt``), not a checkout. A
trial that raises comes back as an ``ERROR`` record with its node and traceback, and is
reported on the driver's stderr; a worker that cannot start raises
:class:`~manway.twin.errors.UnavailableError` naming the node and the worker's traceback.
docs/cluster.md says how to start a cluster.
"""

from __future__ import annotations

import os
import sys
import traceback

from manway.campaign.trials import TrialRunner

_RUNNER: TrialRunner | None = None
# the parts of the package that live outside manway/ in a checkout (pyproject.toml's package-dir)
_MAPPED = ("twin", "perception", "planning", "server", "static")


def _init_worker(perception_method: str, fault: str = "none", site: str | None = None,
                 manway: str | None = None, job: str | None = None) -> None:
    """This process's trial runner; ``site`` (a site file's path or a shipped site's name,
    :mod:`twin.site`) and ``manway`` build its twin from a site."""
    global _RUNNER
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    from manway.campaign.faults import FAULT_PLANT, FAULT_SCENE

    plant = FAULT_PLANT.get(fault)
    if site is not None:
        plant = {**(plant or {}), "site": site, "site_manway": manway}
    _RUNNER = TrialRunner(perception_method=perception_method, scene=FAULT_SCENE.get(fault, "nominal"),
                          plant=plant)
    _RUNNER.fault = fault
    _RUNNER.job = job  # each trial a whole job of this kind (manway.campaign.jobs)


def _run_one(seed: int) -> dict:
    assert _RUNNER is not None
    try:
        if getattr(_RUNNER, "job", None):
            from manway.campaign.jobs import run_job

            return run_job(_RUNNER, seed, _RUNNER.job)
        return _RUNNER.run(seed, getattr(_RUNNER, "fault", "none"))
    except Exception as e:  # a trial that breaks the harness is a failed trial, with its reason
        return {"seed": int(seed), "outcome": "ERROR", "reason": f"{type(e).__name__}: {e}", "failed_phase": None,
                "task_success": False, "trajectory_success": False, "contact_ticks": 0, "sim_task_s": None,
                "wall_s": None, "traceback": traceback.format_exc(limit=-8)}


def run_campaign(seeds: list[int], workers: int | None = None, perception_method: str = "hybrid",
                 ray_address: str | None = None, progress=None, fault: str = "none", site: str | None = None,
                 manway: str | None = None, job: str | None = None) -> list[dict]:
    """Run the trials of ``seeds``; ``progress(record)`` is called as each one ends.
    ``job``: each trial a whole job of that kind (:mod:`manway.campaign.jobs`; local workers only).
    ``workers``: parallel trials (default: the local cores, or the Ray cluster's CPUs; never
    more than the trials). ``site``, ``manway``: the twin built from a site file (local
    workers only)."""
    if ray_address and site is not None:
        from manway.twin.errors import InvalidInputError

        raise InvalidInputError("a site campaign runs on the local cores only for now (the site file is not "
                                "shipped to a Ray cluster's nodes); leave out ray_address")
    if ray_address and job is not None:
        from manway.twin.errors import InvalidInputError

        raise InvalidInputError("a job campaign runs on the local cores only for now; leave out ray_address")
    if ray_address:
        return _run_ray(seeds, workers, perception_method, ray_address, progress, fault)
    workers = min(workers or os.cpu_count() or 1, len(seeds))
    records: list[dict] = []
    if workers <= 1:
        _init_worker(perception_method, fault, site, manway, job)
        for s in seeds:
            records.append(_run_one(s))
            if progress:
                progress(records[-1])
        return records
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # GL contexts and threads do not survive a fork
    with ctx.Pool(workers, initializer=_init_worker, initargs=(perception_method, fault, site, manway, job)) as pool:
        for rec in pool.imap_unordered(_run_one, seeds):
            records.append(rec)
            if progress:
                progress(rec)
    return sorted(records, key=lambda r: r["seed"])


def package_copy(dest: str) -> str:
    """The importable ``manway`` package as one folder under ``dest`` (what Ray ships to the
    nodes): an editable install maps ``manway.twin`` and the others from the checkout's
    top-level folders, an installed one has them inside ``manway/`` already."""
    import importlib.util
    import shutil
    from pathlib import Path

    import manway

    skip = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    src = Path(manway.__path__[0])
    root = Path(dest) / "manway"
    shutil.copytree(src, root, ignore=skip)
    for name in _MAPPED:
        spec = importlib.util.find_spec(f"manway.{name}")
        where = Path(spec.submodule_search_locations[0]) if spec and spec.submodule_search_locations else None
        if where is not None and where.resolve() != (src / name).resolve():
            shutil.copytree(where, root / name, ignore=skip, dirs_exist_ok=True)
    return str(root)


def _check_head(address: str) -> None:
    """Fail at once, saying what to pass, where ``ray.init`` would wait: no head answers at
    ``address``, or it answers on loopback only while Ray (which replaces a loopback host
    by this machine's address before it connects) would connect through that address."""
    import ipaddress
    import socket

    import ray.util

    from manway.twin.errors import UnavailableError

    host, _, port = address.rpartition(":")
    host = host.strip("[]")
    if not host or not port.isdigit():
        raise UnavailableError(f"--ray-address {address!r}: expected HOST:PORT, the head's address "
                               "(`ray start --head --port PORT` prints it)")

    def answers(h: str) -> bool:
        try:
            socket.create_connection((h, int(port)), timeout=5).close()
            return True
        except OSError:
            return False

    if not answers(host):
        raise UnavailableError(f"no Ray head answers at {address} (start one with `ray start --head --port {port}`)")
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if loopback:
        ip = ray.util.get_node_ip_address()
        if not answers(ip):
            raise UnavailableError(
                f"the Ray head at {address} listens on loopback only, but Ray connects to a head on this "
                f"machine through its address {ip}: pass --ray-address {ip}:{port}, with the head started as "
                f"`ray start --head --port {port} --node-ip-address {ip}` (docs/cluster.md)")


def _run_ray(seeds, workers, perception_method, address, progress, fault="none") -> list[dict]:
    import tempfile

    from manway.twin.errors import UnavailableError

    try:
        import ray
        from ray.util import ActorPool
    except ImportError as e:
        raise UnavailableError(f"Ray is not installed ({e}): pip install 'manway[cluster]'") from e

    env = {"OMP_NUM_THREADS": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    tmp = tempfile.TemporaryDirectory(prefix="manway-ray-")
    if address == "local":
        ray.init(num_cpus=workers or os.cpu_count(), include_dashboard=False, log_to_driver=False,
                 runtime_env={"env_vars": env})
    else:
        _check_head(address)
        ray.init(address=address, log_to_driver=False,
                 runtime_env={"py_modules": [package_copy(tmp.name)], "env_vars": env})

    @ray.remote(num_cpus=1)
    class Worker:
        def __init__(self, method, fault):
            _init_worker(method, fault)

        def where(self) -> dict:
            import manway

            ctx = ray.get_runtime_context()
            return {"node_id": ctx.get_node_id(), "node_ip": ray.util.get_node_ip_address(), "pid": os.getpid(),
                    "code": manway.__path__[0]}

        def run(self, seed):
            rec = _run_one(seed)
            rec["ray"] = self.where()
            return rec

    try:
        cpus = int(ray.cluster_resources().get("CPU", 0))
        if cpus < 1:
            raise UnavailableError(f"the Ray cluster at {address} has no CPUs for the trials")
        n = max(1, min(workers or cpus, cpus, len(seeds)))
        actors = [Worker.remote(perception_method, fault) for _ in range(n)]
        try:
            ray.get([a.where.remote() for a in actors])  # every worker started (or why not)
        except ray.exceptions.RayError as e:
            raise UnavailableError(f"a Ray worker could not start: {e}") from e
        records = []
        for rec in ActorPool(actors).map_unordered(lambda a, s: a.run.remote(s), seeds):
            if rec.get("outcome") == "ERROR":
                print(f"manway: trial {rec['seed']} failed on node {rec['ray']['node_ip']} "
                      f"({rec['ray']['node_id'][:8]}): {rec['reason']}\n{rec.get('traceback', '')}",
                      file=sys.stderr, flush=True)
            records.append(rec)
            if progress:
                progress(rec)
        return sorted(records, key=lambda r: r["seed"])
    except ray.exceptions.RayError as e:
        raise UnavailableError(f"a Ray worker failed: {e}") from e
    finally:
        ray.shutdown()
        tmp.cleanup()
