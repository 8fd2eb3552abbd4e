"""A site file: one validated description of a steam generator's channel head and its job.

A plant (or a vendor serving several) describes its channel head in a TOML file
(:func:`load_site`; the shipped ones are in ``twin/sites/``, :func:`site_path` finds them
by name): the front wall, every man-way (``hot`` / ``cold``: its centre, diameter, wall
thickness and the chamber behind it), the nozzle behind each man-way and its seat(s), the
chambers and the divider between them, the dam segments, the staging stand(s), the floor
where the robot may stand and its keep-out zones, the 1-sigma uncertainty of each
dimension, and the job (which man-way and seat the task is for). The paper's testbed
(``testbed.toml``) is the default site and builds today's twin exactly
(:func:`twin.assets_gen.site_compartment_xml`).

**Frames and units.** Every position is in the site frame S: origin on the floor at the
front wall's outer face, +x into the channel head, +y along the wall, +z up; lengths in
metres, angles in degrees (the name says which). The twin's compartment frame C is S moved
along y to the job's man-way (C's origin is on the floor below the man-way the task
enters, :data:`twin.constants` module doc); :meth:`Site.to_c` does the shift.

**Errors.** :func:`load_site` checks each section on its own (types, ranges, units) and then
the rules between sections (:func:`rules`: a man-way too small for the segment, openings
that overlap, a divider across an opening, a seat no base pose on the floor reaches, ...)
on every section that passed, and raises one :class:`SiteError` listing every problem,
each with its field, its value and the rule it breaks.
"""

from __future__ import annotations

import hashlib
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, model_validator

from manway.twin.errors import InvalidInputError, NotFoundError

SITES_DIR = Path(__file__).resolve().parent / "sites"
DEFAULT_SITE = "testbed"

# The twin cuts each man-way from a square surround this wide (half side [m], the ring of
# 24 boxes fills the corners: twin.assets_gen.front_wall_boxes); two surrounds need a web
# of wall between them.
SURROUND_HALF_M = 0.30
MIN_WEB_M = 0.05
# A segment goes through the man-way face first (its length x width face across the
# opening): the opening's diameter less that face's diagonal is its clearance, and it must
# leave this much [m] (the collision margin, 10 mm, each side, plus the plant model's 2-sigma
# shrink of the opening and the gripper's cups): an engineering choice.
MIN_SEGMENT_CLEARANCE_M = 0.06
# The divider's face must stay this far [m] from an opening's edge (the segment and the
# forearm sweep the opening's full width behind the wall).
MIN_DIVIDER_GAP_M = 0.05
# The twin's segment: its dam body, the gripper's held-dam collision box and the grasp are
# built for this size (twin/assets/scene.xml, robot.xml; twin.constants.DAM_SIZE_M).
TWIN_SEGMENT_SIZE_M = (0.25, 0.18, 0.03)
# Where a base may stand: its centre this far [m] before the wall's outer face (the base is
# 0.80 m long: half of it, and 5 cm to spare) and clear of keep-out zones by its half width.
BASE_HALF_LENGTH_M, BASE_HALF_WIDTH_M, BASE_WALL_GAP_M = 0.40, 0.30, 0.05
REACH_GRID_STEP_M, REACH_GRID_YAW_STEP_DEG = 0.02, 2.0

Length = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
Coord = Annotated[float, Field(allow_inf_nan=False)]
Span = tuple[Coord, Coord]
Sigma = Annotated[float, Field(ge=0.0, le=0.05, allow_inf_nan=False)]
Ident = Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]{0,31}$")]


