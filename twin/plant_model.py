"""The plant model: the compartment as this run knows it, which every motion is planned and
verified against (one record: the library's, the API's and the run log's).

The design is the prior (the testbed's, or a site file's: :mod:`twin.site`); PERCEIVE
measures the compartment's pose and, where its view pins them, the man-way's diameter and
height (:class:`perception.wallfit.AsBuilt`). Each value carries its 1-sigma uncertainty
and its source (``"design"``: the drawing, or ``"measured in run N"``). The twin's truth
never enters it.

**How the uncertainty is folded in.** The collision model (:meth:`PlantModel.boxes`, applied
to a checker by :meth:`twin.collision.CollisionChecker.apply_plant`) is the measured
geometry made worse by ``k_sigma`` (2) standard deviations where it matters to the robot,
so that a path clear of it by the verification margin is clear of the plant as built with
that confidence, on top of the margin:

- the man-way's opening radius is shrunk by ``k sqrt(s_r^2 + s_y^2 + s_z^2)``: the true rim
  along any direction u across the opening lies at ``r - (c_true - c) . u`` from the
  modelled centre c, whose variance is ``s_r^2`` (the radius, ``s_d / 2``) plus the
  centre's along u (at most ``s_y^2 + s_z^2``: the along-wall position is the pose's, the
  height the fit's);
- the front wall grows by ``k s_x`` towards the robot (the wall plane, the pose's offset
  along C's x) and by ``k sqrt(s_x^2 + s_t^2)`` into the compartment (the thickness, which
  PERCEIVE does not measure: the camera sees the front face, and the tunnel's inner face
  only obliquely, so the design's thickness is the prior with its build tolerance).

The pose's own uncertainty (the two estimates PERCEIVE confirms agree within
:data:`perception.active.AGREE_M` / ``AGREE_DEG``) is recorded; its part across the
opening is the man-way centre's (above), its yaw tilts the 0.1 m tunnel by under 0.5 mm,
and the rest (the seat, the side walls) is the verification margin's. The man-way guard
judges its depth points against the same conservative opening
(:class:`server.task.watchdogs.ManwayGuard`).
"""

from __future__ import annotations

import hashlib
import json
from typing import Annotated

import numpy as np
from pydantic import Field, computed_field, field_validator

from manway.twin import constants as c
from manway.twin.errors import InvalidInputError, check_finite
from manway.twin.records import Record, n_array, rounded

K_SIGMA = 2.0  # standard deviations folded into the collision model (module doc)
DESIGN = "design"
# 1-sigma uncertainties [m]. A measured diameter: the fit's own (perception.wallfit.diameter_sigma,
# from the range, the rim in view and the fit's plateau, pooled over frames); this one only for a
# record without it; the design's (the fit
# did not find the as-built clearly better, or nothing was fitted): a man-way built to its
# drawing within +-10 mm at 2 sigma. The height: the fit's own (perception.wallfit.centre_z_sigma,
# pooled); this one (the fit's 3 mm half steps) only for a record without it. The wall plane:
# the camera check's residual depth bias. The thickness: a prior, never measured (module doc),
# built within +-20 mm at 2 sigma.
SIGMA_DIAMETER_MEASURED_M, SIGMA_DIAMETER_DESIGN_M = 0.004, 0.005
SIGMA_Z_M = 0.003
SIGMA_Y_MIN_M, SIGMA_Y_DESIGN_M = 0.001, 0.004
SIGMA_WALL_X_M = 0.001
SIGMA_THICKNESS_DESIGN_M = 0.010
SIGMA_POSE_M, SIGMA_POSE_DEG = 0.004, 0.25  # half of PERCEIVE's agreement tolerance (8 mm / 0.5 deg)


def _fit_sigma(fit: dict, key: str, prior: float, what: str) -> float:
    """The as-built fit's 1-sigma ``fit[key]`` [m] (``prior`` where the record has none),
    refused unless finite and in (0, 0.05] m."""
    v = fit.get(key)
    v = prior if v is None else float(v)
    if not (np.isfinite(v) and 0.0 < v <= 0.05):
        raise InvalidInputError(f"an as-built {what}'s sigma must be finite, in (0, 0.05] m, got {v}")
    return v


