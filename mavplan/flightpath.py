"""The one geometry of a flown path, compiled: what the cost's penalty terms and ``check`` both judge.

A flown path is a polyline of points (``x, y, z_in, z_out``: the aircraft arrives at ``z_in``
and leaves at ``z_out``, e.g. after climbing in a loiter), each with what is done there: a
loiter radius, the turn radius and turn-start distance in force, a kind (takeoff, waypoint,
loiter, RTL, landing). :func:`evaluate_flight` follows it as ArduPlane flies it:

* the climb-out from home (on the ground) along the first leg at the climb gradient: it
  must stay above the take-off surface (:data:`TAKEOFF_SURFACE` of its distance from home
  above the ground, up to the clearance) beyond the first cell;
* all of it in the air: each turn radius and gradient is the one in force there, at the
  true airspeed of its altitude and over the ground in the wind (:mod:`mavplan.air`, filled
  in by the builders in :mod:`mavplan.flown`);
* every leg, whole, with its altitude linear between its ends;
* every turn: the fillet arc of the turn radius, or, where the autopilot starts the turn
  earlier (WP_RADIUS or an item's acceptance radius), the corner it cuts: the triangle from
  the switch point to as far down the next leg;
* where a loiter over home follows the takeoff, the way back to it from the climb-out's
  end: both turn circles there and the line back, at the takeoff altitude;
* every loiter circle (never tighter than the turn radius), and the circle RTL mode turns
  home on;
* a landing approach, whose clearance tapers with its height above touchdown and which is
  not judged over its last metres.

The ground under a point is the **highest of the four cells whose centres surround it**
(:func:`mavplan.terrain.dual_surface`). A leg or chord is judged *exactly* against it: every square between
four cell centres that it crosses is visited (a supercover walk), at the lowest altitude the
leg has in that square; a cut corner against every square the triangle touches. Arcs and
circles are chords a quarter of a cell long (sagitta under 0.15 m for a 49 m radius and
30 m cells). Danger zones: the 3D length of legs inside them, the chords of arcs and
circles, a corner's chord, and any zone lying inside a corner.

Per leg it reports what ``check`` prints and the cost needs (:data:`LEG_FIELDS`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

#: kinds of flown points
START, TAKEOFF, WAYPOINT, LOITER, CONTINUE, RTL, LANDING = 0, 1, 2, 3, 4, 5, 6
#: the deficit is judged in pieces of half a lag over this many lags from a leg's start (95 % made up), then whole
CATCH_UP_LAGS = 3.0
#: a turn needing this much room is a reversal (a hairpin: no room is enough)
REVERSAL_M = 1e6
#: the last metres of height of a landing approach, not judged against the DEM (SRTM-class
#: heights are good to about this much; the flare and the runway are the pilot's)
LANDING_FINAL_M = 15.0

#: columns of :func:`evaluate_flight`'s per-leg table
LEG_FIELDS = (
    "run_m",
    "gradient",
    "gradient_limit",
    "turn_needed_m",
    "turn_room_m",
    "shortfall_m",
    "short_clearance_m",
    "short_needed_m",
    "min_clearance_m",
    "lowest_x_m",
    "lowest_y_m",
    "zone_m",
    "off_dem",
    "under_m",
    "length_m",
)
N_FIELDS = len(LEG_FIELDS)
(
    RUN,
    GRADIENT,
    GRADIENT_LIMIT,
    TURN_NEEDED,
    TURN_ROOM,
    SHORTFALL,
    SHORT_CLEARANCE,
    SHORT_NEEDED,
    MIN_CLEARANCE,
    LOWEST_X,
    LOWEST_Y,
    ZONE,
    OFF_DEM,
    UNDER,
    LENGTH,
) = range(N_FIELDS)


class FlownPath(NamedTuple):
    """The flown path, as :func:`evaluate_flight` judges it: ``F`` points, one leg between each two.

    Built in one of two places: :func:`mavplan.flown.of_planned` (a planned path laid out as
    the mission it becomes; the cost and the seed) and :func:`mavplan.flown.of_mission` (a
    resolved mission from any tool; ``check`` and the figures). numba takes it as
    a tuple of arrays.
    """

    #: (F, 4): x, y, z_in, z_out (the altitude the aircraft arrives at and leaves at, e.g. after a loiter climb)
    pts: np.ndarray
    #: (F,): the loiter radius at each point (0: none)
    radius: np.ndarray
    #: (F,): the turn radius of the turn at each point
    turn_r: np.ndarray
    #: (F,): where the turn at each point starts ...
    accept: np.ndarray
    #: (F,): ... and whether that is the item's own acceptance radius (used in full)
    given: np.ndarray
    #: (F,): :data:`START` ... :data:`LANDING`
    kind: np.ndarray
    #: (F,): the steepest climb and descending line of the leg into each point (the first: the climb-out's;
    #: :func:`mavplan.air.climb_gradient`, :func:`mavplan.air.line_sink_gradient`)
    climb_g: np.ndarray
    sink_g: np.ndarray
    #: (3,): home: x, y and the ground's altitude there
    home: np.ndarray
    #: (F,): how far behind its line the autopilot flies a climb into each point, metres along the path
    #: (TECS_HDEM_TCONST at the ground speed, a tailwind's at worst, :func:`mavplan.air.climb_lag_m`): a
    #: climb of gradient g settles ``g * lag`` below its line (:func:`climb_deficits`)
    lag: np.ndarray


class Ground(NamedTuple):
    """The terrain as :func:`evaluate_flight` reads it (:func:`mavplan.flown.ground_of` builds it)."""

    #: the dual surface (the highest of the four cells around each square) and where it is known
    dual: np.ndarray
    known: np.ndarray
    #: (x0, y0, cell) of the grid
    grid: np.ndarray


# The one set of thresholds of the rules, for the cost's kernel and ``check`` alike: what
# floating point leaves over from an exact fit is not a violation. A margin asks more (the
# planner's objective); 0 judges as ``check`` does.
CLEARANCE_TOL_M = 1e-6
TURN_TOL_M = 1e-6
GRADIENT_TOL = 1e-9


@njit(cache=True, nogil=True)
def clearance_ok(shortfall_m: float) -> bool:
    """The leg never falls short of the clearance it needs (:data:`SHORTFALL`)."""
    return shortfall_m <= CLEARANCE_TOL_M


@njit(cache=True, nogil=True)
def turn_ok(needed_m: float, room_m: float, margin_m: float = 0.0) -> bool:
    """The turn at a leg's end fits in the room the leg leaves it, ``margin_m`` to spare."""
    return needed_m + margin_m <= room_m + TURN_TOL_M


