"""The OpenAPI contract, checked by an independent fuzzer: schemathesis over ``/openapi.json``
of a live console (``--checks all``, a fixed seed, a bounded time), with and without the
token, and a check of our own that no motion is accepted in a state that forbids it
(``fuzz_hooks.py``). The console runs
the sweep phase table in lockstep (``tests/server/sweep_serve.py``: real verified joint moves
that finish at once), so nothing slow runs; every route, model, error and access rule is the product's."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.server.conftest import TOKEN, start_server

# the two runs go to two workers under -n (each starts its own console: seconds, next to the run)
pytestmark = [pytest.mark.slow, pytest.mark.spread]

HERE = Path(__file__).parent
SEED = 18
# each run's budget. With the token: at load ~15, 30 s reached only 8 of the 42 operations (its
# coverage phase alone took 33 s at load 6; 60 s then tested all 58, 287 cases). Without it every
# answer is a quick 401: at load 6, 25 s ran both phases on all 58 operations (847 cases).
SECONDS = {"with": 60, "without": 25}


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fuzz")
    proc, url = start_server(tmp, module="tests.server.sweep_serve", MANWAY_LOCKSTEP="true")
    yield url
    proc.terminate()
    proc.wait(20)


def _schemathesis(url: str, token: str | None, seconds: int) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).parent / "schemathesis"
    auth = ["-H", f"Authorization: Bearer {token}"] if token else []
    env = {**os.environ, "SCHEMATHESIS_HOOKS": "tests.server.api.fuzz_hooks", "MANWAY_FUZZ_URL": url,
           "MANWAY_FUZZ_TOKEN": TOKEN, "PYTHONPATH": str(HERE.parents[2])}
    return subprocess.run([str(exe), "--config-file", str(HERE / "schemathesis.toml"), "run", f"{url}/openapi.json",
                           "--checks", "all", "--seed", str(SEED), "--max-time", str(seconds), "-w", "1",
                           "--request-timeout", "120", *auth],
                          capture_output=True, text=True, env=env, timeout=seconds + 240)


@pytest.mark.parametrize("token", [TOKEN, None], ids=["with the token", "without"])
def test_schemathesis_finds_no_failure_in_the_contract(console, token):
    out = _schemathesis(console, token, SECONDS["with" if token else "without"])
    tail = out.stdout[-6000:]
    assert out.returncode == 0, tail
    assert " passed" in tail and "failures" not in tail.split("SUMMARY")[-1], tail