class Estimate(Record):
    """One value of the plant model: its best estimate, 1-sigma uncertainty and source."""

    value: Annotated[float, rounded(5)] = Field(description="the best estimate [m]")
    sigma: Annotated[float, rounded(5)] = Field(ge=0.0, description="its 1-sigma uncertainty [m]")
    source: str = Field(description="'design' (the drawing, the prior) or 'measured in run N'")


def _floor_mm(x: float) -> float:
    """``x`` [m] rounded down to the millimetre (the collision model's values are: one
    geometry per millimetre, so that a search cached per geometry is not redone for every
    run's sub-millimetre differences, each rounding on the safe side)."""
    return float(np.floor(x * 1000.0 + 1e-9) / 1000.0)


def _source(run_id: int | None) -> str:
    return "measured" if run_id is None else f"measured in run {run_id}"


class SeatedSegment(Record):
    """A dam segment in place on a seat, as this run knows it: a known obstacle of every later
    passage and verification (the collision model's segment slot ``slot``)."""

    slot: int = Field(ge=0, description="the seat's index in the compartment's seat order (its segment slot, "
                                        "twin.assets_gen.segment_slot)")
    seat: str = Field(description="which seat, e.g. 'hot seat 0'")
    center_c: Annotated[tuple[float, float, float], n_array(3)] = Field(
        description="the segment's centre in C [m]")
    quat_c: Annotated[tuple[float, float, float, float], n_array(4)] = Field(
        description="its orientation in C (wxyz)")
    source: str = Field(description="'design' (on its seat as drawn) or 'measured in run N' (ATTACH's look)")

    def box(self) -> tuple:
        """Its collision box: ``(slot name, centre (3,), half sizes (3,), quat wxyz (4,), "seated")`` in C [m]."""
        from manway.twin.assets_gen import segment_slot

        q = np.asarray(self.quat_c, float)
        n = float(np.linalg.norm(q))
        if not (np.all(np.isfinite(q)) and n > 1e-9):
            raise InvalidInputError(f"seated segment {self.seat!r}: quat_c must be a non-zero wxyz, got {list(q)}")
        return (segment_slot(self.slot), np.asarray(self.center_c, float), np.array(c.DAM_SIZE_M) / 2, q / n, "seated")


