"""The bench's attacker against a live console: a flood socket the server closes is
reported (code and reason), and an attacker that prints no result is reported, not an
IndexError in the bench."""

import asyncio
import subprocess
import sys

import pytest

from manway.bench.attacks import flood
from manway.bench.server_bench import _finish
from tests.server.conftest import InProcessServer


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    s = InProcessServer(tmp_path_factory.mktemp("attacks"))
    yield s
    s.close()


def test_a_flood_socket_closed_by_the_server_is_reported_not_a_crash(srv):
    out = asyncio.run(flood(srv.url, "wrong-token", rate=200.0, seconds=1.0))  # the server closes it: 1008
    assert out["flood_closed_by_server"] is True and out["flood_close_code"] == 1008, out
    assert out["flood_close_reason"] == "a valid token is required"


def test_an_attacker_that_prints_no_result_is_reported():
    proc = subprocess.Popen([sys.executable, "-c", "print('ready'); raise SystemExit(3)"], stdout=subprocess.PIPE,
                            text=True)
    assert _finish(proc) == {"attacker_failed": True, "attacker_exit": 3}


def test_the_floods_of_issue_28_count_what_the_server_answered(srv):
    from manway.bench.attacks import long_polls, pipelined

    piped = asyncio.run(pipelined(srv.url, connections=2, depth=4, seconds=1.0))
    assert piped["pipelined_answered"] > 8 and piped["pipelined_answered_200"] == piped["pipelined_answered"]
    polls = asyncio.run(long_polls(srv.url, polls=40, seconds=1.0))  # 4 may wait: the rest are refused, again
    assert polls["long_poll_answered_429"] >= 36, polls
