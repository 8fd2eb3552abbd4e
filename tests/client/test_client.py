"""The client against a live console: typed answers, typed errors, the same through the
async client; what it sends is what the console logs."""

from __future__ import annotations

import asyncio

import pytest

from manway.client import (
    AsyncClient,
    Client,
    LimitExceeded,
    NotFound,
    RequestError,
    StateConflict,
    Unauthorized,
    models,
)
from tests.server.conftest import HOME_Q, TOKEN


@pytest.fixture
def api(server):
    with Client(server.url, token=TOKEN) as c:
        yield c


def test_reads_answer_typed_records(api):
    import hashlib

    from manway.twin.site import SITES_DIR

    sha = hashlib.sha256((SITES_DIR / "testbed.toml").read_bytes()).hexdigest()
    assert api.health() == models.Health(status="ok", sim_running=True, task_state=models.TaskState.IDLE, alarms=[],
                                         stop_line=None,  # the test consoles serve no stop line
                                         site=models.SiteInfo(name="testbed", manway="hot", sha256=sha,
                                                              built_from="the committed scene", manways=["hot"]))
    assert api.auth().token_ok is True
    comps = api.components()
    assert set(comps) >= {"perception", "policy"} and all(isinstance(v, models.ComponentOut) for v in comps.values())
    assert api.keyframes()["home"] == pytest.approx(HOME_Q)
    state = api.state()
    assert isinstance(state.base_pose_w, models.PlanarPose) and state.base_pose_w.frame is models.Frame.WORLD
    assert api.task().state is models.TaskState.IDLE
    assert isinstance(api.metrics().table4, models.Table4Out)
    assert [layer.href for layer in api.layers()][:1] and api.viewer() == models.ViewerOut(enabled=False, path=None,
                                                                                           clients=0)
    assert api.camera_color()[:2] == b"\xff\xd8" and api.camera_depth()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(api.depth_cloud(stride=16).points_m) > 100
    job = api.job_procedure("full", ["hot"])
    assert isinstance(job, models.Procedure) and job.steps[0].action is models.Action.PERCEIVE
    assert [s.segment for s in job.steps if s.removal][-1] == 0


def test_a_wrong_token_raises_unauthorized_with_the_servers_detail(server):
    with Client(server.url, token="not-the-token") as bad, pytest.raises(Unauthorized) as e:
        bad.auth()
    assert (e.value.status, e.value.error, e.value.detail) == (401, "unauthorized",
                                                              "a valid bearer token is required for commands")


def test_errors_are_typed_by_their_kind(api):
    with pytest.raises(StateConflict) as e:
        api.task_approve("looks right")
    assert e.value.status == 409 and "hold" in e.value.detail
    with pytest.raises(NotFound) as e:
        api.run(10**9)
    assert e.value.status == 404 and e.value.error == "not_found"
    with pytest.raises(LimitExceeded) as e:
        api.move_arm([10.0] * 6)
    assert e.value.status == 422 and e.value.error == "limit" and "joint_1" in e.value.detail
    with pytest.raises(RequestError) as e:
        api.log(limit=5000)
    assert e.value.error == "validation" and [fe.loc for fe in e.value.errors] == [["query", "limit"]]


def test_a_bad_argument_fails_before_anything_is_sent(api):
    before = len(api.log(kind="command", limit=1000))
    with pytest.raises(ValueError):
        api.move_arm([0.0] * 5)  # five joints: the client's own model refuses it
    assert len(api.log(kind="command", limit=1000)) == before


def test_commands_run_and_are_logged_with_what_was_sent(api):
    api.reset()
    out = api.gripper(True)
    assert isinstance(out, models.GripperOut) and out.vacuum_on is True
    assert api.gripper(False).vacuum_on is False
    status = api.task_holds(before_insert=True)
    assert status.holds == models.Holds(after_perceive=False, before_insert=True)
    assert api.task_holds(before_insert=False).holds.before_insert is False
    stop = api.estop()
    assert stop.state is models.TaskState.ESTOP and stop.latency_ms >= 0
    with pytest.raises(StateConflict):
        api.move_base(0.1, 0.0, 0.5)
    assert api.reset().state is models.TaskState.IDLE
    rows = api.log(kind="command", limit=1000)
    gripper = [r.payload for r in rows if r.name == "gripper"]
    by = {"station": "script@127.0.0.1", "client": "script"}  # no station named: the script at its address
    assert gripper[-2:] == [{"on": True, "emergency_release": False, "by": by},
                            {"on": False, "emergency_release": False, "by": by}]


def test_a_retry_with_the_same_key_runs_once(api):
    api.reset()
    a = api.move_arm(HOME_Q, idempotency_key="client-test-retry")
    b = api.move_arm(HOME_Q, idempotency_key="client-test-retry")
    assert a == b
    moves = [r for r in api.log(kind="command", limit=1000) if r.name == "move_joints"]
    replays = [r for r in api.log(kind="event", limit=1000) if r.name == "idempotent_replay"]
    assert len([r for r in replays if r.payload["key"] == "client-test-retry"]) == 1 and moves


def test_the_log_head_verifies_through_the_client(api):
    head = api.log_head()
    check = api.verify_log_head(head)
    assert check.ok is True and check.rows >= head.rows


def test_the_async_client_waits_on_events_and_commands(server):
    async def main() -> tuple:
        async with AsyncClient(server.url, token=TOKEN) as api:
            health, task = await asyncio.gather(api.health(), api.task())
            seq = (await api.events()).last_seq
            waiting = asyncio.create_task(api.events(after=seq, timeout_s=10.0))
            await asyncio.sleep(0.2)
            stop = await api.estop()
            events = await waiting
            reset = await api.reset()
            return health, task, stop, events, reset

    health, task, stop, events, reset = asyncio.run(main())
    assert health.status == "ok" and isinstance(task, models.TaskStatus)
    assert stop.state is models.TaskState.ESTOP and reset.state is models.TaskState.IDLE
    states = [e for e in events.events if isinstance(e, models.StateEvent)]
    assert states and states[0].to_state is models.TaskState.ESTOP
