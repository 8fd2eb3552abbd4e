"""Random request bodies on every command route (Hypothesis, over the OpenAPI's field
names): never a server error, and a refused command moves nothing."""

import hypothesis.strategies as st
import pytest
from hypothesis import HealthCheck, given, settings

from manway.server.api.main import create_app
from tests.server.conftest import client_for, cmd
from tests.server.conftest import settings as app_settings

FIELDS = ["q", "speed", "v", "omega", "duration_s", "on", "seed", "target_c", "x"]
scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12), st.text(max_size=5),
                    st.floats(allow_nan=False, allow_infinity=False, width=32))
values = st.recursive(scalars, lambda kids: st.lists(kids, max_size=8) | st.dictionaries(st.text(max_size=3), kids,
                                                                                       max_size=3), max_leaves=12)
bodies = st.one_of(values, st.dictionaries(st.sampled_from(FIELDS), values, max_size=4))
ROUTES = ["/api/scene/reset", "/api/gripper", "/api/arm/move", "/api/base/move", "/api/policy/execute"]


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with client_for(create_app(app_settings(tmp_path_factory.mktemp("fuzz")))) as c:
        yield c


@pytest.mark.slow
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(route=st.sampled_from(ROUTES), body=bodies, n=st.integers(0, 10**9))
def test_random_bodies_never_break_the_server(client, route, body, n):
    r = client.post(route, json=body, headers=cmd(f"fz{n}"))
    assert r.status_code in (200, 409, 422, 503), (route, body, r.status_code, r.text)
    detail = r.json().get("detail") if r.status_code != 200 else None
    if r.status_code == 422:
        assert detail  # a message (string) or FastAPI's list, never empty
    if r.status_code != 200 and route in ("/api/arm/move", "/api/base/move", "/api/policy/execute"):
        s = client.get("/api/state").json()
        assert not s["arm_moving"]  # refused: nothing started (the last example's motion was reset)
    client.post("/api/reset", headers=cmd())  # halts whatever an accepted example started


FAR_Q = [3.0, -0.349066, 2.443461, 0.0, -0.349066, -1.570796]  # joint_1 3 rad from home


@pytest.mark.parametrize("route, body, error, detail", [
    ("/api/arm/move", {"q": FAR_Q, "speed": 5e-324}, "validation",
     "body.speed: Input should be greater than or equal to 0.01"),  # was a plain-text 500 (OverflowError)
    ("/api/arm/move", {"q": FAR_Q, "speed": 1e-300}, "validation",
     "body.speed: Input should be greater than or equal to 0.01"),
    ("/api/arm/move", {"q": FAR_Q, "speed": 0.01}, "limit",
     "the move would take 283 s at speed 0.01; at most 120 s (a higher speed, or a nearer goal)"),
    ("/api/policy/execute", {"speed": 5e-324}, "validation",
     "body.speed: Input should be greater than or equal to 0.01"),
    ("/api/base/move", {"v": 0.1, "omega": 0.0, "duration_s": 5e-324}, "validation",
     "body.duration_s: Input should be greater than or equal to 0.01"),
    ("/api/navigation/goto", {"goal": {"frame": "world", "x_m": 1e6, "y_m": 0.0, "yaw_deg": 0.0}}, "invalid_input",
     "goal (1000000.000 m, 0.000 m in W) lies outside the site's floor: x in [-5, 1.5] m and y in [-3, 3] m in C "
     "expected, got (999997.400 m, 0.000 m) in C"),  # was an unbounded A* grid (~60 MB/s)
    ("/api/navigation/goto", {"goal": {"frame": "compartment", "x_m": -1e300, "y_m": 1e300, "yaw_deg": 0.0}},
     "invalid_input", None),
])
def test_inputs_that_once_broke_the_server_get_a_422_naming_the_bound(client, route, body, error, detail):
    import time

    t0 = time.perf_counter()
    r = client.post(route, json=body, headers=cmd(f"k{abs(hash(str(body)))}"))
    assert r.status_code == 422 and r.json()["error"] == error, r.text
    assert detail is None or r.json()["detail"] == detail, r.json()["detail"]
    assert time.perf_counter() - t0 < 5.0  # refused at once, nothing planned
    assert not client.get("/api/state").json()["arm_moving"]