@njit(cache=True, nogil=True)
def gradient_ok(gradient: float, limit: float, share: float = 0.0) -> bool:
    """The leg climbs or sinks no more steeply than its limit, less ``share`` of it."""
    return abs(gradient) <= limit * (1.0 - share) + GRADIENT_TOL


@njit(cache=True, nogil=True)
def climb_out_ok(margin_m: float) -> bool:
    """The climb-out stays above the take-off surface (:func:`climb_out_of`'s margin over it)."""
    return margin_m >= -CLEARANCE_TOL_M


#: the take-off surface: the height above the terrain the climb-out must keep grows by this
#: much per metre from home, up to the full clearance (see the README: "The take-off surface")
TAKEOFF_SURFACE = 0.10
#: the climb-out's first this many DEM cells from home are not judged: the launch and lift-off,
#: within metres of a ground no DEM cell resolves
TAKEOFF_RUN_CELLS = 2.0


@njit(cache=True, nogil=True)
def takeoff_run_m(top_z: float, home_z: float, climb_g: float) -> float:
    """How far NAV_TAKEOFF flies from home on the ground to ``top_z`` at the climb gradient."""
    return max(top_z - home_z, 0.0) / climb_g


@njit(cache=True, nogil=True)
def turn_room(ux, uy, vx, vy, radius, wp_radius):
    """Distance before a waypoint at which the aircraft leaves the polyline to turn from
    direction u to direction v (unit vectors): the fillet ``R tan(theta / 2)``, or ArduPlane's
    early turn ``WP_RADIUS * min(theta / 90 deg, 1)`` (AP_L1_Control::turn_distance) if larger."""
    cross = ux * vy - uy * vx
    dot = ux * vx + uy * vy
    theta = np.arctan2(abs(cross), dot)
    tan_half = abs(cross) / (1.0 + dot) if dot > -1.0 + 1e-12 else 1e7  # a hairpin: no room is enough
    return max(radius * tan_half, wp_radius * min(theta / (0.5 * np.pi), 1.0))


@njit(cache=True, nogil=True)
def zone_fraction(ax, ay, bx, by, zx, zy, radius):
    """Fraction of the horizontal segment a-b inside the circle (1 or 0 for a segment on the spot)."""
    dx, dy = bx - ax, by - ay
    fx, fy = ax - zx, ay - zy
    qa = dx * dx + dy * dy
    qc = fx * fx + fy * fy - radius * radius
    if qa <= 0.0:
        return 1.0 if qc < 0.0 else 0.0
    qb = 2.0 * (fx * dx + fy * dy)
    disc = qb * qb - 4.0 * qa * qc
    if disc <= 0.0:
        return 0.0
    root = np.sqrt(disc)
    t1 = min(max((-qb - root) / (2.0 * qa), 0.0), 1.0)
    t2 = min(max((-qb + root) / (2.0 * qa), 0.0), 1.0)
    return t2 - t1


@njit(cache=True, nogil=True)
def _zone_length(ax, ay, bx, by, length, zones):
    inside = 0.0
    for q in range(zones.shape[0]):
        inside += zone_fraction(ax, ay, bx, by, zones[q, 0], zones[q, 1], zones[q, 2] / 2.0) * length
    return inside


