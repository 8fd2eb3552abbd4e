"""The job's procedure view in a real browser (Debian's Chromium) against a live ``manway serve``
of the two-segment testbed (twin/sites/testbed_two.toml): a two-segment install started from
the page (static/job.js), the hold before segment 1's INSERT approved on the page, segment 2
e-stopped from the page and the job resumed from the page, every step done in the list at the
end; the step list, its holds, its stop and its times against the run history as the page
shows them; axe-core finds nothing serious at 1600 x 1000 and 1024 x 768; screenshots of the
procedure view at both sizes in the test's tmp dir (``manway tour job --out DIR`` writes the
same ones for the docs).

One test on purpose (one console, one job: the suite is near its time limit)."""

import re
from pathlib import Path

import httpx
import pytest

from manway.server.view.browser_tour import CHROMIUM, job_tour, wait_text
from tests.browser.test_console import AUTH, TOKEN, Service, serious

pytestmark = [pytest.mark.browser, pytest.mark.slow,
              pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian's chromium is not installed")]


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    svc = Service(tmp_path_factory.mktemp("job"))
    svc.env.update(MANWAY_SITE="testbed_two", MANWAY_LOCKSTEP="true", MANWAY_REALTIME_FACTOR="0")
    # the nominal layout, as tests/server/api/test_job.py: on randomised scenes (seeds 3, 4, 5) segment 2
    # stops in INSERT or ATTACH (manway evaluate --job finds it; the job's own business, not the page's)
    svc.env.pop("MANWAY_SEED")
    svc.start()
    yield svc
    svc.stop()


def test_a_two_segment_install_job_is_run_held_stopped_and_resumed_from_the_page(service, browser, tmp_path):
    def get(path: str) -> dict:
        r = httpx.get(service.url + path, headers=AUTH, timeout=30)
        assert r.status_code == 200, (path, r.text)
        return r.json()

    page = browser.new_page(viewport={"width": 1600, "height": 1000})
    page.goto(f"{service.url}/#token={TOKEN}&station=desk%201")
    wait_text(page, "#command-text", {"in command: desk 1 (this station)"}, 60)
    assert page.inner_text("#job-state") == "No job yet." and page.is_disabled("#job-resume")
    checked = []

    def check(pg, label: str) -> None:
        checked.append(label)
        assert serious(pg) == [], label
        box = pg.locator("#job-steps").bounding_box()  # the list stays inside the page's width
        assert box["width"] > 200 and box["x"] + box["width"] <= pg.viewport_size["width"], (label, box)

    seen = job_tour(page, get, tmp_path, check)

    # the start control: the site's man-ways (testbed_two has one), the kind on the button
    assert "hot (the job's)" in seen["manways"] and seen["start_label"] == "Start install job"
    assert seen["steps"] == [("PERCEIVE", None, "hot"), ("PLAN_BASE", None, "hot"), ("NAVIGATE", None, "hot"),
                             *[(a, k, "hot") for k in (0, 1) for a in ("PICK", "INSERT", "ATTACH", "RETRACT")]]
    # the hold: the job waits at segment 1's INSERT, every step before it done; no run before this one
    assert "waiting on a hold at step 5 (carry segment 1 of 2 through man-way hot)" in seen["hold_state"]
    assert "holding here for the operator's decision" in seen["hold_step"] and "segment 1" in seen["hold_step"]
    assert seen["holds"] == "holds: before each INSERT" and seen["done_before_hold"] == 4
    assert seen["history_before"] == "no history"
    assert seen["in_place_at_second_hold"] == [0]
    # the stop: in segment 2, marked on its step with the e-stop's reason; no resume while e-stopped
    j = seen["stopped_job"]
    stop = j["progress"]["procedure"]["steps"][j["stopped_at"]]
    assert stop["segment"] == 1 and stop["action"] in ("INSERT", "ATTACH", "RETRACT"), stop
    assert seen["stop_data_step"] == j["stopped_at"]
    assert re.search(r"stopped here: .*e-stop", seen["stop_step"], re.I), seen["stop_step"]
    assert f"stopped at step {j['stopped_at'] + 1}" in seen["stop_state"] and "release the stop" in seen["stop_state"]
    assert seen["resume_disabled_in_estop"] and seen["resume_offer"] == "recover"
    # the end: every step done, on the page as in the job, segment 2's stopped step tried twice
    final = seen["final_job"]
    assert final["state"] == "done", (final["reason"], seen["final_task"])
    assert [r["state"] for r in final["progress"]["steps"]] == ["done"] * 11
    assert seen["final_states"] == ["done"] * 11
    assert seen["final_count"] == "11 of 11 steps done" and "done: every step finished" in seen["final_state_text"]
    tried = j["progress"]["steps"][j["stopped_at"]]["attempts"]  # 0: stopped between two steps
    assert final["progress"]["steps"][j["stopped_at"]]["attempts"] >= tried + 1  # + a re-plan on a loaded host
    print("re-planned from the page (INSERT found no verified passage in its budget):", seen["replanned"])
    assert [s["segment"] for s in final["segments_in_place"]] == [0]  # the last one stays locked on its seat
    assert re.fullmatch(r"history: median \d+(\.\d)? s of [1-3]", seen["history_after"]), seen["history_after"]
    # the screenshots, checked at both sizes on the hold, the stop and the end
    assert len(checked) == 6
    for name in ("job-hold", "job-stopped", "job-done"):
        for size in ("1600x1000", "1024x768"):
            assert (tmp_path / f"{name}-{size}.png").stat().st_size > 20_000
    page.close()
