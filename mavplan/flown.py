"""The flown path's one value, and the only two places it is built.

:class:`~mavplan.flightpath.FlownPath` is what :func:`mavplan.flightpath.evaluate_flight`
judges: the climb-out from home, the legs, the turns and the loiters with their altitudes.
It is built

* from a **planned path** (start, waypoints, goal) by :func:`of_planned`, laid out as the
  mission :func:`mavplan.mission.build_mission` writes (the takeoff over home, a loiter climb
  there if the path starts higher, the goal's loiter, RTL or landing). The cost's kernel runs
  the same compiled :func:`lay_out` for every particle, and the seed probes its climb-outs
  with it;
* from a **resolved mission** (any tool's, :func:`mavplan.flight.resolve_mission`) by
  :func:`of_mission`, which ``check`` judges and the figures draw (the map writers draw the
  resolved points themselves: they need no terrain).

:func:`ground_of` gives the terrain as the geometry reads it, :func:`judge` one flown path's
per-leg table, and :func:`climb_out_line` the climb-out the figures draw.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from . import air
from . import flightpath as fp
from .flightpath import FlownPath, Ground
from .vehicle import VehicleLimits

#: what :func:`lay_out` needs of the problem, by index (:func:`flight_config` fills it)
CFG = (
    "home_x",
    "home_y",
    "home_z",
    "takeoff_z",
    "start_loiter_r",
    "goal_loiter_z",
    "goal_loiter_r",
    "end",
    "rtl_z",
    "rtl_r",
    "land_z",
    "wp_radius",
    "eas",
    "rtl_current",
)
(
    HOME_X,
    HOME_Y,
    HOME_Z,
    TAKEOFF_Z,
    START_LOITER_R,
    GOAL_LOITER_Z,
    GOAL_LOITER_R,
    END,
    RTL_Z,
    RTL_R,
    LAND_Z,
    WP_RADIUS,
    EAS,
    RTL_CURRENT,
) = range(len(CFG))
#: the air (:data:`mavplan.air.AIR_FIELDS`) follows the fields above in the configuration
AIR0 = len(CFG)
END_LOITER, END_RTL, END_LAND = 0, 1, 2

#: the kinds of a resolved mission's points, as the geometry numbers them
KINDS = {
    "start": fp.START,
    "takeoff": fp.TAKEOFF,
    "wp": fp.WAYPOINT,
    "loiter": fp.LOITER,
    "continue": fp.CONTINUE,
    "rtl": fp.RTL,
    "landing": fp.LANDING,
}


def flight_config(problem, takeoff_z: float | None = None) -> np.ndarray:
    """What :func:`lay_out` needs to lay a planned path out as the mission flown (``takeoff_z``:
    another NAV_TAKEOFF altitude than the problem's, for the seed's probes)."""
    lim = problem.limits
    vec = lim.air_vector()
    cfg = np.zeros(AIR0 + len(vec))
    cfg[AIR0:] = vec
    cfg[HOME_X], cfg[HOME_Y] = problem.start_m[0], problem.start_m[1]
    cfg[HOME_Z] = problem.home_alt_m
    cfg[TAKEOFF_Z] = problem.takeoff_alt_m if takeoff_z is None else takeoff_z
    cfg[START_LOITER_R] = cfg[GOAL_LOITER_R] = lim.loiter_radius_m
    cfg[GOAL_LOITER_Z] = problem.goal_loiter_alt_m
    cfg[END] = {"loiter": END_LOITER, "rtl": END_RTL, "land": END_LAND}[problem.end]
    cfg[RTL_Z] = problem.home_alt_m + lim.rtl_altitude_m
    cfg[RTL_CURRENT] = float(lim.rtl_at_current_altitude)
    cfg[RTL_R] = lim.rtl_radius_m or lim.loiter_radius_m
    cfg[LAND_Z] = float(problem.terrain.height_at(problem.goal_m[0], problem.goal_m[1]))
    cfg[WP_RADIUS] = lim.wp_radius_m
    cfg[EAS] = lim.airspeed_mps
    return cfg


@njit(cache=True, nogil=True)
def fill_air(pts, eas_turn, eas_leg, air_vec, turn_r, climb_g, sink_g, lag):
    """The turn radius at each point and the steepest climb and descending line of the leg into it
    (:func:`mavplan.air.climb_gradient`, :func:`mavplan.air.line_sink_gradient`), in the air
    (:mod:`mavplan.air`): each at the true airspeed of the highest altitude there, the
    gradients over the ground along the leg's course. The first point's gradients are the
    climb-out's: from home along the first leg, up to the takeoff altitude.

    ``eas_turn[j]`` / ``eas_leg[j]``: the airspeed in the turn at point ``j`` and on the leg into
    it (an array of one: the same everywhere). ``lag[j]``: how far behind its line the climb into
    it is flown (:func:`mavplan.air.climb_lag_m`: TECS_HDEM_TCONST at the TAS plus the wind).
    """
    f = pts.shape[0]
    for j in range(f):
        e_turn = eas_turn[min(j, eas_turn.shape[0] - 1)]
        e_leg = eas_leg[min(j, eas_leg.shape[0] - 1)]
        turn_r[j] = air.turn_radius(air_vec, e_turn, max(pts[j, 2], pts[j, 3]))
        a = 0 if j == 0 else j - 1
        b = 1 if j == 0 else j
        h = pts[0, 2] if j == 0 else max(pts[a, 3], pts[b, 2])
        ux, uy = 0.0, 0.0
        if b < f:
            dx, dy = pts[b, 0] - pts[a, 0], pts[b, 1] - pts[a, 1]
            d = np.sqrt(dx * dx + dy * dy)
            if d > 0.0:
                ux, uy = dx / d, dy / d
        climb_g[j] = air.climb_gradient(air_vec, e_leg, h, ux, uy)
        sink_g[j] = air.line_sink_gradient(air_vec, e_leg, h, ux, uy)
        lag[j] = air.climb_lag_m(air_vec, e_leg, h)


@njit(cache=True, nogil=True)
def new_flight(cfg, f_max):
    """Room for the flown path of a planned path of up to ``f_max - 1`` points, with what every
    point of it shares (WP_RADIUS, home) filled in."""
    return FlownPath(
        np.zeros((f_max, 4)),
        np.zeros(f_max),
        np.zeros(f_max),
        np.full(f_max, cfg[WP_RADIUS]),
        np.zeros(f_max, np.bool_),
        np.zeros(f_max, np.int64),
        np.zeros(f_max),
        np.zeros(f_max),
        np.array([cfg[HOME_X], cfg[HOME_Y], cfg[HOME_Z]]),
        np.zeros(f_max),
    )


@njit(cache=True, nogil=True)
def lay_out(path, cfg, room):
    """The flown path of a planned path (start, waypoints, goal) in ``room`` (:func:`new_flight`):
    the mission ``build_mission`` writes. No allocation: the cost's kernel calls it per particle.

    The start is the takeoff over home (climbing on in a loiter to the path's first
    altitude if that is higher); the goal ends in its loiter, or the RTL or the landing follows.
    """
    pts, radius, kind = room.pts, room.radius, room.kind
    mm = path.shape[0]
    for j in range(mm):
        pts[j, 0], pts[j, 1] = path[j, 0], path[j, 1]
        pts[j, 2] = pts[j, 3] = path[j, 2]
        radius[j] = 0.0
        kind[j] = fp.WAYPOINT
    kind[0] = fp.TAKEOFF
    pts[0, 2] = cfg[TAKEOFF_Z]
    if path[0, 2] > cfg[TAKEOFF_Z] + 1e-6:  # a loiter climb over home before the first leg
        radius[0] = cfg[START_LOITER_R]
    end = int(cfg[END])
    g = mm - 1
    if end == END_LOITER:
        kind[g] = fp.LOITER
        radius[g] = cfg[GOAL_LOITER_R]
        pts[g, 3] = cfg[GOAL_LOITER_Z]
    elif end == END_RTL:
        z = path[g, 2] if cfg[RTL_CURRENT] > 0 else cfg[RTL_Z]
        pts[mm, 0], pts[mm, 1], pts[mm, 2], pts[mm, 3] = cfg[HOME_X], cfg[HOME_Y], z, z
        radius[mm] = cfg[RTL_R]
        kind[mm] = fp.RTL
    else:
        z = cfg[LAND_Z]
        pts[mm, 0], pts[mm, 1], pts[mm, 2], pts[mm, 3] = path[g, 0], path[g, 1], z, z
        radius[mm] = 0.0
        kind[mm] = fp.LANDING
    f = mm + (0 if end == END_LOITER else 1)
    eas = cfg[EAS : EAS + 1]
    fill_air(pts[:f], eas, eas, cfg[AIR0:], room.turn_r[:f], room.climb_g[:f], room.sink_g[:f], room.lag[:f])
    return FlownPath(
        pts[:f], radius[:f], room.turn_r[:f], room.accept[:f], room.given[:f], kind[:f], room.climb_g[:f],
        room.sink_g[:f], room.home, room.lag[:f],
    )  # fmt: skip


def of_planned(path_m: np.ndarray, cfg: np.ndarray) -> FlownPath:
    """The flown path of one planned path ``(M, 3)`` (``cfg``: :func:`flight_config`)."""
    path_m = np.ascontiguousarray(path_m, dtype=np.float64)
    return lay_out(path_m, cfg, new_flight(cfg, len(path_m) + 1))


@dataclass(frozen=True)
class MissionFlight:
    """A resolved mission's flown path, and the mission point each of its points stands for."""

    #: None when the mission has no leg to fly
    path: FlownPath | None
    #: the point each flown point stands for (the last one merged into it), and its kind's name
    at: list
    kinds: list[str]
    #: the mission has no NAV_TAKEOFF: its first leg is flown (and judged) as the climb-out
    no_takeoff: bool