@njit(cache=True, nogil=True, inline="always")
def _square(m, i, j):
    rows, cols = m.shape
    return min(max(i, 0), rows - 1), min(max(j, 0), cols - 1)


@njit(cache=True, nogil=True)
def _judge(leg, ground, known, z, needed, x, y):
    """Fold one place (ground, its altitude, the clearance it needs) into a leg's row."""
    clearance = z - ground
    if clearance < leg[MIN_CLEARANCE]:
        leg[MIN_CLEARANCE] = clearance
        leg[LOWEST_X] = x
        leg[LOWEST_Y] = y
    short = needed - clearance
    if short > leg[SHORTFALL]:
        leg[SHORTFALL] = short
        leg[SHORT_CLEARANCE] = clearance
        leg[SHORT_NEEDED] = needed
    if not known:
        leg[OFF_DEM] = 1.0
    return not clearance_ok(short)


@njit(cache=True, nogil=True)
def walk_segment(leg, m, k, grid, ax, ay, az, bx, by, bz, clearance, taper_z, floor_h, taper_k=1.0):
    """Judge the straight segment a-b exactly against the dual surface ``m`` (known ``k``).

    ``grid`` is ``(x0, y0, cell)``. Every square the segment crosses is judged at the
    segment's lowest altitude there. With ``taper_z`` finite (a landing, the climb-out), the
    clearance needed is ``taper_k`` times the height above ``taper_z`` (at most ``clearance``),
    and the part lower than ``floor_h`` above it is not judged. Returns the length under the
    needed clearance.
    """
    x0, y0, cell = grid[0], grid[1], grid[2]
    c0, r0 = (ax - x0) / cell - 0.5, (y0 - ay) / cell - 0.5
    c1, r1 = (bx - x0) / cell - 0.5, (y0 - by) / cell - 0.5
    dc, dr, dz = c1 - c0, r1 - r0, bz - az
    length = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2 + dz * dz)
    tapered = taper_z > -1e300
    t_lo, t_hi = 0.0, 1.0
    if tapered:  # only where the segment is at least floor_h above touchdown
        h_a, h_b = az - taper_z, bz - taper_z
        if h_a < floor_h and h_b < floor_h:
            return 0.0
        if h_a < floor_h:
            t_lo = (floor_h - h_a) / (h_b - h_a)
        elif h_b < floor_h:
            t_hi = (floor_h - h_a) / (h_b - h_a)
    j = int(np.floor(c0)) + 1
    i = int(np.floor(r0)) + 1
    step_j = 1 if dc > 0 else -1
    step_i = 1 if dr > 0 else -1
    big = 1e300
    if dc != 0.0:
        next_c = np.floor(c0) + 1.0 if dc > 0 else np.floor(c0)
        t_max_c = (next_c - c0) / dc
        t_delta_c = 1.0 / abs(dc)
    else:
        t_max_c, t_delta_c = big, big
    if dr != 0.0:
        next_r = np.floor(r0) + 1.0 if dr > 0 else np.floor(r0)
        t_max_r = (next_r - r0) / dr
        t_delta_r = 1.0 / abs(dr)
    else:
        t_max_r, t_delta_r = big, big
    t = 0.0
    under = 0.0
    for _ in range(1_000_000):
        t_next = min(t_max_c, t_max_r, 1.0)
        lo, hi = max(t, t_lo), min(t_next, t_hi)
        if hi >= lo:
            si, sj = _square(m, i, j)
            ground = m[si, sj]
            z_lo, z_hi = az + dz * lo, az + dz * hi
            zmin = min(z_lo, z_hi)
            tm = lo if z_lo <= z_hi else hi
            needed = min(clearance, taper_k * (zmin - taper_z)) if tapered else clearance
            if _judge(leg, ground, k[si, sj], zmin, needed, ax + (bx - ax) * tm, ay + (by - ay) * tm):
                under += (hi - lo) * length
        if t_next >= 1.0:
            break
        if t_max_c < t_max_r:
            j += step_j
            t = t_max_c
            t_max_c += t_delta_c
        else:
            i += step_i
            t = t_max_r
            t_max_r += t_delta_r
    return under


@njit(cache=True, nogil=True)
def _on_grid(grid, shape, x, y):
    """Within the DEM grid (cell centres grown by half a cell): beyond it the DEM says nothing.

    ``shape`` is the dual surface's, one more than the grid's each way.
    """
    x0, y0, cell = grid[0], grid[1], grid[2]
    col, row = (x - x0) / cell - 0.5, (y0 - y) / cell - 0.5
    return -0.5 <= col <= shape[1] - 1.5 and -0.5 <= row <= shape[0] - 1.5


