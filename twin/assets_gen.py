"""Write ``twin/assets/compartment.xml`` from the dimensions in :mod:`twin.constants`.

The compartment is all primitives (boxes), so collision stays exact and portable: the
circular man-way is cut from the front wall as a 24-gon whose inscribed circle is the
0.45 m man-way. ``python -m twin.assets_gen`` rewrites the file; a test checks that the
committed file is what this module writes.

A site (:mod:`twin.site`) is written the same way (:func:`site_compartment_xml`): both go
through one :class:`Layout` (the walls, the man-ways, the divider, the seats and the stands
in C); the testbed's site file gives the committed compartment, line for line.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from manway.twin import constants as c
from manway.twin.errors import InvalidInputError

# One slot per seat for a segment already in place (a static box of the compartment, the
# segment's size), parked this far under the floor in C while its seat is empty: the twin
# and the collision model move it onto the seat when a segment is seated
# (:meth:`twin.twin.Twin.place_segment`, :class:`twin.plant_model.SeatedSegment`), so that a
# later segment's passage and every verification see the ones already in place. The dam
# body (one free body) is the segment being handled.
SEGMENT_SLOT_PREFIX = "segment_slot_"
SEGMENT_SLOT_PARK_C = (0.0, 0.0, -2.0)


def segment_slot(k: int) -> str:
    """The name of the ``k``-th seat's segment slot geom (the layout's seat order)."""
    return f"{SEGMENT_SLOT_PREFIX}{int(k)}"


def _f(*xs: float) -> str:
    return " ".join(f"{x:.5f}".rstrip("0").rstrip(".") if x else "0" for x in xs)


def _box(name: str, center, half, quat=(1.0, 0.0, 0.0, 0.0), cls: str = "wall") -> str:
    q = "" if tuple(quat) == (1.0, 0.0, 0.0, 0.0) else f' quat="{_f(*quat)}"'
    return f'      <geom name="{name}" class="{cls}" type="box" pos="{_f(*center)}" size="{_f(*half)}"{q}/>'


@dataclass(frozen=True)
class Hole:
    """A man-way in the front wall as the generator cuts it, in C [m]: its id, centre along
    the wall ``y`` and height ``z``, ``diameter`` and the wall's ``thickness`` there."""

    id: str
    y: float
    z: float
    diameter: float
    thickness: float


@dataclass(frozen=True)
class SeatPlace:
    """A nozzle seat in C: the name suffix of its body and sites ('' for the job's), its
    face centre (3,) [m], tilt and yaw [deg] (:func:`twin.site.seat_transform`)."""

    suffix: str
    center: tuple
    tilt_deg: float
    yaw_deg: float


@dataclass(frozen=True)
class Layout:
    """Everything the compartment MJCF is written from, in C [m] (the job's man-way at
    y = 0): the front wall's extent along y and height, the head's wall thickness, the
    man-ways (the job's first), the interior box, the divider (y, thickness) or None, the
    seats (the job's first), the stands ((x, y), (length, width, height)) and the
    surround's half side."""

    wall_y: tuple[float, float]
    wall_h: float
    wall_t: float
    holes: tuple[Hole, ...]
    interior_x: tuple[float, float]
    interior_y: tuple[float, float]
    interior_h: float
    divider: tuple[float, float] | None
    seats: tuple[SeatPlace, ...]
    stands: tuple[tuple[tuple[float, float], tuple[float, float, float]], ...]
    surround: float
    waypoint: tuple[float, float, float]


def _hole_boxes(h: Hole, sq: float, wall_h: float, suffix: str = "", rim: str = "rim_") -> list[tuple]:
    """The boxes around one man-way: the wall below and above its square surround, and the
    24 ring segments (inner faces tangent to its circle, a 3 mm proud flange)."""
    r, cz, t2, y = h.diameter / 2, h.z, h.thickness / 2, h.y
    one = (1.0, 0.0, 0.0, 0.0)
    boxes = [
        (f"wall_front_bottom{suffix}", (t2, y, (cz - sq) / 2), (t2, sq, (cz - sq) / 2), one, "wall"),
        (f"wall_front_top{suffix}", (t2, y, (cz + sq + wall_h) / 2), (t2, sq, (wall_h - cz - sq) / 2), one, "wall"),
    ]
    n = c.MANWAY_RING_SEGMENTS
    depth = np.hypot(sq, sq) - r + 0.012
    half_w = (r + depth) * np.tan(np.pi / n) + 0.002
    for k in range(n):
        a = 2 * np.pi * k / n
        u = np.array([0.0, -np.sin(a), np.cos(a)])
        center = np.array([t2, y, cz]) + (r + depth / 2) * u
        quat = (np.cos(a / 2), np.sin(a / 2), 0.0, 0.0)
        boxes.append((f"{rim}{k:02d}", tuple(center), (t2 + 0.003, half_w, depth / 2), quat, "rim"))
    return boxes