def of_mission(points: Sequence, frame) -> MissionFlight:
    """The flown path of a resolved mission (``points``: :attr:`mavplan.flight.FlownMission.points`,
    home first), in the local ``frame``.

    It starts at the takeoff over home. A point that repeats the previous position is merged
    into it: a loiter there (or the RTL's circle at home) changes the altitude on its circle,
    so the aircraft arrives at the first altitude (``z_in``) and leaves at the last
    (``z_out``); a plain waypoint there is reached at once and changes nothing.
    """
    xy = [frame.to_local(p.lat_deg, p.lon_deg) for p in points]
    home_m = np.array([float(xy[0][0]), float(xy[0][1]), points[0].alt_m])
    flown: list[np.ndarray] = []  # [x, y, z_in, z_out]
    at: list = []
    kinds, radii = [], []
    no_takeoff = False
    for (x, y), p in zip(xy[1:], points[1:]):
        x, y = float(x), float(y)
        if not flown and p.kind != "takeoff":  # no NAV_TAKEOFF: the first leg is climbed as a climb-out
            flown.append(np.array([home_m[0], home_m[1], p.alt_m, p.alt_m]))
            at.append(points[0])
            kinds.append("start")
            radii.append(0.0)
            no_takeoff = True
        if flown and np.allclose(flown[-1][:2], (x, y), atol=0.01) and p.kind != "landing":
            if p.radius_m > 0:
                flown[-1][3] = p.alt_m
            at[-1] = p
            if kinds[-1] not in ("takeoff", "start") and p.kind != "wp":
                kinds[-1] = p.kind
            radii[-1] = max(radii[-1], p.radius_m)
            continue
        flown.append(np.array([x, y, p.alt_m, p.alt_m]))
        at.append(p)
        kinds.append(p.kind)
        radii.append(p.radius_m)
    n = len(flown)
    if n < 2:
        return MissionFlight(None, at, kinds, no_takeoff)
    lims = [p.limits for p in at]
    eas_leg = np.array([lim.airspeed_mps for lim in lims], float)
    # a turn is flown partly before a speed change listed at the next waypoint takes hold
    eas_turn = np.maximum(eas_leg, np.append(eas_leg[1:], eas_leg[-1]))
    pts = np.ascontiguousarray(np.array(flown, float))
    turn_r, climb_g, sink_g, lag = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    air_vec = points[0].limits.air_vector()
    fill_air(pts, eas_turn, eas_leg, air_vec, turn_r, climb_g, sink_g, lag)
    for j in range(1, n):  # NAV_CONTINUE_AND_CHANGE_ALT sinks at once (no line to follow): placed, and judged, at
        if kinds[j] == "continue":  # the steepest it comes down (flight._continue)
            sink_g[j] = _steepest_sink_into(air_vec, eas_leg[j], pts, j)
    path = FlownPath(
        pts,
        np.array(radii, float),
        turn_r,
        np.array([p.accept_m for p in at], float),
        np.array([p.accept_given for p in at], bool),
        np.array([KINDS[kd] for kd in kinds], np.int64),
        climb_g,
        sink_g,
        home_m,
        lag,
    )
    return MissionFlight(path, at, kinds, no_takeoff)


