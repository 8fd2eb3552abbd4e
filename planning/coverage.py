"""What the committed passage policy covers: the site geometries it was trained or measured on.

The policy (planning/policies/) was trained on the testbed: the man-way 1.15 m high in a
0.10 m wall, the attach target at the testbed's seat (its region: +-40 mm in the seat plane,
0-40 mm backed off, :mod:`planning.passage`), and the task plans to that seat
(:data:`planning.passage.TARGET_SITE_C`, from :mod:`twin.constants`). Measured beyond its
training (issue #25): it still passes Ø0.40-0.50 m man-ways and a wall 5 mm thicker (30 of
30 each). A site's job is covered when its man-way and seat, in the job's frame C, are
inside that envelope; the rest of the site (a second man-way, a divider, the stands, the
chambers' size) enters the twin and every collision check, not the policy's inputs.
:func:`uncovered` says, dimension by dimension, what is outside.
"""

from __future__ import annotations

import numpy as np

from manway.twin import constants as c

DIAMETER_M = (0.40, 0.50)  # measured: 30 of 30 passages at each end
WALL_THICKNESS_M = (0.10, 0.105)  # trained at 0.10; measured 5 mm thicker
MANWAY_Z_M = (float(c.MANWAY_CENTER_C[2]) - 0.001, float(c.MANWAY_CENTER_C[2]) + 0.001)  # trained at 1.15 only
# the task plans to the testbed's seat (twin.constants): a seat elsewhere is not this policy's
SEAT_POSITION_TOL_M = 0.001
SEAT_ANGLE_TOL_DEG = 0.1


def uncovered(site, manway_id: str | None = None) -> list[str]:
    """Each dimension of ``site``'s job (the man-way ``manway_id``, None: the job's, and its
    nozzle's first seat, or the job's seat) outside what the committed policy covers, in
    words with the value and the envelope; empty when it is covered."""
    m = site.manway(manway_id)
    k = site.job.seat if m.id == site.job.manway else 0
    seat = m.nozzle.seats[k]
    out = []
    if not DIAMETER_M[0] <= m.diameter_m <= DIAMETER_M[1]:
        out.append(f"man-way {m.id!r} diameter {m.diameter_m:g} m is outside {DIAMETER_M[0]:g}-{DIAMETER_M[1]:g} m")
    if not WALL_THICKNESS_M[0] - 1e-9 <= m.wall_thickness_m <= WALL_THICKNESS_M[1] + 1e-9:
        out.append(f"man-way {m.id!r} wall {m.wall_thickness_m:g} m is outside "
                   f"{WALL_THICKNESS_M[0]:g}-{WALL_THICKNESS_M[1]:g} m")
    z = float(m.center_m[1])
    if not MANWAY_Z_M[0] <= z <= MANWAY_Z_M[1]:
        out.append(f"man-way {m.id!r} centre {z:g} m high; the policy knows {c.MANWAY_CENTER_C[2]:g} m only")
    rel = np.array(seat.face_center_m) - [0.0, m.center_m[0], 0.0]
    off = float(np.linalg.norm(rel - c.SEAT_FACE_CENTER_C))
    if off > SEAT_POSITION_TOL_M:
        out.append(f"seat {k} of man-way {m.id!r} at {np.round(rel, 4).tolist()} m in C is {off * 1000:.0f} mm "
                   f"from the testbed's {np.round(c.SEAT_FACE_CENTER_C, 4).tolist()} (the task plans to that seat)")
    if abs(seat.tilt_deg - c.SEAT_TILT_DEG) > SEAT_ANGLE_TOL_DEG or abs(seat.yaw_deg) > SEAT_ANGLE_TOL_DEG:
        out.append(f"seat {k} of man-way {m.id!r} tilted {seat.tilt_deg:g} deg, turned {seat.yaw_deg:g} deg; the "
                   f"policy knows {c.SEAT_TILT_DEG:g} and 0 deg")
    if tuple(site.segments.size_m) != tuple(c.DAM_SIZE_M):
        out.append(f"segment {list(site.segments.size_m)} m; the policy carries {list(c.DAM_SIZE_M)} m")
    return out