@njit(cache=True, nogil=True)
def _walk(leg, m, k, grid, ax, ay, az, bx, by, bz, clearance, taper_z, floor_h, taper_k=1.0):
    if not (_on_grid(grid, m.shape, ax, ay) and _on_grid(grid, m.shape, bx, by)):
        leg[OFF_DEM] = 1.0
    return walk_segment(leg, m, k, grid, ax, ay, az, bx, by, bz, clearance, taper_z, floor_h, taper_k)


@njit(cache=True, nogil=True)
def _arc(leg, m, k, grid, zones, cx, cy, r, ang0, sweep, z0, z1, clearance):
    """Judge an arc (centre, radius, start angle, signed sweep) as chords a quarter cell long."""
    step = grid[2] / 4.0
    n = max(int(np.ceil(r * abs(sweep) / step)), 2)
    under = 0.0
    px, py, pz = cx + r * np.cos(ang0), cy + r * np.sin(ang0), z0
    for s in range(1, n + 1):
        f = s / n
        ang = ang0 + sweep * f
        qx, qy, qz = cx + r * np.cos(ang), cy + r * np.sin(ang), z0 + (z1 - z0) * f
        under += _walk(leg, m, k, grid, px, py, pz, qx, qy, qz, clearance, -1e301, 0.0)
        leg[ZONE] += _zone_length(px, py, qx, qy, np.sqrt((qx - px) ** 2 + (qy - py) ** 2), zones)
        px, py, pz = qx, qy, qz
    return under


@njit(cache=True, nogil=True)
def _fillet(leg, m, k, grid, zones, ax, ay, az, wx, wy, wz, bx, by, bz, radius, clearance):
    """The fillet arc of ``radius`` tangent to legs a-w and w-b (skipped for a straight or reversing turn)."""
    ok, cx, cy, r, ang0, sweep, z0, z1 = fillet_arc(ax, ay, az, wx, wy, wz, bx, by, bz, radius)
    if not ok:
        return 0.0
    return _arc(leg, m, k, grid, zones, cx, cy, r, ang0, sweep, z0, z1, clearance)


@njit(cache=True, nogil=True)
def fillet_arc(ax, ay, az, wx, wy, wz, bx, by, bz, radius):
    """The fillet arc of ``radius`` tangent to legs a-w and w-b: ``(ok, cx, cy, r, ang0, sweep, z0, z1)``
    (not ok: a straight or reversing turn, which has none)."""
    ux, uy, vx, vy = wx - ax, wy - ay, bx - wx, by - wy
    nu, nv = np.sqrt(ux * ux + uy * uy), np.sqrt(vx * vx + vy * vy)
    if nu == 0.0 or nv == 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    ux, uy, vx, vy = ux / nu, uy / nu, vx / nv, vy / nv
    cross, dot = ux * vy - uy * vx, ux * vx + uy * vy
    theta = np.arctan2(abs(cross), dot)
    if theta < 1e-3 or theta > np.pi - 1e-3:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    d = min(radius * np.tan(theta / 2.0), nu, nv)  # a turn that does not fit: its ground is judged anyway
    px, py = wx - ux * d, wy - uy * d
    side = 1.0 if cross > 0.0 else -1.0
    cx = px - uy * side * (d / np.tan(theta / 2.0))
    cy = py + ux * side * (d / np.tan(theta / 2.0))
    r = np.sqrt((px - cx) ** 2 + (py - cy) ** 2)
    ang0 = np.arctan2(py - cy, px - cx)
    z0 = wz + (az - wz) * (d / nu)
    z1 = wz + (bz - wz) * (d / nv)
    return True, cx, cy, r, ang0, side * theta, z0, z1


@njit(cache=True, nogil=True, inline="always")
def _edge(px, py, qx, qy, x, y):
    return (qx - px) * (y - py) - (qy - py) * (x - px)


