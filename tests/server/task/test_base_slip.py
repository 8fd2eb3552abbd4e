"""Over REST, on the real console: the base turns 0.45 deg after PICK (as a wheel slips while
the arm swings); INSERT and ATTACH then seat the segment within the seating tolerance, or
the console refuses in words before moving. (Before: INSERT planned as if the base stood
at the policy's pose, ended 9.7 mm off, and the 10 mm lock took it.)"""

import numpy as np
import pytest

from manway.server.task.localise import FIXES
from manway.twin import constants as c
from tests.server.conftest import cmd, wait_still
from tests.server.conftest import run_phase as phase

SLIP_DEG = 0.45


@pytest.mark.slow
def test_a_base_turn_after_pick_is_planned_for_and_the_segment_seated(client):
    for k, name in enumerate(("PERCEIVE", "PLAN_BASE", "NAVIGATE", "PICK")):
        t = phase(client, name, f"slip-{k}")
        assert t["state"] not in ("FAULT", "ESTOP"), t["fault_reason"]
    nav = t["results"]["NAVIGATE"]["localised"]
    assert nav["fixes"] == FIXES and nav["sigma_xy_m"] < 0.002  # localised after NAVIGATE, not the truth
    yaw0 = client.get("/api/state").json()["base_pose_w"]["yaw_deg"]
    omega = 0.02  # [rad/s]
    r = client.post("/api/base/move", json={"v": 0.0, "omega": omega, "duration_s": np.radians(SLIP_DEG) / omega},
                    headers=cmd("slip-turn"))
    assert r.status_code == 200, r.text
    turned = wait_still(client)["base_pose_w"]["yaw_deg"] - yaw0
    assert turned == pytest.approx(SLIP_DEG, abs=0.1)
    t = phase(client, "INSERT", "slip-insert")
    # 0.45 deg is inside the policy's envelope (1.5 deg): planned for, not refused
    assert t["state"] not in ("FAULT", "ESTOP"), t["fault_reason"]
    ins = t["results"]["INSERT"]
    loc = ins["localised"]
    # planned for the base where it was localised: the turn seen, within the localiser's noise
    assert abs(loc["offset_yaw_deg"] - turned) < 5 * loc["sigma_yaw_deg"] + 0.05
    assert ins["planned_base_c"]["yaw_deg"] == pytest.approx(loc["pose_c"]["yaw_deg"])
    assert ins["planned_tcp_error_m"] <= 0.0015
    t = phase(client, "ATTACH", "slip-attach")
    assert t["state"] not in ("FAULT", "ESTOP"), t["fault_reason"]
    att = t["results"]["ATTACH"]
    assert att["locked"] and att["estimated_error_m"] <= c.ATTACH_TOL_M
    # seated by the twin's truth (the seat's own lock reports it; the console's estimate is the look's)
    assert att["position_error_m"] <= c.ATTACH_TOL_M and att["angle_error_deg"] <= c.ATTACH_TOL_DEG
    assert att["seat_look"]["points"] >= 2000  # measured against the seat as seen, not the pose chain
    assert client.get("/api/state").json()["dam_state"] == "attached"
    print(f"slip {turned:.3f} deg: localised {loc['offset_yaw_deg']:.3f} deg, {ins['method_used']}, planned "
          f"{ins['planned_tcp_error_m'] * 1000:.2f} mm; after INSERT {ins['attach_error_m'] * 1000:.2f} mm / "
          f"{ins['attach_error_deg']:.2f} deg; seated {att['position_error_m'] * 1000:.2f} mm / "
          f"{att['angle_error_deg']:.2f} deg (estimated {att['estimated_error_m'] * 1000:.2f} mm), "
          f"correction {att['correction'] is not None}; est angle {att['estimated_error_deg']:.2f}, planned angle "
          f"{ins['planned_tcp_angle_deg']:.2f}; perceive {t['results']['PERCEIVE']['error_vs_twin_m']} "
          f"{t['results']['PERCEIVE']['yaw_error_vs_twin_deg']}")