class _Part(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _span_ok(name: str, v: tuple[float, float]) -> tuple[float, float]:
    if not v[0] < v[1]:
        raise ValueError(f"{name} must be (low, high) with low < high, got {list(v)}")
    return v


class Wall(_Part):
    """The front wall (the tube sheet's face the man-ways are cut in), in S."""

    center_y_m: Coord = Field(0.0, description="the wall's centre along y in S [m]")
    half_width_m: Length = Field(description="half the wall's width along y [m]")
    height_m: Length = Field(description="the wall's height above the floor [m]")
    thickness_m: Length = Field(le=0.30, description="the thickness of the head's walls (side, back, roof) [m]; "
                                                     "each man-way's own is its wall_thickness_m")
    note: str = ""


class Chamber(_Part):
    """A chamber of the channel head (the hot leg's or the cold leg's), its interior in S."""

    id: Ident
    x_m: Span = Field(description="interior depth from the wall's outer face (x_min, x_max) [m]")
    y_m: Span = Field(description="interior along the wall (y_min, y_max) [m]")
    height_m: Length = Field(description="interior height [m]")
    note: str = ""

    @model_validator(mode="after")
    def _spans(self):
        _span_ok("x_m", self.x_m), _span_ok("y_m", self.y_m)
        return self


class Divider(_Part):
    """The divider plate between two chambers: a vertical plate at y = ``y_m`` in S from the
    front wall's inner face to the back wall, as high as the chambers."""

    y_m: Coord = Field(description="the plate's mid plane along y in S [m]")
    thickness_m: Length = Field(le=0.20, description="the plate's thickness [m]")
    note: str = ""


class Seat(_Part):
    """One seat of a nozzle: the face a segment is placed on (its body frame: z the face
    normal), in S."""

    face_center_m: tuple[Coord, Coord, Coord] = Field(description="the seat face's centre (x, y, z) in S [m]")
    tilt_deg: float = Field(ge=0.0, le=60.0, description="the face's normal tilted from +z towards the man-way "
                                                         "(-x), about y [deg]")
    yaw_deg: float = Field(0.0, ge=-45.0, le=45.0, description="the tilt's direction turned about z [deg] "
                                                               "(0: towards -x)")
    note: str = ""


class Nozzle(_Part):
    """The nozzle behind a man-way and the seat(s) its dam segments go on."""

    id: Ident
    mouth_diameter_m: Length = Field(0.14, le=1.2, description="the nozzle's mouth on the seat face [m]")
    seats: list[Seat] = Field(min_length=1, description="its seats; the first is where a single-segment job goes")
    note: str = ""


class Manway(_Part):
    """A man-way in the front wall and what is behind it."""

    id: Ident = Field(description="e.g. 'hot' or 'cold'")
    center_m: tuple[Coord, Coord] = Field(description="the opening's centre (y, z) on the wall in S [m]")
    diameter_m: Length = Field(le=1.0, description="the opening's diameter [m]")
    wall_thickness_m: Length = Field(le=0.30, description="the wall's thickness at the opening (the tunnel's "
                                                          "length) [m]")
    chamber: Ident = Field(description="the id of the chamber behind it")
    nozzle: Nozzle
    note: str = ""


class Segments(_Part):
    """The nozzle-dam segments the job places."""

    count: int = Field(ge=1, le=12, description="segments per nozzle")
    size_m: tuple[Length, Length, Length] = Field(description="length x width x thickness [m]")
    mass_kg: float = Field(gt=0.0, le=10.0, description="one segment's mass [kg] (the arm's payload is 10 kg)")
    grip_face: Literal["+z", "-z"] = Field("+z", description="the face the vacuum cups hold: +z, the face away "
                                                               "from the seat when placed")
    note: str = ""


class Stand(_Part):
    """A staging stand on the floor, in S; the first holds the segments at the start."""

    center_m: tuple[Coord, Coord] = Field(description="its centre (x, y) on the floor in S [m]")
    size_m: tuple[Length, Length, Length] = Field(description="length x width x height [m]")
    note: str = ""


class Zone(_Part):
    """A keep-out rectangle on the floor, in S."""

    name: str
    x_m: Span
    y_m: Span
    reason: str = ""

    @model_validator(mode="after")
    def _spans(self):
        _span_ok("x_m", self.x_m), _span_ok("y_m", self.y_m)
        return self


class Floor(_Part):
    """Where the robot may stand: a rectangle in S less the keep-out zones."""

    x_m: Span
    y_m: Span
    keep_out: list[Zone] = []
    note: str = ""

    @model_validator(mode="after")
    def _spans(self):
        _span_ok("x_m", self.x_m), _span_ok("y_m", self.y_m)
        return self


class Uncertainty(_Part):
    """The prior 1-sigma uncertainty of each dimension (the as-built against the drawing)."""

    manway_diameter_m: Sigma = Field(description="a man-way's diameter [m]")
    manway_center_y_m: Sigma = Field(description="a man-way centre along the wall [m]")
    manway_center_z_m: Sigma = Field(description="a man-way centre's height [m]")
    wall_plane_m: Sigma = Field(description="the front wall's outer face along x [m]")
    wall_thickness_m: Sigma = Field(description="a man-way's wall thickness [m]")
    seat_position_m: Sigma = Field(description="a seat face's centre, each axis [m]")
    seat_tilt_deg: float = Field(ge=0.0, le=5.0, description="a seat face's tilt [deg]")
    note: str = ""


class Job(_Part):
    """What the task does at this site."""

    manway: Ident = Field(description="the id of the man-way the task enters")
    seat: int = Field(0, ge=0, description="the index of the seat (of that man-way's nozzle) the segment goes on")
    note: str = ""


class Site(_Part):
    """A channel head and its job (module doc). Positions in S, metres and degrees."""

    schema_version: Literal[1] = 1
    name: Annotated[str, Field(min_length=1, max_length=80)]
    description: str = ""
    sources: list[str] = Field([], description="the public facts the numbers come from")
    job: Job
    wall: Wall
    chambers: list[Chamber] = Field(min_length=1)
    divider: Divider | None = None
    manways: list[Manway] = Field(min_length=1, max_length=4)
    segments: Segments
    stands: list[Stand] = Field(min_length=1)
    floor: Floor
    uncertainty: Uncertainty
    sha256: str = Field("", description="the file's sha256 (set by load_site; '' for a site made in code)")
    path: str = Field("", description="the file it was read from")

    @model_validator(mode="after")
    def _rules(self):
        problems = rules(self.model_dump(exclude={"sha256", "path"}), _parts(self))
        if problems:
            raise ValueError("; ".join(p.line() for p in problems))
        return self

    # --- lookups ----------------------------------------------------------------------
    def manway(self, manway_id: str | None = None) -> Manway:
        """The man-way ``manway_id`` (None: the job's)."""
        mid = self.job.manway if manway_id is None else manway_id
        for m in self.manways:
            if m.id == mid:
                return m
        raise NotFoundError(f"site {self.name!r} has no man-way {mid!r}; it has {[m.id for m in self.manways]}")

    def job_stand(self, manway_id: str | None = None) -> int:
        """The index of the stand the job at the man-way ``manway_id`` (None: the job's) takes
        its segments from: the one nearest that man-way (its centre on the floor, at the front
        wall's outer face, to the stand's centre). A plant stages a nozzle's segments beside
        the man-way they go through, a stand per man-way: the arm reaches a stand from the
        job's base pose only within about a metre (the testbed's is 0.92 m from its man-way),
        so a job never picks from the stand of another man-way, and a site with one stand
        gives every man-way that stand (a job whose stand is out of reach then stops at
        PICK, its reason given)."""
        m = self.manway(manway_id)
        d = [float(np.hypot(st.center_m[0], st.center_m[1] - m.center_m[0])) for st in self.stands]
        return int(np.argmin(d))

    def chamber(self, chamber_id: str) -> Chamber:
        return next(ch for ch in self.chambers if ch.id == chamber_id)

    def c_offset_y_m(self, manway_id: str | None = None) -> float:
        """The y [m] of C's origin in S: the centre of the man-way ``manway_id`` (None: the job's)."""
        return float(self.manway(manway_id).center_m[0])

    def to_c(self, xyz, manway_id: str | None = None) -> np.ndarray:
        """Points (..., 3) or (..., 2) (x, y[, z]) in S to C (the frame of the man-way ``manway_id``)."""
        p = np.array(xyz, float)
        p[..., 1] -= self.c_offset_y_m(manway_id)
        return p

    def interior(self) -> tuple[tuple[float, float], tuple[float, float], float]:
        """The whole head's interior in S: (x_min, x_max), (y_min, y_max), height [m]."""
        x0 = min(ch.x_m[0] for ch in self.chambers)
        x1 = max(ch.x_m[1] for ch in self.chambers)
        y0 = min(ch.y_m[0] for ch in self.chambers)
        y1 = max(ch.y_m[1] for ch in self.chambers)
        return (x0, x1), (y0, y1), max(ch.height_m for ch in self.chambers)

    def job_seat(self) -> Seat:
        return self.manway().nozzle.seats[self.job.seat]


# --- geometry -------------------------------------------------------------------------
def seat_transform(seat: Seat) -> np.ndarray:
    """4 x 4: the seat face's frame in S (z: the face normal, tilted towards -x by
    ``tilt_deg`` and turned by ``yaw_deg``)."""
    t, y = np.deg2rad(seat.tilt_deg), np.deg2rad(seat.yaw_deg)
    ry = np.array([[np.cos(-t), 0, np.sin(-t)], [0, 1, 0], [-np.sin(-t), 0, np.cos(-t)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    out = np.eye(4)
    out[:3, :3] = rz @ ry
    out[:3, 3] = seat.face_center_m
    return out


def attach_target(seat: Seat, segment_thickness_m: float) -> np.ndarray:
    """4 x 4: the TCP at attach in S (the twin's ``target`` site): on the seat's normal, the
    standoff plus the segment's thickness off the face, the tool axis into the face."""
    from manway.twin import constants as c

    off = np.eye(4)
    off[2, 3] = c.SEAT_STANDOFF_M + segment_thickness_m
    return seat_transform(seat) @ off @ np.diag([1.0, -1.0, -1.0, 1.0])  # quat (0, 1, 0, 0): half turn about x


# --- validation -----------------------------------------------------------------------
@dataclass(frozen=True)
class Problem:
    """One thing wrong with a site file: its field (a dotted path), the value, the rule."""

    field: str
    value: object
    rule: str

    def line(self) -> str:
        return f"{self.field} = {self.value!r}: {self.rule}"


class SiteError(InvalidInputError):
    """A site file that cannot be used; ``problems`` lists every problem found."""

    def __init__(self, source: str, problems: list[Problem]):
        self.source, self.problems = source, list(problems)
        n = len(self.problems)
        super().__init__(f"site {source}: {n} problem{'s' if n != 1 else ''}:\n"
                         + "\n".join(f"  - {p.line()}" for p in self.problems))


def _loc(loc) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _parts(site: Site) -> dict:
    return {k: getattr(site, k) for k in Site.model_fields if k not in ("sha256", "path")}


def _check_sections(raw: dict) -> tuple[dict, list[Problem]]:
    """Validate each top-level section of ``raw`` on its own; returns the sections that
    passed (as models) and the problems of those that did not (pydantic's, reworded)."""
    problems: list[Problem] = []
    parts: dict = {}
    names = [k for k in Site.model_fields if k not in ("sha256", "path")]
    for key in raw:
        if key not in names:
            problems.append(Problem(key, raw[key], f"not a field of a site file (fields: {', '.join(names)})"))
    for key, info in Site.model_fields.items():
        if key in ("sha256", "path"):
            continue
        if key not in raw:
            if info.is_required():
                problems.append(Problem(key, None, "missing (a required section)"))
            else:
                parts[key] = info.get_default(call_default_factory=True)
            continue
        try:
            parts[key] = TypeAdapter(info.annotation).validate_python(raw[key])
        except ValidationError as e:
            for err in e.errors(include_url=False):
                loc = _loc((key, *err["loc"]))
                problems.append(Problem(loc, err.get("input"), err["msg"]))
    return parts, problems


def _field(parts: dict, raw: dict, section: str, name: str, model: type[BaseModel]):
    """One field of a section, validated on its own: the section's where it passed, else the
    raw value if it alone is valid (a rule that needs only it still runs), else None."""
    if parts.get(section) is not None:
        return getattr(parts[section], name)
    value = raw.get(section, {}).get(name) if isinstance(raw.get(section), dict) else None
    if value is None:
        return None
    info = model.model_fields[name]
    try:
        ann = Annotated[info.annotation, *info.metadata] if info.metadata else info.annotation
        return TypeAdapter(ann).validate_python(value)
    except ValidationError:
        return None


def rules(raw: dict, parts: dict) -> list[Problem]:
    """The rules between sections, on the sections that passed their own checks (``parts``:
    name -> model); each rule that needs a section that did not pass is skipped."""
    out: list[Problem] = []
    mws: list[Manway] | None = parts.get("manways")
    chambers: list[Chamber] | None = parts.get("chambers")
    wall: Wall | None = parts.get("wall")
    seg_size = _field(parts, raw, "segments", "size_m", Segments)  # its size alone, even if its mass is bad
    div: Divider | None = parts.get("divider")
    floor: Floor | None = parts.get("floor")
    job: Job | None = parts.get("job")
    ch_ids = None if chambers is None else [ch.id for ch in chambers]
    if chambers is not None and len(set(ch_ids)) != len(ch_ids):
        out.append(Problem("chambers", ch_ids, "chamber ids must be unique"))
    if mws is not None:
        ids = [m.id for m in mws]
        if len(set(ids)) != len(ids):
            out.append(Problem("manways", ids, "man-way ids must be unique"))
        if job is not None:
            if job.manway not in ids:
                out.append(Problem("job.manway", job.manway, f"must name a man-way of the site ({ids})"))
            else:
                m = mws[ids.index(job.manway)]
                if job.seat >= len(m.nozzle.seats):
                    out.append(Problem("job.seat", job.seat, f"man-way {m.id!r}'s nozzle has "
                                                             f"{len(m.nozzle.seats)} seat(s)"))
        seg_count = _field(parts, raw, "segments", "count", Segments)
        for i, m in enumerate(mws):
            f = f"manways[{i}]"
            r = m.diameter_m / 2
            # a dam of N segments needs N seats on its nozzle (one segment a seat), and two
            # seated segments must not overlap: their centres at least the segment's narrow side apart
            if seg_count is not None and seg_count > len(m.nozzle.seats):
                out.append(Problem("segments.count", seg_count, f"a segment a seat: man-way {m.id!r}'s nozzle has "
                                                                 f"{len(m.nozzle.seats)} seat(s)"))
            if seg_size is not None:
                for a in range(len(m.nozzle.seats)):
                    for b in range(a + 1, len(m.nozzle.seats)):
                        pa, pb = (np.array(m.nozzle.seats[k].face_center_m) for k in (a, b))
                        gap = float(np.linalg.norm(pa - pb))
                        if gap < min(seg_size[0], seg_size[1]):
                            out.append(Problem(f"{f}.nozzle.seats[{b}].face_center_m", list(pb),
                                               f"{gap:.3f} m from seat {a}'s centre: the segments on them would "
                                               f"overlap (at least {min(seg_size[0], seg_size[1]):g} m, the "
                                               "segment's narrow side)"))
            if m.diameter_m > 2 * SURROUND_HALF_M - 0.05:
                out.append(Problem(f"{f}.diameter_m", m.diameter_m, f"the twin cuts a man-way from a "
                                   f"{2 * SURROUND_HALF_M:.2f} m square surround: at most "
                                   f"{2 * SURROUND_HALF_M - 0.05:.2f} m"))
            if seg_size is not None:
                diag = float(np.hypot(seg_size[0], seg_size[1]))
                clear = m.diameter_m - diag
                if clear < MIN_SEGMENT_CLEARANCE_M:
                    out.append(Problem(f"{f}.diameter_m", m.diameter_m,
                                       f"too small for the segment: its {seg_size[0]:g} x {seg_size[1]:g} m face "
                                       f"(diagonal {diag:.3f} m) passes with {clear * 1000:.0f} mm clearance, "
                                       f"{MIN_SEGMENT_CLEARANCE_M * 1000:.0f} mm needed"))
            y, z = m.center_m
            if wall is not None:
                if abs(y - wall.center_y_m) + SURROUND_HALF_M > wall.half_width_m + 1e-9:
                    out.append(Problem(f"{f}.center_m", list(m.center_m), f"the opening's "
                                       f"{2 * SURROUND_HALF_M:.2f} m surround must lie on the wall (y within "
                                       f"{wall.center_y_m - wall.half_width_m + SURROUND_HALF_M:.3f} .. "
                                       f"{wall.center_y_m + wall.half_width_m - SURROUND_HALF_M:.3f} m)"))
                if z - SURROUND_HALF_M < 0.05 or z + SURROUND_HALF_M > wall.height_m - 0.05:
                    z_hi = wall.height_m - SURROUND_HALF_M - 0.05
                    out.append(Problem(f"{f}.center_m", list(m.center_m), f"the opening's surround must lie on "
                                       f"the wall with 0.05 m above the floor and below its top (z within "
                                       f"{SURROUND_HALF_M + 0.05:.2f} .. {z_hi:.2f} m)"))
            if chambers is not None:
                if m.chamber not in ch_ids:
                    out.append(Problem(f"{f}.chamber", m.chamber, f"must name a chamber ({ch_ids})"))
                else:
                    ch = chambers[ch_ids.index(m.chamber)]
                    if y - r < ch.y_m[0] or y + r > ch.y_m[1] or z + r > ch.height_m:
                        out.append(Problem(f"{f}.center_m", list(m.center_m), f"the opening (radius {r:g} m) must "
                                           f"open into its chamber {ch.id!r} (y {list(ch.y_m)}, height "
                                           f"{ch.height_m:g} m)"))
                    if ch.x_m[0] < m.wall_thickness_m - 1e-9:
                        out.append(Problem(f"{f}.wall_thickness_m", m.wall_thickness_m, f"its chamber "
                                           f"{ch.id!r} begins at x = {ch.x_m[0]:g} m, inside the wall"))
                    for k, s in enumerate(m.nozzle.seats):
                        sx, sy, sz = s.face_center_m
                        inside = (ch.x_m[0] + 0.05 <= sx <= ch.x_m[1] - 0.05
                                  and ch.y_m[0] + 0.05 <= sy <= ch.y_m[1] - 0.05 and 0.1 <= sz <= ch.height_m - 0.1)
                        if not inside:
                            out.append(Problem(f"{f}.nozzle.seats[{k}].face_center_m", list(s.face_center_m),
                                               f"must lie inside chamber {ch.id!r} with 0.05 m to its walls "
                                               f"(x {list(ch.x_m)}, y {list(ch.y_m)}, z 0.1 .. "
                                               f"{ch.height_m - 0.1:g} m)"))
            if div is not None:
                gap = abs(div.y_m - y) - r - div.thickness_m / 2
                if gap < MIN_DIVIDER_GAP_M:
                    what = "crosses the opening" if gap < 0 else f"is {gap * 1000:.0f} mm from the opening's edge"
                    out.append(Problem("divider.y_m", div.y_m, f"the divider {what} of man-way {m.id!r} "
                                       f"(centre y {y:g} m, radius {r:g} m); its face must be "
                                       f"{MIN_DIVIDER_GAP_M * 1000:.0f} mm or more from every opening"))
        for i in range(len(mws)):
            for j in range(i + 1, len(mws)):
                a, b = mws[i], mws[j]
                dy = abs(a.center_m[0] - b.center_m[0])
                if dy < a.diameter_m / 2 + b.diameter_m / 2:
                    out.append(Problem(f"manways[{j}].center_m", list(b.center_m),
                                       f"overlaps man-way {a.id!r} (centres {dy:.3f} m apart, radii "
                                       f"{a.diameter_m / 2:g} + {b.diameter_m / 2:g} m)"))
                elif dy < 2 * SURROUND_HALF_M + MIN_WEB_M:
                    out.append(Problem(f"manways[{j}].center_m", list(b.center_m),
                                       f"too close to man-way {a.id!r}: centres {dy:.3f} m apart, "
                                       f"{2 * SURROUND_HALF_M + MIN_WEB_M:.2f} m needed (two "
                                       f"{2 * SURROUND_HALF_M:.2f} m surrounds and a {MIN_WEB_M:g} m web)"))
    if div is not None and chambers is not None:
        if len(chambers) < 2:
            out.append(Problem("divider", raw.get("divider"), "a divider needs two chambers to divide"))
        elif not any(a.y_m[1] <= div.y_m - div.thickness_m / 2 + 1e-9 and
                     b.y_m[0] >= div.y_m + div.thickness_m / 2 - 1e-9
                     for a in chambers for b in chambers if a is not b):
            out.append(Problem("divider.y_m", div.y_m, "the plate must lie between two chambers (one chamber's "
                                                       "y_max at or below its near face, another's y_min at or "
                                                       "above its far face)"))
    if seg_size is not None and tuple(seg_size) != TWIN_SEGMENT_SIZE_M:
        out.append(Problem("segments.size_m", list(seg_size),
                           f"the twin's dam, its held-dam collision box and the grasp are built for "
                           f"{list(TWIN_SEGMENT_SIZE_M)} m; another size is not supported yet"))
    stands: list[Stand] | None = parts.get("stands")
    if floor is not None:
        for k, z in enumerate(floor.keep_out):
            if z.x_m[0] < floor.x_m[0] or z.x_m[1] > floor.x_m[1] or z.y_m[0] < floor.y_m[0] or z.y_m[1] > floor.y_m[1]:
                out.append(Problem(f"floor.keep_out[{k}]", z.name, "a keep-out zone must lie on the floor area"))
        if stands is not None:
            for k, s in enumerate(stands):
                x, y = s.center_m
                if not (floor.x_m[0] <= x <= floor.x_m[1] and floor.y_m[0] <= y <= floor.y_m[1]):
                    out.append(Problem(f"stands[{k}].center_m", list(s.center_m), "must lie on the floor area "
                                       f"(x {list(floor.x_m)}, y {list(floor.y_m)})"))
                if x + s.size_m[0] / 2 > 0.0:
                    out.append(Problem(f"stands[{k}].center_m", list(s.center_m), "must stand before the front "
                                       "wall (its far side at x <= 0)"))
        if mws is not None and seg_size is not None:
            for i, m in enumerate(mws):
                for k, s in enumerate(m.nozzle.seats):
                    n = reachable_base_poses(floor, s, seg_size[2], m)
                    if n == 0:
                        out.append(Problem(f"manways[{i}].nozzle.seats[{k}].face_center_m", list(s.face_center_m),
                                           "no base pose on the floor area (outside the keep-out zones, the base "
                                           f"{BASE_WALL_GAP_M:g} m before the wall) reaches its attach pose "
                                           "(the arm's closed-form reach, planning.irm.reachable_poses)"))
    return out


def base_pose_grid(floor: Floor, manway: Manway):
    """The grid of base poses a reach check scores for ``manway`` (planning.irm.BaseGrid in
    S): the floor before the wall within 1.6 m of the wall and 0.8 m along it of the
    opening (the arm's reach is 1.3 m), clipped to the floor area, every yaw within 90 deg
    of facing the wall."""
    from manway.planning.irm import BaseGrid

    y = manway.center_m[0]
    x0 = max(floor.x_m[0], -1.6)
    x1 = min(floor.x_m[1], -(BASE_HALF_LENGTH_M + BASE_WALL_GAP_M))
    y0, y1 = max(floor.y_m[0], y - 0.8), min(floor.y_m[1], y + 0.8)
    if not (x0 < x1 and y0 < y1):
        return None
    nx = max(2, int(round((x1 - x0) / REACH_GRID_STEP_M)))
    ny = max(2, int(round((y1 - y0) / REACH_GRID_STEP_M)))
    return BaseGrid(x_m=(x0, x1), y_m=(y0, y1), nx=nx, ny=ny, yaw_deg=(-90.0, 90.0),
                    yaw_step_deg=REACH_GRID_YAW_STEP_DEG)


def reachable_mask(floor: Floor, seat: Seat, segment_thickness_m: float, manway: Manway):
    """(grid, mask): the base poses (grid in S) from which the arm reaches the seat's attach
    pose, outside every keep-out zone (the base's half width clear of it); None, None when
    the floor has no room before the wall near the man-way."""
    from manway.planning.irm import reachable_poses

    grid = base_pose_grid(floor, manway)
    if grid is None:
        return None, None
    mask = reachable_poses(grid, attach_target(seat, segment_thickness_m))
    xs, ys = grid.xs(), grid.ys()
    for z in floor.keep_out:
        inx = (xs >= z.x_m[0] - BASE_HALF_WIDTH_M) & (xs <= z.x_m[1] + BASE_HALF_WIDTH_M)
        iny = (ys >= z.y_m[0] - BASE_HALF_WIDTH_M) & (ys <= z.y_m[1] + BASE_HALF_WIDTH_M)
        mask &= ~(inx[:, None, None] & iny[None, :, None])
    return grid, mask


def reachable_base_poses(floor: Floor, seat: Seat, segment_thickness_m: float, manway: Manway) -> int:
    """How many base poses of :func:`base_pose_grid` reach the seat (reach only, no collisions)."""
    _, mask = reachable_mask(floor, seat, segment_thickness_m, manway)
    return 0 if mask is None else int(mask.sum())


# --- loading --------------------------------------------------------------------------
def site_path(name_or_path: str | Path) -> Path:
    """A site file: a path, or the name of a shipped site (``testbed`` -> twin/sites/testbed.toml)."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise NotFoundError(f"no site file at {p}")
        return p
    q = SITES_DIR / f"{name_or_path}.toml"
    if not q.is_file():
        names = sorted(f.stem for f in SITES_DIR.glob("*.toml"))
        raise NotFoundError(f"no site file {name_or_path!r}: give a path or one of the shipped sites {names}")
    return q


def parse_site(text: str, source: str = "<text>") -> Site:
    """A site from TOML text; raises :class:`SiteError` with every problem at once."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SiteError(source, [Problem("(file)", None, f"not valid TOML: {e}")]) from None
    parts, problems = _check_sections(raw)
    problems += rules(raw, parts)
    if problems:
        raise SiteError(source, problems)
    return Site.model_validate({**parts, "sha256": hashlib.sha256(text.encode()).hexdigest()})


def load_site(name_or_path: str | Path = DEFAULT_SITE) -> Site:
    """Read and validate a site file (a path or a shipped site's name; module doc)."""
    p = site_path(name_or_path)
    data = p.read_bytes()
    site = parse_site(data.decode("utf-8"), str(p))
    return site.model_copy(update={"sha256": hashlib.sha256(data).hexdigest(), "path": str(p.resolve())})


def site_record(site: Site | None) -> dict:
    """What a run log and the console say of the site in force (None: the testbed's
    committed scene, which its site file builds): name, man-way, the file and its sha256."""
    if site is None:
        p = SITES_DIR / f"{DEFAULT_SITE}.toml"
        return {"name": DEFAULT_SITE, "manway": "hot", "path": str(p),
                "sha256": hashlib.sha256(p.read_bytes()).hexdigest(), "built_from": "the committed scene"}
    return {"name": site.name, "manway": site.job.manway, "path": site.path, "sha256": site.sha256,
            "built_from": "the site file"}


def testbed() -> Site:
    """The paper's testbed, the default site."""
    return load_site(DEFAULT_SITE)