def _strip(name: str, y0: float, y1: float, thickness: float, wall_h: float) -> tuple:
    t2 = thickness / 2
    return (name, (t2, (y0 + y1) / 2, wall_h / 2), (t2, (y1 - y0) / 2, wall_h / 2), (1.0, 0.0, 0.0, 0.0), "wall")


def front_wall_boxes(manway_diameter_m: float = c.MANWAY_DIAMETER_M, manway_z_m: float = c.MANWAY_CENTER_C[2],
                     thickness_m: float = c.WALL_THICKNESS_M, scale: float = 1.0,
                     wall_y_m: tuple[float, float] | None = None) -> list[tuple]:
    """The front wall around the job's man-way and its rim as boxes in C: ``(name, centre
    (3,), half sizes (3,), quat wxyz (4,), class)`` [m]; the outer face at x = 0, the wall
    ``thickness_m`` deep, the man-way ``manway_diameter_m`` across centred ``manway_z_m``
    high (at C y = 0, C's definition), the lengths along the wall scaled by ``scale``; the
    wall left and right of the man-way's surround reaches to ``wall_y_m`` (y_left, y_right)
    (default: the testbed's wall, +-0.9 m scaled; a site with two man-ways: to the other's
    surround). The MJCF (:func:`compartment_xml`, :func:`site_compartment_xml`) and a plant
    model applied to a collision checker (:meth:`twin.collision.CollisionChecker.apply_plant`)
    are both made of these boxes."""
    s = float(scale)
    sq = 0.30 * s  # half side of the square opening that the ring segments fill
    hw, wall_h = c.FRONT_WALL_HALF_WIDTH_M * s, c.FRONT_WALL_HEIGHT_M * s
    yl, yr = (-hw, hw) if wall_y_m is None else (float(wall_y_m[0]), float(wall_y_m[1]))
    t = float(thickness_m)
    hole = Hole("job", 0.0, float(manway_z_m), float(manway_diameter_m), t)
    boxes = [_strip("wall_front_left", yl, -sq, t, wall_h), _strip("wall_front_right", sq, yr, t, wall_h)]
    return boxes + _hole_boxes(hole, sq, wall_h)


def job_wall_span(layout: Layout) -> tuple[float, float]:
    """How far the wall left and right of the job's man-way reaches along y in C [m]: to the
    wall's ends or the next man-way's surround."""
    sq = layout.surround
    left = [h.y + sq for h in layout.holes[1:] if h.y < 0]
    right = [h.y - sq for h in layout.holes[1:] if h.y > 0]
    return (max(left) if left else layout.wall_y[0], min(right) if right else layout.wall_y[1])


def _all_front_boxes(layout: Layout) -> list[tuple]:
    job = layout.holes[0]
    sq, wall_h = layout.surround, layout.wall_h
    span = job_wall_span(layout)
    boxes = front_wall_boxes(job.diameter, job.z, job.thickness, layout.surround / 0.30, span)
    if abs(wall_h - c.FRONT_WALL_HEIGHT_M * layout.surround / 0.30) > 1e-9:  # a site's own wall height
        boxes = [_strip("wall_front_left", span[0], -sq, job.thickness, wall_h),
                 _strip("wall_front_right", sq, span[1], job.thickness, wall_h)] + _hole_boxes(job, sq, wall_h)
    others = sorted(layout.holes[1:], key=lambda h: h.y)
    for h in others:
        boxes += _hole_boxes(h, sq, wall_h, f"_{h.id}", f"rim_{h.id}_")
        # the wall beyond it (away from the job's man-way): to the next man-way or the end
        if h.y < 0:
            nxt = [o.y + sq for o in others if o.y < h.y]
            y0, y1 = (max(nxt) if nxt else layout.wall_y[0]), h.y - sq
        else:
            nxt = [o.y - sq for o in others if o.y > h.y]
            y0, y1 = h.y + sq, (min(nxt) if nxt else layout.wall_y[1])
        if y1 - y0 > 1e-6:
            boxes.append(_strip(f"wall_front_outer_{h.id}", y0, y1, h.thickness, wall_h))
    return boxes


