"""A campaign on a real two-node Ray cluster on this machine: a head and a second node, each
a ``ray start`` addressed on loopback, as docs/cluster.md starts them. The documented
``manway evaluate --ray-address 127.0.0.1:PORT`` runs its trials on both nodes, one
worker per CPU of the cluster, with the code the driver shipped; a worker's error reaches
the driver."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from manway.twin.errors import UnavailableError

ROOT = Path(__file__).resolve().parents[2]
HEAD_CPUS, NODE_CPUS = 1, 2  # 3 CPUs in the cluster, more than this machine's 2 cores


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _session_pids(temp_dir: str) -> set[int]:
    """The cluster's processes: those naming its temp dir, and their descendants (workers
    rename themselves ``ray::...``). Never ``ray stop``: it ends every Ray on the machine."""
    procs: dict[int, tuple[int, str]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
                procs[int(d.name)] = (ppid, (d / "cmdline").read_bytes().decode(errors="replace"))
            except (OSError, IndexError, ValueError):
                pass
    mine = {p for p, (_, cmd) in procs.items() if temp_dir in cmd}
    grew = True
    while grew:
        kids = {p for p, (pp, _) in procs.items() if pp in mine} - mine
        grew = bool(kids)
        mine |= kids
    return mine - {os.getpid()}


def _stop(temp_dir: str) -> None:
    for sig in (signal.SIGTERM, signal.SIGKILL):
        pids = _session_pids(temp_dir)
        for p in pids:
            try:
                os.kill(p, sig)
            except ProcessLookupError:
                pass
        t0 = time.time()
        while _session_pids(temp_dir) and time.time() - t0 < 10:
            time.sleep(0.5)
    shutil.rmtree(temp_dir, ignore_errors=True)


@pytest.fixture(scope="module")
def cluster():
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'manway[cluster]')")
    ray_cli = str(Path(sys.executable).parent / "ray")
    temp_dir = tempfile.mkdtemp(prefix="mw-ray-", dir="/tmp")  # short: Ray's socket paths must fit
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    port = free_port()
    common = ["--disable-usage-stats", "--object-store-memory", str(100 * 2**20),
              "--node-ip-address", "127.0.0.1"]
    head = [ray_cli, "start", "--head", "--port", str(port), "--num-cpus", str(HEAD_CPUS), "--temp-dir", temp_dir,
            "--include-dashboard", "false", "--dashboard-agent-listen-port", str(free_port()), *common]
    node = [ray_cli, "start", "--address", f"127.0.0.1:{port}", "--num-cpus", str(NODE_CPUS),
            "--dashboard-agent-listen-port", str(free_port()), *common]
    try:
        for cmd in (head, node):
            out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=180)
            text = (out.stdout + out.stderr)[-2000:]
            # a head that cannot start here (no shared memory, ports, ...) skips; a command of
            # ours that Ray refuses, or a second node that cannot join, fails
            misuse = any(w in text for w in ("ValueError", "TypeError", "No such option", "Usage:"))
            if out.returncode != 0 and cmd is head and not misuse:
                pytest.skip(f"Ray cannot start a head here: {text[-600:]}")
            assert out.returncode == 0, f"`{' '.join(cmd[1:3])}` failed: {text}"
        yield f"127.0.0.1:{port}", temp_dir
    finally:
        _stop(temp_dir)


def test_evaluate_on_the_loopback_address_runs_trials_on_both_nodes(cluster, tmp_path):
    address, temp_dir = cluster
    db = tmp_path / "runs.sqlite3"
    # real trials, short: the gross camera mount ends each in PERCEIVE (whole tasks are the
    # trial tests' business; here the cluster's scheduling, code shipping and fault passing)
    out = subprocess.run([sys.executable, "-m", "manway.cli", "evaluate", "--trials", "3", "--seed", "40",
                          "--ray-address", address, "--fault", "camera_mount_gross", "--db", str(db), "--json"],
                         capture_output=True, text=True, timeout=900, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    summary = json.loads(out.stdout)
    assert summary["trials"] == 3 and summary["seeds"] == [40, 42]
    recs = [json.loads(p) for (p,) in sqlite3.connect(db).execute("SELECT payload FROM log WHERE name = 'trial'")]
    assert sorted(r["seed"] for r in recs) == [40, 41, 42]
    # the fault reached every worker on both nodes
    assert all(r["outcome"] == "FAULT" and r["failed_phase"] == "PERCEIVE" for r in recs), [r["reason"] for r in recs]
    nodes = {r["ray"]["node_id"] for r in recs}
    assert len(nodes) == 2, "every trial ran on one node"
    # one worker per CPU of the cluster (3), not per local core: three processes ran a trial each
    assert len({(r["ray"]["node_id"], r["ray"]["pid"]) for r in recs}) == HEAD_CPUS + NODE_CPUS
    # the code (and its models) came in Ray's runtime environment, not from the checkout
    for r in recs:
        code = Path(r["ray"]["code"])
        assert code.name == "manway" and str(code).startswith(temp_dir) and ROOT not in code.parents, code


def test_a_worker_that_cannot_start_reaches_the_driver(cluster):
    from manway.campaign.run import run_campaign

    address, _ = cluster
    t0 = time.time()
    with pytest.raises(UnavailableError) as e:
        run_campaign([1], workers=1, perception_method="no-such-method", ray_address=address)
    assert "could not start" in str(e.value) and "perception_method" in str(e.value)  # the worker's own error
    assert time.time() - t0 < 240


def test_no_head_at_the_address_fails_at_once():
    pytest.importorskip("ray")
    from manway.campaign.run import _check_head

    t0 = time.time()
    with pytest.raises(UnavailableError, match="no Ray head answers"):
        _check_head(f"127.0.0.1:{free_port()}")
    assert time.time() - t0 < 10