@njit(cache=True, nogil=True)
def _cut_corner(leg, m, k, grid, zones, ax, ay, az, wx, wy, wz, bx, by, bz, room, radius, clearance):
    """The corner an early turn cuts; False where the fillet starts at least as early (it is flown then).

    ArduPlane switches to the next leg ``room`` before the waypoint and converges on it: its
    path stays in the triangle (switch point, waypoint, the point ``room`` down the next
    leg). Every square the triangle touches is judged at the triangle's lowest altitude.
    """
    cut, p_x, p_y, q_x, q_y, z = corner_cut(ax, ay, az, wx, wy, wz, bx, by, bz, room, radius)
    if not cut:
        return False, 0.0
    x0, y0, cell = grid[0], grid[1], grid[2]
    # the triangle in cell-centre index units, and the squares (unit cells between centres) it touches
    tc = np.array([(p_x - x0) / cell - 0.5, (wx - x0) / cell - 0.5, (q_x - x0) / cell - 0.5])
    tr = np.array([(y0 - p_y) / cell - 0.5, (y0 - wy) / cell - 0.5, (y0 - q_y) / cell - 0.5])
    if not (
        _on_grid(grid, m.shape, p_x, p_y) and _on_grid(grid, m.shape, wx, wy) and _on_grid(grid, m.shape, q_x, q_y)
    ):
        leg[OFF_DEM] = 1.0
    orient = _edge(tc[0], tr[0], tc[1], tr[1], tc[2], tr[2])
    n_under, n_all = 0, 0
    for jj in range(int(np.floor(tc.min())), int(np.floor(tc.max())) + 1):
        for ii in range(int(np.floor(tr.min())), int(np.floor(tr.max())) + 1):
            # the unit square [jj, jj+1] x [ii, ii+1] against the triangle: separated by one of its edges?
            separated = False
            for e in range(3):
                px_, py_ = tc[e], tr[e]
                qx_, qy_ = tc[(e + 1) % 3], tr[(e + 1) % 3]
                best = -1e300
                for corner in range(4):
                    sx = jj + (corner & 1)
                    sy = ii + (corner >> 1)
                    best = max(best, _edge(px_, py_, qx_, qy_, sx, sy) * orient)
                if best < 0.0:
                    separated = True
                    break
            if separated:
                continue
            si, sj = _square(m, ii + 1, jj + 1)
            cxm = x0 + (jj + 1.0) * cell
            cym = y0 - (ii + 1.0) * cell
            n_all += 1
            if _judge(leg, m[si, sj], k[si, sj], z, clearance, cxm, cym):
                n_under += 1
    chord = np.sqrt((q_x - p_x) ** 2 + (q_y - p_y) ** 2)
    leg[ZONE] += _zone_length(p_x, p_y, q_x, q_y, chord, zones)
    for q in range(zones.shape[0]):  # a zone whose centre is in the triangle is entered by any path through it
        zx, zy = zones[q, 0], zones[q, 1]
        d1, d2, d3 = _edge(p_x, p_y, wx, wy, zx, zy), _edge(wx, wy, q_x, q_y, zx, zy), _edge(q_x, q_y, p_x, p_y, zx, zy)
        if (d1 >= 0 and d2 >= 0 and d3 >= 0) or (d1 <= 0 and d2 <= 0 and d3 <= 0):
            leg[ZONE] += zones[q, 2]
    return True, (chord * n_under / n_all if n_all else 0.0)


@njit(cache=True, nogil=True)
def corner_cut(ax, ay, az, wx, wy, wz, bx, by, bz, room, radius):
    """The triangle an early turn ``room`` before waypoint w stays in: ``(cut, px, py, qx, qy, z)``, from
    the switch point p to the point q as far down the next leg, at its lowest altitude ``z`` (not cut:
    the fillet starts at least as early, and is flown)."""
    ux, uy, vx, vy = wx - ax, wy - ay, bx - wx, by - wy
    nu, nv = np.sqrt(ux * ux + uy * uy), np.sqrt(vx * vx + vy * vy)
    if nu == 0.0 or nv == 0.0 or room <= 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0
    ux, uy, vx, vy = ux / nu, uy / nu, vx / nv, vy / nv
    theta = np.arctan2(abs(ux * vy - uy * vx), ux * vx + uy * vy)
    if theta < 1e-3 or theta > np.pi - 1e-3 or room <= radius * np.tan(theta / 2.0) + 1e-6:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0
    d_in, d_out = min(room, nu), min(room, nv)
    z = min(wz, wz + (az - wz) * d_in / nu, wz + (bz - wz) * d_out / nv)
    return True, wx - ux * d_in, wy - uy * d_in, wx + vx * d_out, wy + vy * d_out, z


@njit(cache=True, nogil=True)
def reset_leg(leg):
    """A leg's row before anything is judged on it: nothing short, nothing low, nothing inside."""
    for q in range(N_FIELDS):
        leg[q] = 0.0
    leg[SHORTFALL] = -1e300
    leg[MIN_CLEARANCE] = 1e300
    leg[SHORT_CLEARANCE] = 1e300


