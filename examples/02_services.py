"""Call perception, the IRM and navigation as services, without the task, and print their typed results."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

from manway.client import Client
from manway.client.models import Frame, PlanarPose, RobotState


def wait_still(api: Client, timeout_s: float = 60.0) -> RobotState:
    t0 = time.time()
    while time.time() - t0 < timeout_s:
        s = api.state()
        if not s.arm_moving and abs(s.base_twist.v_m_s) < 1e-6 and abs(s.base_twist.omega_rad_s) < 1e-6:
            return s
        time.sleep(0.05)
    raise TimeoutError("the robot did not come to rest")


def pose(p: PlanarPose) -> str:
    return f"({p.x_m:.3f} m, {p.y_m:.3f} m, {p.yaw_deg:.2f} deg) in {p.frame.value}"


def in_world(compartment_w: PlanarPose, b_c: PlanarPose) -> PlanarPose:
    """p* = T_WC b (the paper's Eq. 11): a base pose in C placed by the compartment's pose in W."""
    yaw = math.radians(compartment_w.yaw_deg)
    x = compartment_w.x_m + math.cos(yaw) * b_c.x_m - math.sin(yaw) * b_c.y_m
    y = compartment_w.y_m + math.sin(yaw) * b_c.x_m + math.cos(yaw) * b_c.y_m
    heading = (compartment_w.yaw_deg + b_c.yaw_deg + 180.0) % 360.0 - 180.0
    return PlanarPose(frame=Frame.WORLD, x_m=x, y_m=y, yaw_deg=heading)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--url", default="http://127.0.0.1:8000", help="the console's address")
    p.add_argument("--token", default=os.environ.get("MANWAY_TOKEN"), help="bearer token (or MANWAY_TOKEN)")
    args = p.parse_args(argv)
    if not args.token:
        p.error("a token is needed: --token or MANWAY_TOKEN (printed by `manway serve`)")
    with Client(args.url, token=args.token) as api:
        # look at the compartment from the task's perceive pose (a verified arm move)
        move = api.move_arm(api.keyframes()["perceive"])
        print(f"arm: to the perceive keyframe in {move.duration_s:.2f} s, {move.verification.samples} samples "
              "verified collision free")
        wait_still(api)

        # eight frames of one burst, fused: from the perceive keyframe the wall is ~3 m away,
        # where one frame's stereo noise (3 sigma ~6 cm) is more than the gate accepts
        est = api.perception_estimate(frames=8)
        if not est.found:
            print(f"perception: nothing trustworthy found ({est.reason})")
            return 2
        print(f"perception ({est.method}): compartment at {pose(est.compartment_w)}, fitness {est.fitness:.3f}, "
              f"{est.timing_ms['total']:.0f} ms; {est.error_vs_twin_m * 1000:.1f} mm from the twin's truth")

        irm = api.irm_compute()
        print(f"irm: b_opt {pose(irm.b_opt_c)}, d = {irm.feasibility:.2f} (robust {irm.robust_feasibility:.2f}), "
              f"{irm.scores.feasible_share:.1%} of {irm.stats.poses_evaluated} poses feasible, "
              f"{irm.stats.seconds:.1f} s{' (cached)' if irm.cached else ''}")

        # drive to b_opt placed by this estimate
        drive = api.navigate_to(in_world(est.compartment_w, irm.b_opt_c))
        print(f"navigation: to {pose(drive.goal_w)} along {drive.path_length_m:.2f} m in {drive.sim_s:.1f} s "
              f"(simulated); error {drive.translation_error_m * 1000:.1f} mm, {drive.yaw_error_deg:.2f} deg, "
              f"{drive.contacts} contacts")
        final = wait_still(api)
        print(f"base now at {pose(final.base_pose_w)}")
        return 0 if drive.contacts == 0 and drive.translation_error_m < 0.02 else 2


if __name__ == "__main__":
    sys.exit(main())