def _seat_lines(seat: SeatPlace) -> list[str]:
    from manway.twin.site import Seat, seat_transform

    tf = seat_transform(Seat(face_center_m=tuple(seat.center), tilt_deg=seat.tilt_deg, yaw_deg=seat.yaw_deg))
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, tf[:3, :3].flatten())
    if seat.yaw_deg == 0.0:  # the committed file's form
        tilt = np.deg2rad(seat.tilt_deg)
        q = np.array([np.cos(-tilt / 2), 0.0, np.sin(-tilt / 2), 0.0])
    pos = np.asarray(seat.center, float)
    tilt = np.deg2rad(seat.tilt_deg)
    col_top = pos[2] - 0.17 * np.sin(tilt) - 0.03
    sfx = seat.suffix
    target = (f'        <site name="{c.SITE_TARGET}{sfx}" pos="0 0 {c.SEAT_STANDOFF_M + c.DAM_SIZE_M[2]:.4f}" '
              'quat="0 1 0 0" size="0.012" rgba="0.1 0.9 0.2 1"/>')
    return [
        _box(f"seat_column{sfx}", (pos[0], pos[1], col_top / 2), (0.08, 0.08, col_top / 2)),
        f'      <body name="{c.BODY_SEAT}{sfx}" pos="{_f(*pos)}" quat="{_f(*q)}">',
        f'        <geom name="seat_plate{sfx}" class="seat" type="box" pos="0 0 -0.02" '
        f'size="{_f(*c.SEAT_PLATE_HALF_M, 0.02)}"/>',
        f'        <geom name="nozzle_mouth{sfx}" class="marking" type="cylinder" pos="0 0 0.0005" '
        'size="0.07 0.0005"/>' if sfx else
        '        <geom name="nozzle_mouth" class="marking" type="cylinder" pos="0 0 0.0005" size="0.07 0.0005"/>',
        f'        <site name="{c.SITE_SEAT}{sfx}" size="0.01"/>',
        target,
        "      </body>",
    ]


def layout_xml(layout: Layout, header: str) -> str:
    """The compartment MJCF text (a ``<mujoco>`` fragment included by ``scene.xml``) of ``layout``."""
    t2 = layout.wall_t / 2
    wall_h = layout.wall_h
    x0, x1 = layout.interior_x
    y0, y1 = layout.interior_y
    h = layout.interior_h
    lines = [
        header,
        '<mujoco model="sg_compartment">',
        "  <worldbody>",
        f'    <body name="{c.BODY_COMPARTMENT}" pos="{_f(*c.COMPARTMENT_NOMINAL_W[:2], 0)}">',
    ]
    lines += [_box(name, centre, half, quat, cls) for name, centre, half, quat, cls in _all_front_boxes(layout)]
    lines += [
        _box("wall_left", ((x0 + x1 + 2 * t2) / 2, y0 - t2, wall_h / 2),
             ((x1 - x0 + 2 * t2) / 2, t2, wall_h / 2)),
        _box("wall_right", ((x0 + x1 + 2 * t2) / 2, y1 + t2, wall_h / 2),
             ((x1 - x0 + 2 * t2) / 2, t2, wall_h / 2)),
        _box("wall_back", (x1 + t2, (y0 + y1) / 2, wall_h / 2), (t2, (y1 - y0) / 2, wall_h / 2)),
        _box("roof", ((x0 + x1 + 2 * t2) / 2, (y0 + y1) / 2, h + t2), ((x1 - x0 + 2 * t2) / 2, (y1 - y0) / 2, t2)),
        _box("chamber_floor", ((x0 + x1) / 2, (y0 + y1) / 2, 0.005), ((x1 - x0) / 2, (y1 - y0) / 2, 0.005)),
    ]
    if layout.divider is not None:
        dy, dt = layout.divider
        xa = max(hole.thickness for hole in layout.holes)  # from the front wall's inner face to the back wall
        lines.append(_box("divider", ((xa + x1) / 2, dy, h / 2), ((x1 - xa) / 2, dt / 2, h / 2)))
    for seat in layout.seats:
        lines += _seat_lines(seat)
    for k in range(len(layout.seats)):
        lines.append(_box(segment_slot(k), SEGMENT_SLOT_PARK_C, np.array(c.DAM_SIZE_M) / 2, cls="seated"))
    lines.append(f'      <site name="{c.SITE_WAYPOINT}" pos="{_f(*layout.waypoint)}" size="0.015" '
                 'rgba="0.1 0.9 0.2 1"/>')
    for k, ((sx, sy), size) in enumerate(layout.stands):
        half = np.array(size) / 2
        sfx = "" if k == 0 else f"_{k}"
        lines.append(_box(f"dam_stand{sfx}", (sx, sy, half[2]), half, cls="stand"))
        if k == 0:
            lines.append(f'      <site name="stand_top" pos="{_f(sx, sy, 2 * half[2])}" size="0.01"/>')
    lines += ["    </body>", "  </worldbody>", "</mujoco>", ""]
    return "\n".join(lines)


