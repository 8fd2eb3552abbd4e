"""Random command sequences against the real app (Hypothesis stateful testing): every
response matches the transition rules, and a refused command (409) changes nothing."""

import hypothesis.strategies as st
import pytest
from hypothesis import HealthCheck, settings
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from manway.server.api.main import create_app
from manway.server.task.machine import PHASES
from tests.server.conftest import AUTH, HOME_Q, client_for, cmd, task_record, wait_still
from tests.server.conftest import settings as app_settings
from tests.server.sweep import SWEEP

REST = ("FAULT", "ESTOP", "DONE", "STOPPED")


class Console(RuleBasedStateMachine):
    @initialize()
    def start(self):
        import tempfile
        from pathlib import Path

        self.tmp = tempfile.TemporaryDirectory()
        self.cm = client_for(create_app(app_settings(Path(self.tmp.name)), handlers=SWEEP))
        self.c = self.cm.__enter__()
        self.state, self.done, self.n = "IDLE", [], 0
        self.interrupted = False  # a run stopped part-way (an e-stop between its phases)

    def teardown(self):
        if hasattr(self, "cm"):
            self.cm.__exit__(None, None, None)
            self.tmp.cleanup()

    def key(self):
        self.n += 1
        return f"k{self.n}"

    def next_phase(self):
        if self.state in REST:
            return None
        return PHASES[0] if self.state == "IDLE" else PHASES[PHASES.index(self.state) + 1]

    def expect_refused(self, r, before):
        assert r.status_code == 409, r.text
        assert task_record(self.c) == before

    def advance(self, r, phase):
        assert r.status_code == 200, r.text
        self.done.append(phase)
        self.state = "DONE" if phase == PHASES[-1] else phase
        assert r.json()["state"] == self.state and set(r.json()["results"]) == set(self.done)

    @rule()
    def step(self):
        before, nxt = task_record(self.c), self.next_phase()
        r = self.c.post("/api/task/step", params={"wait": True}, headers=cmd(self.key()))
        self.expect_refused(r, before) if nxt is None else self.advance(r, nxt)

    @rule(name=st.sampled_from(PHASES))
    def run_phase(self, name):
        before, nxt = task_record(self.c), self.next_phase()
        r = self.c.post(f"/api/task/phases/{name}", params={"wait": True}, headers=cmd(self.key()))
        self.expect_refused(r, before) if name != nxt else self.advance(r, name)

    @rule()
    def abort(self):
        self.expect_refused(self.c.post("/api/task/abort", headers=AUTH), task_record(self.c))

    @rule()
    def hand_over(self):
        # the sweep table's ATTACH locks no segment and records none: refused in every state, nothing changed
        self.expect_refused(self.c.post("/api/task/segment/hand-over", headers=AUTH), task_record(self.c))

    @rule()
    def estop(self):
        assert self.c.post("/api/estop", headers=AUTH).json()["state"] == "ESTOP"
        self.interrupted = self.interrupted or self.state in PHASES  # a run part-way stays stopped
        self.state = "ESTOP"

    @rule()
    def reset(self):
        want = "STOPPED" if self.state == "ESTOP" and self.interrupted else "IDLE"
        assert self.c.post("/api/reset", headers=AUTH).json()["state"] == want
        self.state = want
        if want == "IDLE":
            self.done, self.interrupted = [], False

    @rule(seed=st.integers(0, 50))
    def scene_reset(self, seed):
        before = task_record(self.c)
        r = self.c.post("/api/scene/reset", json={"seed": seed}, headers=AUTH)
        if self.state == "ESTOP":
            self.expect_refused(r, before)
        else:
            assert r.status_code == 200
            self.state, self.done, self.interrupted = "IDLE", [], False

    @rule(dq=st.floats(-0.2, 0.2))
    def move_arm(self, dq):
        q = list(HOME_Q)
        q[0] += dq
        before = task_record(self.c)
        r = self.c.post("/api/arm/move", json={"q": q}, headers=cmd(self.key()))
        if self.state == "ESTOP":
            self.expect_refused(r, before)
        else:
            assert r.status_code == 200, r.text
            wait_still(self.c)

    @invariant()
    def stopped_only_in_estop(self):
        if hasattr(self, "c"):
            s = self.c.get("/api/state").json()
            assert s["stopped"] == (self.state == "ESTOP") and s["task"]["state"] == self.state


Console.TestCase.settings = settings(max_examples=12, stateful_step_count=12, deadline=None,
                                     suppress_health_check=[HealthCheck.too_slow])
TestConsole = pytest.mark.slow(Console.TestCase)
