"""Bounded work without the token (issue #28 item 2), on real sockets from several loopback
addresses (127.0.0.x, reads open to all): requests in progress and long polls, per client and in all, get 429
with Retry-After beyond their caps; read-only telemetry sockets beyond theirs close 1013;
the token and the e-stop are never counted or refused."""

import asyncio
import time

import httpx
import pytest

from tests.server.conftest import AUTH, InProcessServer


def _client(url: str, addr: str) -> httpx.AsyncClient:
    return httpx.AsyncClient(base_url=url, timeout=10, transport=httpx.AsyncHTTPTransport(local_address=addr))


async def _polls(url: str, addrs: list[str], timeout_s: float = 3.0) -> list[asyncio.Task]:
    """Long polls waiting (one per address given), once the server holds them."""
    tasks = [asyncio.create_task(_client(url, a).get("/api/events", params={"after": 10**9, "timeout_s": timeout_s}))
             for a in addrs]
    await asyncio.sleep(0.4)
    return tasks


@pytest.fixture(scope="module")
def reads(tmp_path_factory):
    s = InProcessServer(tmp_path_factory.mktemp("reads"), open_reads="all", reads_per_client=2, reads_total=4,
                        long_polls_per_client=10, long_polls_total=10)
    yield s
    s.close()


@pytest.fixture(scope="module")
def polls(tmp_path_factory):
    s = InProcessServer(tmp_path_factory.mktemp("polls"), open_reads="all", long_polls_per_client=2, long_polls_total=3,
                        telemetry_max_per_client=1)
    yield s
    s.close()


def test_requests_in_progress_are_capped_per_client_and_in_all_but_never_the_token_or_the_stop(reads):
    async def main():
        held = await _polls(reads.url, ["127.0.0.1", "127.0.0.1"])  # two requests in progress from .1
        async with _client(reads.url, "127.0.0.1") as c1, _client(reads.url, "127.0.0.3") as c3:
            per = await c1.get("/api/health")
            held += await _polls(reads.url, ["127.0.0.2", "127.0.0.2"])  # four in all
            total = await c3.get("/api/health")
            authed = await c3.get("/api/health", headers=AUTH)
            stop_no_token = await c3.post("/api/estop")
            stop = await c1.post("/api/estop", headers=AUTH)
            await c1.post("/api/reset", headers=AUTH)
        done = await asyncio.gather(*held)
        return per, total, authed, stop_no_token, stop, done

    per, total, authed, stop_no_token, stop, done = asyncio.run(main())
    assert per.status_code == 429 and per.headers["retry-after"] == "1"
    assert per.json()["error"] == "rate_limited" and "MANWAY_READS_PER_CLIENT=2" in per.json()["detail"]
    assert total.status_code == 429 and "MANWAY_READS_TOTAL=4" in total.json()["detail"]
    assert authed.status_code == 200
    assert stop_no_token.status_code == 401  # the stop is not counted: refused for its token, not the cap
    assert stop.status_code == 200 and stop.json()["state"] == "ESTOP"
    assert all(r.status_code == 200 for r in done)
    with httpx.Client(base_url=reads.url) as c:  # all released
        assert c.get("/api/health").status_code == 200


def test_long_polls_are_capped_per_client_and_in_all_and_woken_by_an_event(polls):
    async def main():
        held = await _polls(polls.url, ["127.0.0.1", "127.0.0.1"])
        async with _client(polls.url, "127.0.0.1") as c1, _client(polls.url, "127.0.0.3") as c3:
            per = await c1.get("/api/events", params={"timeout_s": 5})
            no_wait = await c1.get("/api/events")  # not a long poll: served
            held += await _polls(polls.url, ["127.0.0.2"])
            total = await c3.get("/api/events", params={"timeout_s": 5})
            last = (await c3.get("/api/events")).json()["last_seq"]
            t0 = time.perf_counter()
            woken = asyncio.create_task(c3.get("/api/events", params={"after": last, "timeout_s": 20},
                                               headers=AUTH))  # the token is not capped
            await asyncio.sleep(0.3)
            await c3.post("/api/estop", headers=AUTH)  # an event: ESTOP
            answer = await woken
            waited = time.perf_counter() - t0
            await c3.post("/api/reset", headers=AUTH)
        await asyncio.gather(*held)
        return per, no_wait, total, answer, waited

    per, no_wait, total, answer, waited = asyncio.run(main())
    assert per.status_code == 429 and "MANWAY_LONG_POLLS_PER_CLIENT=2" in per.json()["detail"]
    assert per.headers["retry-after"] == "1"
    assert no_wait.status_code == 200
    assert total.status_code == 429 and "MANWAY_LONG_POLLS_TOTAL=3" in total.json()["detail"]
    assert answer.status_code == 200 and answer.json()["events"] and waited < 5.0


def test_read_sockets_are_capped_per_client_address(polls):
    import websockets

    ws_url = polls.url.replace("http", "ws") + "/ws/telemetry"

    async def main():
        first = await websockets.connect(ws_url, local_addr=("127.0.0.1", 0))
        await first.recv()
        second = await websockets.connect(ws_url, local_addr=("127.0.0.1", 0))
        try:
            await asyncio.wait_for(second.recv(), 5)
            code = None
        except websockets.ConnectionClosed as e:
            code, reason = e.rcvd.code, e.rcvd.reason
        other = await websockets.connect(ws_url, local_addr=("127.0.0.2", 0))
        other_ok = "telemetry" in await asyncio.wait_for(other.recv(), 5)
        for w in (first, second, other):
            await w.close()
        return code, reason, other_ok

    code, reason, other_ok = asyncio.run(main())
    assert code == 1013 and "MANWAY_TELEMETRY_MAX_PER_CLIENT" in reason
    assert other_ok


def test_a_long_poll_whose_client_left_frees_its_slot_at_once(polls):
    import socket

    host, port = polls.url.removeprefix("http://").split(":")
    req = f"GET /api/events?after=1000000000&timeout_s=30 HTTP/1.1\r\nHost: {host}\r\n\r\n".encode()
    gone = []
    for _ in range(2):  # the client's two slots, then it hangs up
        s = socket.create_connection((host, int(port)))
        s.sendall(req)
        gone.append(s)
    time.sleep(0.3)
    with httpx.Client(base_url=polls.url) as c:
        assert c.get("/api/events", params={"after": 10**9, "timeout_s": 1}).status_code == 429
        for s in gone:
            s.close()
        time.sleep(0.3)
        assert c.get("/api/events", params={"after": 10**9, "timeout_s": 0.2}).status_code == 200