def design_layout(scale: float = 1.0, manway_diameter_m: float | None = None,
                  front_wall_thickness_m: float | None = None) -> Layout:
    """The testbed's layout from :mod:`twin.constants` (an as-built variant: see
    :func:`compartment_xml`)."""
    if not (0.8 <= scale <= 1.2):
        raise InvalidInputError(f"scale must be within [0.8, 1.2], got {scale}")
    d_m = c.MANWAY_DIAMETER_M * scale if manway_diameter_m is None else float(manway_diameter_m)
    if not (0.30 <= d_m <= 0.55):
        raise InvalidInputError(f"manway_diameter_m must be within [0.30, 0.55] m, got {d_m}")
    s = float(scale)
    t_front = c.WALL_THICKNESS_M * s if front_wall_thickness_m is None else float(front_wall_thickness_m)
    if not (0.05 <= t_front <= 0.20):
        raise InvalidInputError(f"front_wall_thickness_m must be within [0.05, 0.20] m, got {t_front}")
    hw = c.FRONT_WALL_HALF_WIDTH_M * s
    seat = c.SEAT_FACE_CENTER_C * s
    return Layout(
        wall_y=(-hw, hw), wall_h=c.FRONT_WALL_HEIGHT_M * s, wall_t=c.WALL_THICKNESS_M * s,
        holes=(Hole("hot", 0.0, c.MANWAY_CENTER_C[2] * s, d_m, t_front),),
        interior_x=tuple(v * s for v in c.CHAMBER_X_M), interior_y=tuple(v * s for v in c.CHAMBER_Y_M),
        interior_h=c.CHAMBER_HEIGHT_M * s, divider=None,
        seats=(SeatPlace("", tuple(seat), c.SEAT_TILT_DEG, 0.0),),
        stands=((tuple(c.STAND_CENTER_C * s), tuple(np.array(c.STAND_SIZE_M) * s)),),
        surround=0.30 * s, waypoint=tuple(c.MANWAY_CENTER_C * s))


def site_layout(site, manway_id: str | None = None) -> Layout:
    """The layout of ``site`` (:class:`twin.site.Site`) in the C frame of the man-way
    ``manway_id`` (None: the job's), that man-way and its nozzle's seat the job's (the twin's
    ``seat`` / ``target`` / ``waypoint`` sites and the plant model's front wall); the other
    man-ways, seats and stands named with their id or index (``rim_cold_00``,
    ``nozzle_seat_cold``, ``target_cold``, ``dam_stand_1``)."""
    job = site.manway(manway_id)
    oy = float(job.center_m[0])
    seat_k = site.job.seat if job.id == site.job.manway else 0

    def hole(m):
        return Hole(m.id, float(m.center_m[0]) - oy, float(m.center_m[1]), m.diameter_m, m.wall_thickness_m)

    seats = []
    for m in [job] + [m for m in site.manways if m.id != job.id]:
        order = [seat_k] + [k for k in range(len(m.nozzle.seats)) if k != seat_k] if m is job else \
            list(range(len(m.nozzle.seats)))
        for k in order:
            s = m.nozzle.seats[k]
            sfx = "" if (m is job and k == seat_k) else (f"_{m.id}" if k == 0 else f"_{m.id}_{k}")
            cx, cy, cz = s.face_center_m
            seats.append(SeatPlace(sfx, (cx, cy - oy, cz), s.tilt_deg, s.yaw_deg))
    (x0, x1), (y0, y1), h = site.interior()
    w = site.wall
    return Layout(
        wall_y=(w.center_y_m - w.half_width_m - oy, w.center_y_m + w.half_width_m - oy), wall_h=w.height_m,
        wall_t=w.thickness_m, holes=tuple([hole(job)] + [hole(m) for m in site.manways if m.id != job.id]),
        interior_x=(x0, x1), interior_y=(y0 - oy, y1 - oy), interior_h=h,
        divider=None if site.divider is None else (site.divider.y_m - oy, site.divider.thickness_m),
        seats=tuple(seats),
        stands=job_stands_c(site, job.id),
        surround=0.30, waypoint=(job.wall_thickness_m / 2, 0.0, float(job.center_m[1])))