@njit(cache=True, nogil=True)
def back_to_home_loiter(leg, m, k, grid, zones, home, pts, run, loiter_r, turn_r, clearance):
    """Judge the way from the climb-out's end back to a loiter over home, at the takeoff altitude.

    NAV_TAKEOFF holds its course until the altitude is reached, ``run`` out from home; only then
    does the aircraft turn back for the loiter. The turn-around is judged as both circles of the
    turn radius tangent to the course there (the autopilot may turn either way), and the way
    back as straight lines to the circle from the course's end and from where either half
    turn ends (two turn radii to its side), all with the full clearance.
    """
    hx, hy = home[0], home[1]
    dx, dy = pts[1, 0] - pts[0, 0], pts[1, 1] - pts[0, 1]
    d = np.sqrt(dx * dx + dy * dy)
    if run <= loiter_r or d == 0.0:
        return 0.0  # the climb-out ends within the circle: the aircraft joins it from there
    ux, uy = dx / d, dy / d
    ex, ey, z = hx + ux * run, hy + uy * run, pts[0, 2]
    cx, cy = pts[0, 0], pts[0, 1]
    if not (_on_grid(grid, m.shape, ex - 2 * turn_r, ey - 2 * turn_r) and _on_grid(grid, m.shape, ex + 2 * turn_r,
                                                                                  ey + 2 * turn_r)):  # fmt: skip
        leg[OFF_DEM] = 1.0
        return 0.0
    under = 0.0
    for side in (-1.0, 1.0):
        under += _arc(leg, m, k, grid, zones, ex - side * uy * turn_r, ey + side * ux * turn_r, turn_r, 0.0,
                      2.0 * np.pi, z, z, clearance)  # fmt: skip
    for side in (0.0, -2.0, 2.0):  # from the course's end, and from the end of either half turn
        sx, sy = ex - side * uy * turn_r, ey + side * ux * turn_r
        back = np.sqrt((sx - cx) ** 2 + (sy - cy) ** 2)
        if back <= loiter_r:
            continue
        bx, by = cx + (sx - cx) * loiter_r / back, cy + (sy - cy) * loiter_r / back
        under += _walk(leg, m, k, grid, sx, sy, z, bx, by, z, clearance, -1e301, 0.0)
        leg[ZONE] += _zone_length(sx, sy, bx, by, back - loiter_r, zones)
    return under


@njit(cache=True, nogil=True)
def climb_out_end(flown):
    """Where the climb-out levels off, ``(x, y)``, and its run from home (0: there is none).

    NAV_TAKEOFF heads from home along the first leg's course; before a loiter over home it
    climbs on past the first waypoint's position until its altitude, otherwise it ends there
    if that is nearer."""
    pts, home = flown.pts, flown.home
    run = takeoff_run_m(pts[0, 2], home[2], flown.climb_g[0])
    dx, dy = pts[1, 0] - pts[0, 0], pts[1, 1] - pts[0, 1]
    d = np.sqrt(dx * dx + dy * dy)
    if run <= 0.0 or d <= 0.0:
        return home[0], home[1], 0.0
    f = run / d if flown.radius[0] > 0.0 else min(run / d, 1.0)
    return pts[0, 0] + dx * f, pts[0, 1] + dy * f, run


@njit(cache=True, nogil=True)
def climb_out_of(flown, ground, clearance):
    """Judge a flown path's climb-out (from home on the ground to where NAV_TAKEOFF levels off)
    against the take-off surface: it must keep :data:`TAKEOFF_SURFACE` times its distance from
    home above the dual surface, up to the full ``clearance``. Its first cell (the ground run
    and lift-off) is not judged. Returns its row (:data:`LEG_FIELDS`); ``-row[SHORTFALL]`` is
    its margin over the surface."""
    row = np.zeros(N_FIELDS)
    reset_leg(row)
    home = flown.home
    ex, ey, run = climb_out_end(flown)
    cell = ground.grid[2] * TAKEOFF_RUN_CELLS
    if run <= cell:
        return row
    g = flown.climb_g[0]
    out = np.sqrt((ex - home[0]) ** 2 + (ey - home[1]) ** 2)  # (less than the run where a waypoint is nearer)
    z_end = min(flown.pts[0, 2], home[2] + g * out)  # at the climb gradient all the way
    row[RUN] = run
    row[LENGTH] = np.sqrt(out * out + (z_end - home[2]) ** 2)
    row[UNDER] = _walk(row, ground.dual, ground.known, ground.grid, home[0], home[1], home[2], ex, ey,
                       z_end, clearance, home[2], g * cell, TAKEOFF_SURFACE / g)  # fmt: skip
    return row


@njit(cache=True, nogil=True)
def way_back_of(leg, flown, ground, zones, clearance, loiter_r):
    """The way back from a flown path's climb-out to a loiter of ``loiter_r`` over home
    (:func:`back_to_home_loiter`, never tighter than the turn radius); returns the length short."""
    pts, home, turn_r = flown.pts, flown.home, flown.turn_r[0]
    run = takeoff_run_m(pts[0, 2], home[2], flown.climb_g[0])
    return back_to_home_loiter(leg, ground.dual, ground.known, ground.grid, zones, home, pts, run,
                               max(loiter_r, turn_r), turn_r, clearance)  # fmt: skip


