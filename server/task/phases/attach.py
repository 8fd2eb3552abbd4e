"""ATTACH: lock the dam to the nozzle seat if it is within tolerance, then release it."""

from __future__ import annotations

from manway.server.task.context import PhaseContext
from manway.server.task.models import AttachResult
from manway.twin.errors import VerificationError


def attach(ctx: PhaseContext) -> AttachResult:
    """Lock the dam to the nozzle seat if it is within tolerance, then release the vacuum."""
    ctx.check_cancel()
    with ctx.sim.access() as twin:
        if twin.dam_state() != "held":
            raise VerificationError(f"attach needs the dam held by the gripper; it is {twin.dam_state()}")
        res = twin.try_attach()
        if res.locked:
            twin.gripper_off()
    if not res.locked:
        raise VerificationError(f"attach check failed: {res.position_error_m * 1000:.1f} mm / "
                                f"{res.angle_error_deg:.2f} deg from the attach pose (tolerance 10 mm / 3 deg)")
    out = AttachResult(locked=res.locked, position_error_m=res.position_error_m, angle_error_deg=res.angle_error_deg)
    ctx.emit("attached", **out.model_dump(exclude={"phase", "wall_s"}))
    return out
