"""Call perception, the IRM and navigation as services, without the task, and print their typed results."""

from __future__ import annotations

import argparse
import os
import sys
import time
import uuid

import httpx

from manway.planning.irm import world_base_pose
from manway.server.api.schemas import DriveResult, IrmOut, JointMoveResult, PerceptionEstimate, PlanarPose, RobotState


def wait_still(api: httpx.Client, timeout_s: float = 60.0) -> RobotState:
    t0 = time.time()
    while time.time() - t0 < timeout_s:
        s = RobotState.model_validate(api.get("/api/state").raise_for_status().json())
        if not s.arm_moving and abs(s.base_twist.v_m_s) < 1e-6 and abs(s.base_twist.omega_rad_s) < 1e-6:
            return s
        time.sleep(0.05)
    raise TimeoutError("the robot did not come to rest")


def pose(p: PlanarPose) -> str:
    return f"({p.x_m:.3f} m, {p.y_m:.3f} m, {p.yaw_deg:.2f} deg) in {p.frame.value}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--url", default="http://127.0.0.1:8000", help="the console's address")
    p.add_argument("--token", default=os.environ.get("MANWAY_TOKEN"), help="bearer token (or MANWAY_TOKEN)")
    args = p.parse_args(argv)
    if not args.token:
        p.error("a token is needed: --token or MANWAY_TOKEN (printed by `manway serve`)")
    with httpx.Client(base_url=args.url, headers={"Authorization": f"Bearer {args.token}"}, timeout=600) as api:
        key = f"example-02-{uuid.uuid4()}"
        # look at the compartment from the task's perceive pose (a verified arm move)
        look = api.get("/api/keyframes").raise_for_status().json()["perceive"]
        move = JointMoveResult.model_validate(api.post("/api/arm/move", json={"q": look},
                                                       headers={"Idempotency-Key": key + "-look"})
                                              .raise_for_status().json())
        print(f"arm: to the perceive keyframe in {move.duration_s:.2f} s, {move.verification.samples} samples "
              "verified collision free")
        wait_still(api)

        # eight frames of one burst, fused: from the perceive keyframe the wall is ~3 m away,
        # where one frame's stereo noise (3 sigma ~6 cm) is more than the gate accepts
        est = PerceptionEstimate.model_validate(
            api.post("/api/perception/estimate", json={"frames": 8}).raise_for_status().json())
        if not est.found:
            print(f"perception: nothing trustworthy found ({est.reason})")
            return 2
        print(f"perception ({est.method}): compartment at {pose(est.compartment_w)}, fitness {est.fitness:.3f}, "
              f"{est.timing_ms['total']:.0f} ms; {est.error_vs_twin_m * 1000:.1f} mm from the twin's truth")

        irm = IrmOut.model_validate(api.post("/api/irm/compute", json={}).raise_for_status().json())
        print(f"irm: b_opt {pose(irm.b_opt_c)}, d = {irm.feasibility:.2f} (robust {irm.robust_feasibility:.2f}), "
              f"{irm.scores.feasible_share:.1%} of {irm.stats.poses_evaluated} poses feasible, "
              f"{irm.stats.seconds:.1f} s{' (cached)' if irm.cached else ''}")

        # p* = T_WC b_opt by this estimate (Eq. 11), and drive there
        x, y, yaw = world_base_pose(est.compartment_w.array(), irm.b_opt_c.array())
        goal = PlanarPose.of("world", (x, y, yaw))
        drive = DriveResult.model_validate(api.post("/api/navigation/goto", json={"goal": goal.model_dump(mode="json")},
                                                    headers={"Idempotency-Key": key + "-goto"})
                                           .raise_for_status().json())
        print(f"navigation: to {pose(drive.goal_w)} along {drive.path_length_m:.2f} m in {drive.sim_s:.1f} s "
              f"(simulated); error {drive.translation_error_m * 1000:.1f} mm, {drive.yaw_error_deg:.2f} deg, "
              f"{drive.contacts} contacts")
        final = wait_still(api)
        print(f"base now at {pose(final.base_pose_w)}")
        return 0 if drive.contacts == 0 and drive.translation_error_m < 0.02 else 2


if __name__ == "__main__":
    sys.exit(main())