class PlantModel(Record):
    """The compartment as this run knows it (module doc): its pose in W and the front
    wall's geometry in C, each value with its uncertainty and source."""

    compartment_w: Annotated[tuple[float, float, float], n_array(3)] | None = Field(
        description="the compartment frame C on the floor in W (x [m], y [m], yaw [rad]); null: where the twin "
                    "has it (no perception yet; manual commands)")
    pose_sigma_m: Annotated[float, rounded(4)] = Field(description="the pose's 1-sigma position uncertainty [m]")
    pose_sigma_deg: Annotated[float, rounded(3)] = Field(description="the pose's 1-sigma heading uncertainty [deg]")
    pose_source: str = Field(description="'design' (not perceived) or 'measured in run N'")
    manway_diameter_m: Estimate = Field(description="the man-way's diameter [m]")
    manway_y_m: Estimate = Field(description="the man-way centre along the wall in C [m] (0: C's definition; "
                                             "its uncertainty is the pose's along the wall)")
    manway_z_m: Estimate = Field(description="the man-way centre's height in C [m]")
    wall_x_m: Estimate = Field(description="the front wall's outer face along C's x [m] (0: C's definition; its "
                                           "uncertainty is the wall plane's)")
    wall_thickness_m: Estimate = Field(description="the front wall's thickness [m]")
    k_sigma: float = Field(K_SIGMA, description="standard deviations folded into the collision model")
    site: str = Field("testbed", description="the site (twin.site) whose design is the prior")
    manway_id: str = Field("hot", description="the site's man-way the model is of (the job's)")
    design_manway_diameter_m: float = Field(c.MANWAY_DIAMETER_M, description="the site's drawn diameter [m]")
    design_manway_z_m: float = Field(float(c.MANWAY_CENTER_C[2]), description="the site's drawn centre height [m]")
    design_wall_thickness_m: float = Field(c.WALL_THICKNESS_M, description="the site's drawn wall thickness at the "
                                                                         "man-way [m]")
    wall_span_y_m: Annotated[tuple[float, float], n_array(2)] = Field(
        (-c.FRONT_WALL_HALF_WIDTH_M, c.FRONT_WALL_HALF_WIDTH_M),
        description="how far the front wall beside the man-way reaches along C's y [m]: to the wall's ends or the "
                    "next man-way's surround (twin.assets_gen.job_wall_span)")
    run_id: int | None = Field(None, description="the run whose PERCEIVE measured it; null: the design prior")
    seated: tuple[SeatedSegment, ...] = Field((), description="the dam segments in place, each a known obstacle "
                                                               "(a slot at most once)")

    @field_validator("seated")
    @classmethod
    def _one_segment_a_slot(cls, v: tuple) -> tuple:
        slots = [s.slot for s in v]
        if len(set(slots)) != len(slots):
            raise ValueError(f"seated: a slot holds one segment, got slots {slots}")
        return v

    # --- the collision model ----------------------------------------------------------
    @computed_field(description="the collision model's man-way diameter [m]: the estimate shrunk by k sigma of "
                                "its radius and centre (module doc)", return_type=Annotated[float, rounded(5)])
    @property
    def opening_diameter_m(self) -> float:
        s = np.sqrt((self.manway_diameter_m.sigma / 2) ** 2 + self.manway_y_m.sigma ** 2 + self.manway_z_m.sigma ** 2)
        return _floor_mm(self.manway_diameter_m.value - 2 * self.k_sigma * s)

    @computed_field(description="the collision model's front wall: outer and inner face along C's x [m], grown "
                                "by k sigma", return_type=Annotated[tuple[float, float], n_array(2)])
    @property
    def wall_faces_x_m(self) -> tuple[float, float]:
        x, t = self.wall_x_m, self.wall_thickness_m
        return (_floor_mm(x.value - self.k_sigma * x.sigma),
                -_floor_mm(-(x.value + t.value + self.k_sigma * float(np.hypot(x.sigma, t.sigma)))))

    @computed_field(description="a hash of the collision model's geometry (two models with the same id collide "
                                "alike, whatever their pose)", return_type=str)
    @property
    def geometry_id(self) -> str:
        boxes = [(n, np.round(ctr, 6).tolist(), np.round(h, 6).tolist(), np.round(q, 6).tolist())
                 for n, ctr, h, q, _ in self.boxes() + [s.box() for s in self.seated]]
        return hashlib.sha256(json.dumps(boxes).encode()).hexdigest()[:12]

    @computed_field(description="a hash of the model's values: what a verification names", return_type=str)
    @property
    def id(self) -> str:
        body = self.model_dump(mode="json", exclude={"id", "opening_diameter_m", "wall_faces_x_m", "source",
                                                              "geometry_id"})
        return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:12]

    @computed_field(description="'design' when nothing was measured, else what was measured in which run",
                    return_type=str)
    @property
    def source(self) -> str:
        names = {"manway_diameter_m": "man-way diameter", "manway_z_m": "man-way height",
                 "manway_y_m": "man-way along the wall", "wall_x_m": "wall plane"}
        measured = (["pose"] if self.pose_source != DESIGN else []) + \
            [v for k, v in names.items() if getattr(self, k).source != DESIGN]
        if not measured:
            return DESIGN
        return f"{self.pose_source}: {', '.join(measured)}; the rest design"

    def boxes(self) -> list[tuple]:
        """The collision model's front wall and rim boxes in C (see
        :func:`twin.assets_gen.front_wall_boxes`): the conservative opening and wall."""
        from manway.twin.assets_gen import front_wall_boxes

        x0, x1 = self.wall_faces_x_m
        out = []
        for name, centre, half, quat, cls in front_wall_boxes(self.opening_diameter_m, self.manway_z_m.value,
                                                              x1 - x0, wall_y_m=self.wall_span_y_m):
            out.append((name, (centre[0] + x0, centre[1] + self.manway_y_m.value, centre[2]), half, quat, cls))
        return out

    def collision_boxes(self, slots: list[tuple]) -> list[tuple]:
        """Every box the collision model sets (:meth:`twin.collision.CollisionChecker.apply_plant`):
        the front wall's (:meth:`boxes`), then each of the compartment's segment ``slots`` (its
        parked boxes, ``(name, ...)`` in C) on its seat where a segment is in place, parked
        where none is; a seated slot the compartment has not is refused by name."""
        names = [s[0] for s in slots]
        placed = {b[0]: b for b in (s.box() for s in self.seated)}
        missing = sorted(set(placed) - set(names))
        if missing:
            raise InvalidInputError(f"seated segment slot(s) {missing} not in the compartment; its slots: {names}")
        return self.boxes() + [placed.get(s[0], s) for s in slots]

    def with_seated(self, segment: SeatedSegment | None, slot: int | None = None) -> PlantModel:
        """This model with ``segment`` in place (replacing any in its slot), or with the slot
        ``slot`` emptied (``segment`` None: a segment taken out)."""
        k = segment.slot if segment is not None else slot
        if k is None:
            raise InvalidInputError("with_seated needs a segment or the slot to empty")
        rest = tuple(s for s in self.seated if s.slot != k)
        return self.model_copy(update={"seated": tuple(sorted(rest + ((segment,) if segment else ()),
                                                             key=lambda s: s.slot))})

    def with_segments(self, seated) -> PlantModel:
        """This model with each of the segments in place ``seated`` (SeatedSegment) in its
        slot (itself when there are none)."""
        out = self
        for seg in seated:
            out = out.with_seated(seg)
        return out

    def differs_from_design(self) -> dict:
        """Where the estimate differs from the design [m]: diameter, height, thickness."""
        return {"manway_diameter_m": self.manway_diameter_m.value - self.design_manway_diameter_m,
                "manway_z_m": self.manway_z_m.value - self.design_manway_z_m,
                "wall_thickness_m": self.wall_thickness_m.value - self.design_wall_thickness_m}

    def describe(self) -> str:
        """The man-way as this model has it against the design, in words, e.g. ``as-built
        Ø0.398 m (design 0.45, -52 mm), verified on Ø0.382``; the wall where it differs."""
        d, design = self.manway_diameter_m, self.design_manway_diameter_m
        if d.source == DESIGN:
            text = f"design Ø{design:.2f} m (not measured)"
        else:
            text = f"as-built Ø{d.value:.3f} m (design {design:.2f}, {(d.value - design) * 1000:+.0f} mm)"
        text += f", verified on Ø{self.opening_diameter_m:.3f}"
        t = self.wall_thickness_m
        if abs(t.value - self.design_wall_thickness_m) > 5e-4:
            text += f"; wall {t.value * 1000:.0f} mm (design {self.design_wall_thickness_m * 1000:.0f})"
        return text

    def ref(self) -> dict:
        """What a verification records of the model it used: its id and source."""
        return {"plant_model_id": self.id, "plant_model_source": self.source}

    # --- construction -----------------------------------------------------------------
    @classmethod
    def design_prior(cls, compartment_w=None, site=None) -> PlantModel:
        """The design at ``compartment_w`` (x [m], y [m], yaw [rad] in W; None: where the twin
        has it), every value the drawing's with its build tolerance: the testbed's
        (:mod:`twin.constants`), or the job's man-way of ``site`` (:class:`twin.site.Site`, its
        dimensions and 1-sigma priors)."""
        pose = None if compartment_w is None else tuple(float(v) for v in check_finite("compartment_w",
                                                                                        compartment_w, (3,)))
        if site is None:
            return cls(compartment_w=pose, pose_sigma_m=SIGMA_POSE_M, pose_sigma_deg=SIGMA_POSE_DEG,
                       pose_source=DESIGN,
                       manway_diameter_m=Estimate(value=c.MANWAY_DIAMETER_M, sigma=SIGMA_DIAMETER_DESIGN_M,
                                                  source=DESIGN),
                       manway_y_m=Estimate(value=0.0, sigma=SIGMA_Y_DESIGN_M, source=DESIGN),
                       manway_z_m=Estimate(value=float(c.MANWAY_CENTER_C[2]), sigma=SIGMA_Z_M, source=DESIGN),
                       wall_x_m=Estimate(value=0.0, sigma=SIGMA_WALL_X_M, source=DESIGN),
                       wall_thickness_m=Estimate(value=c.WALL_THICKNESS_M, sigma=SIGMA_THICKNESS_DESIGN_M,
                                                 source=DESIGN))
        from manway.twin.assets_gen import job_wall_span, site_layout

        m, u = site.manway(), site.uncertainty
        return cls(compartment_w=pose, pose_sigma_m=SIGMA_POSE_M, pose_sigma_deg=SIGMA_POSE_DEG, pose_source=DESIGN,
                   manway_diameter_m=Estimate(value=m.diameter_m, sigma=u.manway_diameter_m, source=DESIGN),
                   manway_y_m=Estimate(value=0.0, sigma=u.manway_center_y_m, source=DESIGN),
                   manway_z_m=Estimate(value=float(m.center_m[1]), sigma=u.manway_center_z_m, source=DESIGN),
                   wall_x_m=Estimate(value=0.0, sigma=u.wall_plane_m, source=DESIGN),
                   wall_thickness_m=Estimate(value=m.wall_thickness_m, sigma=u.wall_thickness_m, source=DESIGN),
                   site=site.name, manway_id=m.id, design_manway_diameter_m=m.diameter_m,
                   design_manway_z_m=float(m.center_m[1]), design_wall_thickness_m=m.wall_thickness_m,
                   wall_span_y_m=job_wall_span(site_layout(site)))

    @classmethod
    def from_perception(cls, compartment_w, as_built=None, run_id: int | None = None, site=None) -> PlantModel:
        """The model after PERCEIVE: the perceived pose ``compartment_w`` (x [m], y [m], yaw
        [rad] in W) and the front wall ``as_built`` (:class:`perception.wallfit.AsBuilt` or
        its dump; None: the method fits none, the design's wall at the perceived pose). The
        man-way's diameter and height are measured where the as-built model was taken and
        the view determined them (``seen``), else the design's; the along-wall position and
        the wall plane are the pose's; the prior is ``site``'s (None: the testbed's)."""
        prior = cls.design_prior(compartment_w, site)
        src = _source(run_id)
        upd: dict = {"pose_source": src, "run_id": run_id,
                     "wall_x_m": Estimate(value=0.0, sigma=SIGMA_WALL_X_M, source=src)}
        if as_built is not None:
            ab = as_built if isinstance(as_built, dict) else as_built.model_dump()
            seen = ab.get("seen", {})
            upd["manway_y_m"] = Estimate(value=0.0, sigma=max(float(ab["y_spread_m"]), SIGMA_Y_MIN_M), source=src)
            if ab.get("model") == "as_built":
                d, z = float(ab["manway_diameter_m"]), float(ab["manway_z_m"])
                if not (0.30 <= d <= 0.60 and 0.8 <= z <= 1.5):
                    raise InvalidInputError(f"an as-built man-way {d:.3f} m across, {z:.3f} m high is outside what a "
                                            "compartment may be (0.30-0.60 m, 0.8-1.5 m)")
                # each the fit's own sigma (what its frames measured: perception.wallfit.diameter_sigma
                # and centre_z_sigma, pooled by perception.active.pool_diameter); a record without
                # one: the fixed prior
                if seen.get("r", True):
                    sd = _fit_sigma(ab, "manway_diameter_sigma_m", SIGMA_DIAMETER_MEASURED_M, "diameter")
                    upd["manway_diameter_m"] = Estimate(value=d, sigma=sd, source=src)
                if seen.get("zc", True):
                    sz = _fit_sigma(ab, "manway_z_sigma_m", SIGMA_Z_M, "centre height")
                    upd["manway_z_m"] = Estimate(value=z, sigma=sz, source=src)
        return cls.model_validate({**prior.model_dump(), **upd})