def job_stands_c(site, manway_id: str | None = None) -> tuple:
    """The stands of ``site`` as ``((x, y) of the centre in the C of the man-way
    ``manway_id`` (None: the job's) [m], (length, width, height) [m])``, the job's stand
    first (:meth:`twin.site.Site.job_stand`: the one nearest the man-way; the twin's
    ``dam_stand`` with its ``stand_top``, where the scene puts the dam and PICK takes it
    from), the others in the file's order (``dam_stand_1``, ...); the testbed's one stand
    (twin.constants) where ``site`` is None."""
    if site is None:
        return ((tuple(float(v) for v in c.STAND_CENTER_C), tuple(c.STAND_SIZE_M)),)
    oy = float(site.manway(manway_id).center_m[0])
    k0 = site.job_stand(manway_id)
    order = [k0] + [k for k in range(len(site.stands)) if k != k0]
    return tuple(((float(site.stands[k].center_m[0]), float(site.stands[k].center_m[1]) - oy),
                  tuple(float(v) for v in site.stands[k].size_m)) for k in order)


def job_stand_c(site, manway_id: str | None = None) -> tuple[np.ndarray, tuple]:
    """The job's stand (:func:`job_stands_c`'s first): its centre (2,) in C [m] and size [m]."""
    centre, size = job_stands_c(site, manway_id)[0]
    return np.array(centre), size


def job_seats(site) -> list[tuple[int, np.ndarray]]:
    """The seats of the job's nozzle in the order of their segment slots (the job's seat
    first: :func:`site_layout`): ``(the seat's index on the nozzle, its face (4 x 4) in the
    job's C)``; the testbed's one seat (twin.constants) where ``site`` is None."""
    from manway.twin.site import Seat, seat_transform

    if site is None:
        return [(0, seat_transform(Seat(face_center_m=tuple(c.SEAT_FACE_CENTER_C), tilt_deg=c.SEAT_TILT_DEG)))]
    m = site.manway()
    k0 = site.job.seat
    oy = float(m.center_m[0])
    out = []
    for k in [k0] + [k for k in range(len(m.nozzle.seats)) if k != k0]:
        s = m.nozzle.seats[k]
        cx, cy, cz = s.face_center_m
        out.append((k, seat_transform(Seat(face_center_m=(cx, cy - oy, cz), tilt_deg=s.tilt_deg,
                                           yaw_deg=s.yaw_deg))))
    return out


def compartment_xml(scale: float = 1.0, manway_diameter_m: float | None = None,
                    front_wall_thickness_m: float | None = None) -> str:
    """The compartment MJCF text (a ``<mujoco>`` fragment included by ``scene.xml``).

    The defaults write the design (the committed file). An *as-built* variant, for
    perception tests off the design: every length of the compartment and its stand scaled
    by ``scale`` about the frame C (a mock-up built larger or smaller than drawn), the
    man-way cut ``manway_diameter_m`` [m] wide (default: the design's, scaled), and the
    front wall (the man-way's) ``front_wall_thickness_m`` [m] thick, its outer face where
    the design has it (default: the design's, scaled)."""
    lay = design_layout(scale, manway_diameter_m, front_wall_thickness_m)
    s, d_m, t_front = float(scale), lay.holes[0].diameter, lay.holes[0].thickness
    design = s == 1.0 and manway_diameter_m is None and front_wall_thickness_m is None
    header = ("<!-- Generated by `python -m twin.assets_gen` from twin/constants.py: do not edit. -->" if design else
              f"<!-- As-built variant (twin.assets_gen): scale {s:g}, man-way {d_m:g} m, front wall {t_front:g} m. -->")
    return layout_xml(lay, header)


def site_compartment_xml(site, manway_id: str | None = None) -> str:
    """The compartment MJCF of ``site`` (:class:`twin.site.Site`) for the job at the man-way
    ``manway_id`` (None: the job's): see :func:`site_layout`. The testbed's is the
    committed ``compartment.xml`` but for its first line."""
    m = site.manway(manway_id)
    header = (f"<!-- Site {site.name!r} (twin.assets_gen.site_compartment_xml), job at man-way {m.id!r}, "
              f"C at y = {m.center_m[0]:g} m in S; sha256 {site.sha256[:12] or 'none'}. -->")
    return layout_xml(site_layout(site, manway_id), header)


def main() -> None:
    c.COMPARTMENT_XML.write_text(compartment_xml())
    print(f"wrote {c.COMPARTMENT_XML}")


if __name__ == "__main__":
    main()
