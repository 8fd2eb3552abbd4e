"""The confidence gate: whether a pose may be acted on, from checks that no fit residual can
make on its own.

A registration's fitness and RMSE look the same for a correct pose and for one that slid
along the wall, one that fits a 5 % larger mock-up by one edge, or one registered to depth
that is 2 cm long everywhere. The gate therefore asks, besides the fit's own confidence
(scaled with the stereo noise this sensor shows now, not a fixed 30 mm):

- *depth verified*: the floor seen from the camera's kinematic pose agrees with the depth
  (:mod:`perception.floorcheck`), or the camera was checked against the robot's own deck
  this session (:mod:`perception.camcheck`) when no floor is in view;
- *enough of the model seen*: the wall points that agree with the depth, against the whole
  front wall's;
- *the model agrees where it is seen*: of the visible model points not hidden behind
  something in front of them (occluders count neither way), the share that agree;
- *the position along the wall pinned*: the man-way's rim mostly in view (all but a
  little of it for an as-built fit, whose radius and height are free), the along-wall
  plateau narrow (:mod:`perception.wallfit`).

Every threshold is a named constant here; the reasons come back in words.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from pydantic import Field

from manway.twin.camera import stereo_sigma_m
from manway.twin.records import Record

MIN_FITNESS = 0.6  # share of the cropped scene points the model explains (the old gate's 0.7,
# lowered: occluders and distractors in the crop are not the model's to explain)
RMSE_SIGMAS = 2.5  # the ICP inlier RMSE may be this many expected stereo sigmas ...
MIN_RMSE_M = 0.03  # ... and at least this (the old gate's fixed 30 mm)
MIN_AGREEMENT = 0.95  # of the unoccluded visible model points
MIN_SEEN_SHARE = 0.15  # agreeing wall points over the whole front wall's
MIN_RIM_DESIGN = 0.5  # the man-way's rim in view, for the design's fit
MAX_NOISE_FACTOR = 12.0  # stereo noise this far above the model's: the sensor is not sound
MAX_TOLERANCE_M = 0.05  # the depth agreement's tolerance (3 sigma) at the wall: a coarser one
# cannot tell the man-way's rim from its inner face or the wall from what stands before it
FULL_FRONT_POINTS = 7800  # the front wall's model points (2 cm grid), the design's


@dataclass(frozen=True)
class GateInput:
    """What the gate looks at (see the module doc). Distances in metres."""

    floor_verified: bool
    floor_consistent: bool
    camera_checked: bool
    noise_factor: float
    fitness: float
    rmse_m: float
    wall_distance_m: float
    fx_px: float
    agreement: float
    agree_points: int
    rim_seen: float
    model: str  # "design" or "as_built"
    determined: bool
    wall_reason: str = "ok"


class GateResult(Record):
    """The confidence gate's verdict on an estimate, and what it was judged on (one record:
    the API's and the run log's, :mod:`twin.records`)."""

    accepted: bool
    reasons: tuple[str, ...] = Field(description="why it was refused (empty when accepted)")
    tolerance_m: float = Field(description="depth agreement tolerance, scaled with the measured noise [m]")
    seen_share: float = Field(description="share of the model's front face seen in the depth [0, 1]")
    agreement: float = Field(description="share of the seen model points the depth agrees with [0, 1]")
    rim_seen: float = Field(description="share of the man-way's rim in view and not occluded [0, 1]")
    noise_factor: float = Field(description="measured stereo noise over the noise model's [1]")
    rmse_cap_m: float = Field(description="the ICP RMSE allowed at this noise [m]")
    model: Literal["design", "as_built"] = Field(description="the wall model the pose was judged with")

    @property
    def reason(self) -> str:
        return "ok" if self.accepted else "; ".join(self.reasons)


def max_rmse_m(noise_factor: float, wall_distance_m: float, fx_px: float) -> float:
    """The ICP inlier RMSE the gate allows: :data:`RMSE_SIGMAS` expected stereo sigmas at the
    wall's distance for the measured noise, at least :data:`MIN_RMSE_M`."""
    return max(MIN_RMSE_M, RMSE_SIGMAS * noise_factor * float(stereo_sigma_m(wall_distance_m, fx_px)))


def judge(g: GateInput) -> GateResult:
    """Accept or refuse, with every failed check's reason."""
    why = []
    if g.floor_verified and not g.floor_consistent:
        why.append("depth disagrees with the floor")
    elif not g.floor_verified and not g.camera_checked:
        why.append("depth unverified: no floor in view and no camera check")
    if not (g.noise_factor <= MAX_NOISE_FACTOR):
        why.append(f"stereo noise x{g.noise_factor:.1f} of the model's")
    tol = 3.0 * g.noise_factor * float(stereo_sigma_m(g.wall_distance_m, g.fx_px))
    if tol > MAX_TOLERANCE_M:
        why.append(f"too noisy at {g.wall_distance_m:.1f} m (3 sigma = {tol * 100:.0f} cm): nearer or fused frames")
    rmse_cap = max_rmse_m(g.noise_factor, g.wall_distance_m, g.fx_px)
    if not (g.fitness >= MIN_FITNESS and g.rmse_m <= rmse_cap):
        why.append(f"fit fitness {g.fitness:.2f} / rmse {g.rmse_m * 1000:.0f} mm (needs >= {MIN_FITNESS}, "
                   f"<= {rmse_cap * 1000:.0f} mm)")
    seen = g.agree_points / FULL_FRONT_POINTS
    if seen < MIN_SEEN_SHARE:
        why.append(f"too little of the wall seen ({seen:.0%})")
    if g.agreement < MIN_AGREEMENT:
        why.append(f"the model disagrees with the depth where seen ({g.agreement:.1%} agree)")
    if g.model == "design" and g.rim_seen < MIN_RIM_DESIGN:
        why.append(f"too little of the man-way in view ({g.rim_seen:.0%} of its rim)")
    if not g.determined:
        why.append(g.wall_reason)
    return GateResult(accepted=not why, reasons=tuple(why), tolerance_m=round(tol, 4), seen_share=round(seen, 3),
                      agreement=round(g.agreement, 4), rim_seen=round(g.rim_seen, 3),
                      noise_factor=round(g.noise_factor, 2), rmse_cap_m=round(rmse_cap, 4), model=g.model)