def ground_of(terrain) -> Ground:
    """The terrain (a :class:`~mavplan.terrain.TerrainGrid`) as the geometry reads it."""
    dual, known = terrain.dual
    return Ground(dual, known, terrain.grid)


def judge(flown: FlownPath, ground: Ground, clearance_m: float, zones_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`mavplan.flightpath.evaluate_flight` of one flown path: its per-leg table
    (:data:`~mavplan.flightpath.LEG_FIELDS`) and the climb-out's row."""
    table = np.zeros((max(len(flown.pts) - 1, 0), fp.N_FIELDS))
    zones = np.ascontiguousarray(zones_m, dtype=np.float64).reshape(-1, 3)
    climb_out = fp.evaluate_flight(flown, ground, float(clearance_m), zones, table)
    return table, climb_out


def climb_out_line(flown: FlownPath) -> np.ndarray | None:
    """The climb-out as :func:`mavplan.flightpath.climb_out_of` judges it, ``(2, 3)``: from home
    on the ground to where NAV_TAKEOFF levels off (None: there is none)."""
    if len(flown.pts) < 2 or flown.kind[0] not in (fp.TAKEOFF, fp.START):
        return None
    ex, ey, run = fp.climb_out_end(flown)
    if run <= 0.0:
        return None
    home = flown.home
    return np.array([[home[0], home[1], home[2]], [ex, ey, flown.pts[0, 2]]])


#: ArduPlane in AUTO climbs to a waypoint at once, not along the leg, from no higher than this above home
AT_ONCE_HEIGHT_M = 20.0


def above_line(flown: FlownPath, lead: float, limits: VehicleLimits | None = None):
    """How far above its line the aircraft may be: ``(ahead, targets, at_once)``, per point and leg.

    ``ahead[j]``: how far above its line it arrives at point j (negative: below), each leg flown
    TECS_HDEM_TCONST behind its height demand (:func:`~mavplan.flightpath.deficit_after`, towards
    ``targets[j]``, the leg's gradient times the lag: a descent settles above its line as a climb
    settles below); after a loiter it leaves on its line. ``at_once[j]``: the steepest climb of a leg
    ArduPlane climbs at once (it starts within :data:`AT_ONCE_HEIGHT_M` of home's height, below its
    end, or it is RTL's: TECS_CLMB_MAX at the slowest ground speed), else 0; such a leg ends at its
    altitude. (The written altitude at the leg's start stands for the aircraft's, which a climb's
    lag may hold lower: a leg the model takes along its line may then be climbed at once, above it.)"""
    pts = flown.pts
    f = len(pts)
    ahead, targets, at_once = np.zeros(f), np.zeros(max(f - 1, 0)), np.zeros(max(f - 1, 0))
    for j in range(f - 1):
        run = np.hypot(pts[j + 1, 0] - pts[j, 0], pts[j + 1, 1] - pts[j, 1])
        flown_m = max(run - (lead if j == 0 else 0.0), 0.0)
        dz = pts[j + 1, 2] - pts[j, 3]
        if flown_m > 0.0:
            targets[j] = float(np.clip(-dz / flown_m * flown.lag[j + 1], -abs(dz), abs(dz)))
        leaving = 0.0 if flown.radius[j] > 0.0 else ahead[j]
        low = pts[j, 3] - flown.home[2] <= AT_ONCE_HEIGHT_M
        if limits is not None and dz > 0.0 and j > 0 and (low or flown.kind[j + 1] == fp.RTL):
            at_once[j] = steepest_climb(limits, pts[j + 1, 2], pts[j + 1, :2] - pts[j, :2])
            ahead[j + 1] = 0.0
            continue
        ahead[j + 1] = fp.deficit_after(leaving, targets[j], flown.lag[j + 1], flown_m)
    return ahead, targets, at_once


def steepest_climb(limits: VehicleLimits, h_m: float, course) -> float:
    """The steepest climb the height demand allows: TECS_CLMB_MAX (no margin) at the slowest ground
    speed along ``course`` (x, y; any wind's worst, a headwind, where its direction is not given)."""
    v = limits.tas_at(h_m)
    vz = min(limits.climb_max_mps, 0.99 * v)
    v_h = math.sqrt(v * v - vz * vz)
    d = math.hypot(course[0], course[1])
    if limits.wind_any_direction or d == 0.0:
        gs = v_h - limits.wind_mps
    else:
        wx, wy = air.wind_to(limits.wind_mps, limits.wind_from_deg)
        ux, uy = course[0] / d, course[1] / d
        cross = wx * uy - wy * ux
        gs = math.sqrt(max(v_h * v_h - cross * cross, 0.0)) + wx * ux + wy * uy
    return vz / max(gs, 0.25 * v_h)


class Trace(NamedTuple):
    """A flown path laid out as points every few metres: what the simulator's track is compared with.

    Each point carries the altitude band the model allows there (``z_lo``..``z_hi``: a loiter
    that climbs, or a corner's lowest altitude) and the flown points whose legs it belongs to
    (``tag_lo``..``tag_hi``: a turn at point j belongs to the legs into j and into j + 1).
    ``corners`` are the triangles early turns stay in (``(K, 6)``: p, w, q), tagged like their turns.
    """

    xy: np.ndarray
    z_lo: np.ndarray
    z_hi: np.ndarray
    tag_lo: np.ndarray
    tag_hi: np.ndarray
    corners: np.ndarray
    corner_z: np.ndarray
    corner_tag: np.ndarray


def _steepest_sink_into(air_vec, eas_mps: float, pts: np.ndarray, j: int) -> float:
    """The steepest descent (:func:`mavplan.air.sink_gradient`) of the leg into point j, as fill_air takes its course
    and altitude."""
    dx, dy = pts[j, 0] - pts[j - 1, 0], pts[j, 1] - pts[j - 1, 1]
    d = math.hypot(dx, dy)
    ux, uy = (dx / d, dy / d) if d > 0.0 else (0.0, 0.0)
    return float(air.sink_gradient(air_vec, eas_mps, max(pts[j - 1, 3], pts[j, 2]), ux, uy))


def trace(flown: FlownPath, step_m: float = 2.0, limits: VehicleLimits | None = None) -> Trace:
    """The geometry :func:`mavplan.flightpath.evaluate_flight` judges, as points ``step_m`` apart:
    the climb-out, each leg from where it is flown, each turn's fillet arc or cut corner's chord (and
    its triangle), the way back to a loiter over home, and the circles. It reads the same compiled
    pieces (:func:`~mavplan.flightpath.turn_rooms`, :func:`~mavplan.flightpath.fillet_arc`,
    :func:`~mavplan.flightpath.corner_cut`, :func:`~mavplan.flightpath.climb_out_end`).

    Each point's band runs from what the check judges (the line, a climb's lag below it) up to the
    highest the autopilot flies there (:func:`above_line`): a descent's lag above its line, and a
    climb ArduPlane makes at once (``limits``: its TECS_CLMB_MAX; None: the line)."""
    pts, home, kind = flown.pts, flown.home, flown.kind
    f = len(pts)
    xy: list[np.ndarray] = []
    zl: list[np.ndarray] = []
    zh: list[np.ndarray] = []
    tags: list[tuple[int, int, int]] = []
    corners, corner_z, corner_tag = [], [], []

    def line(a, b, za, zb, lo, hi, lag=None, up=None) -> None:
        run = np.hypot(b[0] - a[0], b[1] - a[1])
        n = max(int(np.ceil(run / step_m)), 1)
        s = np.linspace(0.0, 1.0, n + 1)
        xy.append(np.column_stack([a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s]))
        z = za + (zb - za) * s
        if lag is not None:  # a climb flown behind its line (:func:`~mavplan.flightpath.deficit_after`)
            c0, target, lag_m = lag
            zl.append(z - np.array([fp.deficit_after(c0, target, lag_m, d) for d in s * run]))
        else:
            zl.append(z)
        if up is not None:  # above its line: a descent's lag, or a climb made at once
            o0, target, lag_m, at_once_g = up
            high = z + np.maximum([fp.deficit_after(o0, target, lag_m, d) for d in s * run], 0.0)
            if at_once_g > 0.0:
                high = np.maximum(high, np.minimum(za + at_once_g * s * run, zb))
            zh.append(high)
        else:
            zh.append(z)
        tags.append((lo, hi, n + 1))

    def arc(cx, cy, r, ang0, sweep, z0, z1, lo, hi, band=None, ahead=0.0) -> None:
        n = max(int(np.ceil(r * abs(sweep) / step_m)), 2)
        a = ang0 + sweep * np.linspace(0.0, 1.0, n + 1)
        xy.append(np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)]))
        z = z0 + (z1 - z0) * np.linspace(0.0, 1.0, n + 1)
        zl.append(np.full(n + 1, band[0]) if band else z)
        zh.append(np.full(n + 1, band[1]) if band else z + ahead)
        tags.append((lo, hi, n + 1))

    if f >= 2:
        lead, rooms, radii = fp.turn_rooms(flown)
        takeoff = kind[0] in (fp.TAKEOFF, fp.START)
        if takeoff:
            ex, ey, run = fp.climb_out_end(flown)
            if run > 0.0:
                out = np.hypot(ex - home[0], ey - home[1])
                z_end = min(pts[0, 2], home[2] + flown.climb_g[0] * out)
                line(home[:2], (ex, ey), home[2], z_end, 0, 1)
            if flown.radius[0] > 0.0 and run > 0.0:  # the way back to a loiter over home: both turns
                d = np.hypot(pts[1, 0] - pts[0, 0], pts[1, 1] - pts[0, 1])
                if d > 0.0:
                    ux, uy = (pts[1, 0] - pts[0, 0]) / d, (pts[1, 1] - pts[0, 1]) / d
                    tr = flown.turn_r[0]
                    for side in (-1.0, 1.0):
                        arc(ex - side * uy * tr, ey + side * ux * tr, tr, 0.0, 2 * np.pi, pts[0, 2], pts[0, 2], 0, 1)
                        sx, sy = ex - 2 * side * uy * tr, ey + 2 * side * ux * tr
                        line((sx, sy), pts[0, :2], pts[0, 2], pts[0, 2], 0, 1)
                    line((ex, ey), pts[0, :2], pts[0, 2], pts[0, 2], 0, 1)
        behind = fp.climb_deficits(flown, lead)
        ahead, targets, at_once = above_line(flown, lead, limits)
        for j in range(f - 1):
            a, b = pts[j], pts[j + 1]
            run = np.hypot(b[0] - a[0], b[1] - a[1])
            s = (a[0], a[1])
            if j == 0 and lead > 0.0 and run > 0.0:
                fr = min(lead / run, 1.0)
                s = (a[0] + (b[0] - a[0]) * fr, a[1] + (b[1] - a[1]) * fr)
            # the first leg also belongs to the takeoff: NAV_TAKEOFF climbs on along it until its altitude
            leaving = fp.leaving_deficit(flown, behind, j)
            line(s, b[:2], a[3], b[2], 0 if j == 0 and takeoff else j + 1, j + 1,
                 (leaving, fp.climb_target(flown, j, lead), flown.lag[j + 1]),
                 (0.0 if flown.radius[j] > 0.0 else ahead[j], targets[j], flown.lag[j + 1], at_once[j]))  # fmt: skip
        for j in range(1, f - 1):
            a, w, b = pts[j - 1], pts[j], pts[j + 1]
            wz = min(w[2], w[3]) - behind[j]
            cut, px, py, qx, qy, z = fp.corner_cut(a[0], a[1], a[3], w[0], w[1], wz, b[0], b[1], b[2], rooms[j],
                                                   flown.turn_r[j])  # fmt: skip
            if cut:
                line((px, py), (qx, qy), z + behind[j], z + behind[j], j, j + 1, (behind[j], behind[j], 0.0))
                corners.append((px, py, w[0], w[1], qx, qy))
                corner_z.append((z, max(w[2], w[3], a[3], b[2])))
                corner_tag.append((j, j + 1))
                continue
            ok, cx, cy, r, ang0, sweep, z0, z1 = fp.fillet_arc(a[0], a[1], a[3], w[0], w[1], wz, b[0], b[1], b[2],
                                                                flown.turn_r[j])  # fmt: skip
            if ok:  # judged a climb's lag below its line: up to the line (a descent's lag above it) is on the model
                arc(cx, cy, r, ang0, sweep, z0, z1, j, j + 1, ahead=behind[j] + max(ahead[j], 0.0))
        for j in range(f):
            if radii[j] <= 0.0:
                continue
            r = max(radii[j], flown.turn_r[j])
            z0, z1 = sorted((pts[j, 2], pts[j, 3]))
            arc(pts[j, 0], pts[j, 1], r, 0.0, 2 * np.pi, z0, z1, max(j, 0), min(j + 1, f - 1), band=(z0, z1))
    if not xy:
        empty = np.zeros(0)
        return Trace(np.zeros((0, 2)), empty, empty, empty.astype(int), empty.astype(int), np.zeros((0, 6)),
                     np.zeros((0, 2)), np.zeros((0, 2), int))  # fmt: skip
    counts = [n for _, _, n in tags]
    return Trace(
        np.concatenate(xy),
        np.concatenate(zl),
        np.concatenate(zh),
        np.repeat([lo for lo, _, _ in tags], counts),
        np.repeat([hi for _, hi, _ in tags], counts),
        np.array(corners, float).reshape(-1, 6),
        np.array(corner_z, float).reshape(-1, 2),
        np.array(corner_tag, int).reshape(-1, 2),
    )