@njit(cache=True, nogil=True)
def turn_rooms(flight):
    """Where each turn of a flown path starts, and the circles flown: ``(lead, rooms, radii)``.

    ``lead``: the climb-out's run along the first leg (the first leg begins there, unless a
    loiter over home climbs on first: then it leaves the loiter and is flown whole);
    ``rooms[j]``: how far before point j the turn there starts (the fillet, ArduPlane's early
    turn, or the item's own acceptance radius); ``radii[j]``: the circle flown at j (a loiter's,
    or the turn radius where RTL mode turns for home on a circle), 0 where none.
    """
    pts, radius, turn_r, kind = flight.pts, flight.radius, flight.turn_r, flight.kind
    f = pts.shape[0]
    radii = radius.copy()
    takeoff_run = 0.0
    if f >= 2 and (kind[0] == TAKEOFF or kind[0] == START):
        takeoff_run = takeoff_run_m(pts[0, 2], flight.home[2], flight.climb_g[0])
    lead = takeoff_run if radius[0] <= 0.0 else 0.0
    rooms = np.zeros(f)
    rooms[0] = lead
    for j in range(1, f - 1):
        ux, uy = pts[j, 0] - pts[j - 1, 0], pts[j, 1] - pts[j - 1, 1]
        vx, vy = pts[j + 1, 0] - pts[j, 0], pts[j + 1, 1] - pts[j, 1]
        nu, nv = np.sqrt(ux * ux + uy * uy), np.sqrt(vx * vx + vy * vy)
        if nu == 0.0 or nv == 0.0 or kind[j] == LANDING or radii[j] > 0.0:
            continue  # a loiter turns on its circle (judged below), whatever the legs' directions
        if kind[j + 1] == RTL:  # RTL mode turns for home on a circle: judged as one, below
            radii[j] = turn_r[j]
            continue
        ux, uy, vx, vy = ux / nu, uy / nu, vx / nv, vy / nv
        if flight.given[j]:
            rooms[j] = max(turn_room(ux, uy, vx, vy, turn_r[j], 0.0), flight.accept[j])
        else:
            rooms[j] = turn_room(ux, uy, vx, vy, turn_r[j], flight.accept[j])
    return lead, rooms, radii


@njit(cache=True, nogil=True)
def deficit_after(c0, target, lag, s):
    """How far below its line the aircraft is ``s`` along a leg it entered ``c0`` below, whose own climb
    it flies ``target`` below (a first-order lag over the distance ``lag``: TECS's height demand)."""
    if lag <= 0.0:
        return target
    return target + (c0 - target) * np.exp(-s / lag)


@njit(cache=True, nogil=True)
def climb_target(flight, j, lead):
    """The deficit a climb on leg j (point j to j + 1) settles to: ``gradient * lag`` (0 unless it climbs)."""
    pts = flight.pts
    run = np.sqrt((pts[j + 1, 0] - pts[j, 0]) ** 2 + (pts[j + 1, 1] - pts[j, 1]) ** 2)
    flown = max(run - (lead if j == 0 else 0.0), 0.0)
    dz = pts[j + 1, 2] - pts[j, 3]
    if dz <= 0.0 or flown <= 0.0:
        return 0.0
    return min(dz / flown * flight.lag[j + 1], dz)


@njit(cache=True, nogil=True)
def climb_deficits(flight, lead):
    """How far below its line the aircraft arrives at each point: each climb is flown TECS_HDEM_TCONST
    behind (:func:`deficit_after`, from the deficit it was entered with towards :func:`climb_target`),
    and made up on level legs and descents; a loiter's circle gives it the time to catch up: the leg
    after it starts level with its line (:func:`leaving_deficit`). (The circle itself is judged at its
    altitude: the deficit it is entered with is made up on it, README "The model against the flight".)
    ``lead``: the first leg's climb-out (the takeoff's own climb, at full throttle, starts from 0)."""
    pts = flight.pts
    f = pts.shape[0]
    out = np.zeros(f)
    for j in range(f - 1):
        run = np.sqrt((pts[j + 1, 0] - pts[j, 0]) ** 2 + (pts[j + 1, 1] - pts[j, 1]) ** 2)
        flown = max(run - (lead if j == 0 else 0.0), 0.0)
        out[j + 1] = deficit_after(leaving_deficit(flight, out, j), climb_target(flight, j, lead), flight.lag[j + 1],
                                   flown)  # fmt: skip
    return out


@njit(cache=True, nogil=True)
def leaving_deficit(flight, behind, j):
    """How far below its line the aircraft leaves point j: as it arrived (``behind[j]``), or, after a loiter
    there, on its line."""
    return 0.0 if flight.radius[j] > 0.0 else behind[j]


