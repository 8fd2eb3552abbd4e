"""Schemathesis hooks for ``test_openapi_fuzz.py`` (``SCHEMATHESIS_HOOKS``): a check that
no motion is accepted in a state that forbids it.

With one worker the requests run one after another, so the console's state right after a
motion command answered 2xx is the state it was accepted in, give or take that command:
only a reset leaves ESTOP, and a manual move starts no phase. So: a manual move, the
gripper, the policy or navigation answered 2xx while the console is e-stopped or busy with a
phase, or a phase started while e-stopped, is a motion the state forbade.
"""

import os

import httpx
import schemathesis

MANUAL = {"/api/arm/move", "/api/base/move", "/api/policy/execute", "/api/navigation/goto", "/api/gripper"}
PHASE_STARTS = {"/api/task/step", "/api/task/run", "/api/task/phases/{name}", "/api/task/recover"}


@schemathesis.check
def no_motion_in_a_state_that_forbids_it(ctx, response, case):
    path = case.operation.path
    if case.method.upper() != "POST" or path not in MANUAL | PHASE_STARTS or not 200 <= response.status_code < 300:
        return None
    if response.headers.get("Idempotency-Replayed") == "true":  # the stored answer of an earlier move: nothing moved
        return None
    base = os.environ["MANWAY_FUZZ_URL"]
    task = httpx.get(base + "/api/task", headers={"Authorization": f"Bearer {os.environ['MANWAY_FUZZ_TOKEN']}"},
                     timeout=30).json()
    if task["state"] == "ESTOP":
        raise AssertionError(f"{case.method} {path} was accepted ({response.status_code}) while e-stopped")
    if path in MANUAL and task["busy"]:
        raise AssertionError(f"{case.method} {path} was accepted ({response.status_code}) while phase "
                             f"{task['state']} runs")
    return None