@njit(cache=True, nogil=True)
def evaluate_flight(flight, ground, clearance, zones, legs):
    """Judge a flown path (:class:`FlownPath`) over the ground (:class:`Ground`); fills ``legs``
    (one row per leg, :data:`LEG_FIELDS`) and returns the climb-out's row (:func:`climb_out_of`;
    nothing judged where there is none).

    ``clearance``: the height above the ground every point needs; ``zones`` ``(Z, 3)``:
    x, y, diameter of the danger zones.
    """
    pts, radius, turn_r, kind = flight.pts, flight.radius, flight.turn_r, flight.kind
    climb_g, sink_g = flight.climb_g, flight.sink_g
    m, k, grid = ground.dual, ground.known, ground.grid
    f = pts.shape[0]
    nl = f - 1
    for j in range(nl):
        reset_leg(legs[j])
    if nl >= 1 and (kind[0] == TAKEOFF or kind[0] == START):
        climb_out = climb_out_of(flight, ground, clearance)
    else:
        climb_out = np.zeros(N_FIELDS)
        reset_leg(climb_out)
    lead, rooms, radii = turn_rooms(flight)
    behind = climb_deficits(flight, lead)
    for j in range(nl):
        leg = legs[j]
        ax, ay, az = pts[j, 0], pts[j, 1], pts[j, 3]
        bx, by, bz = pts[j + 1, 0], pts[j + 1, 1], pts[j + 1, 2]
        run = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
        leg[RUN] = run
        leg[LENGTH] = np.sqrt(run * run + (bz - az) ** 2)
        flown = max(run - (lead if j == 0 else 0.0), 0.0)
        dz = bz - az
        if flown > 0.0:
            leg[GRADIENT] = dz / flown
        elif dz != 0.0:
            leg[GRADIENT] = 1e300 if dz > 0 else -1e300
        leg[GRADIENT_LIMIT] = climb_g[j + 1] if dz > 0 else sink_g[j + 1]
        leg[TURN_NEEDED] = rooms[j + 1]
        leg[TURN_ROOM] = run - rooms[j]
        leg[ZONE] = _zone_length(ax, ay, bx, by, leg[LENGTH], zones)
        sx, sy = ax, ay
        if j == 0 and lead > 0.0 and run > 0.0:  # flown from where the climb-out ends
            fr = min(lead / run, 1.0)
            sx, sy = ax + (bx - ax) * fr, ay + (by - ay) * fr
        if kind[j + 1] == LANDING:
            leg[UNDER] += _walk(leg, m, k, grid, sx, sy, az, bx, by, bz, clearance, bz, LANDING_FINAL_M)
            continue
        # flown behind its line: from the deficit carried in towards this leg's own (a climb's), in pieces
        c0, target, lag = leaving_deficit(flight, behind, j), climb_target(flight, j, lead), flight.lag[j + 1]
        pos = 0.0
        while pos < flown:
            step = flown - pos if pos >= CATCH_UP_LAGS * lag or lag <= 0.0 else min(0.5 * lag, flown - pos)
            lower = max(deficit_after(c0, target, lag, pos), deficit_after(c0, target, lag, pos + step))
            f0, f1 = pos / flown, (pos + step) / flown
            leg[UNDER] += _walk(leg, m, k, grid, sx + (bx - sx) * f0, sy + (by - sy) * f0, az + (bz - az) * f0 - lower,
                                sx + (bx - sx) * f1, sy + (by - sy) * f1, az + (bz - az) * f1 - lower, clearance,
                                -1e301, 0.0)  # fmt: skip
            pos += step
        if flown <= 0.0:
            leg[UNDER] += _walk(leg, m, k, grid, sx, sy, az - c0, bx, by, bz - c0, clearance, -1e301, 0.0)
    for j in range(1, f - 1):  # each turn: the corner an early turn cuts, else the fillet arc
        leg = legs[j - 1]
        ax, ay, az = pts[j - 1, 0], pts[j - 1, 1], pts[j - 1, 3]
        wx, wy, wz = pts[j, 0], pts[j, 1], min(pts[j, 2], pts[j, 3]) - behind[j]  # a climb's lag into the turn
        bx, by, bz = pts[j + 1, 0], pts[j + 1, 1], pts[j + 1, 2]
        cut, under = _cut_corner(leg, m, k, grid, zones, ax, ay, az, wx, wy, wz, bx, by, bz, rooms[j], turn_r[j],
                                 clearance)  # fmt: skip
        if not cut:
            under = _fillet(leg, m, k, grid, zones, ax, ay, az, wx, wy, wz, bx, by, bz, turn_r[j], clearance)
        leg[UNDER] += under
    if radius[0] > 0.0 and nl >= 1 and (kind[0] == TAKEOFF or kind[0] == START):
        legs[0, UNDER] += way_back_of(legs[0], flight, ground, zones, clearance, radius[0])
    for j in range(f):  # the loiter circles, never tighter than the turn radius
        if radii[j] <= 0.0 or nl == 0:
            continue
        leg = legs[j - 1] if j else legs[0]
        r = max(radii[j], turn_r[j])
        cx, cy, cz = pts[j, 0], pts[j, 1], min(pts[j, 2], pts[j, 3])
        if not (_on_grid(grid, m.shape, cx - r, cy - r) and _on_grid(grid, m.shape, cx + r, cy + r)):
            leg[OFF_DEM] = 1.0  # no need to judge a circle that leaves the grid
            continue
        leg[UNDER] += _arc(leg, m, k, grid, zones, cx, cy, r, 0.0, 2.0 * np.pi, cz, cz, clearance)
    return climb_out
