"""Where the seed's flight begins and ends: take-off and loiter room.

NAV_TAKEOFF climbs out on the first leg's course; out of a valley that course may meet the
terrain, and another is found (:func:`_departure`). Where the route must climb more than its
length allows, the climb-out may run on along the first leg (:func:`_longer_climb_out`), or
the aircraft climbs in a loiter over home, which it must be able to turn back to
(:func:`_way_back_clear`); a loiter climb or descent needs its circle clear of the terrain
and the zones (:func:`_loiter_room`, :func:`_circle_clear_of_zones`). Each is judged as
``check`` flies it (:mod:`mavplan.flown`, :mod:`mavplan.flightpath`).
"""

from __future__ import annotations

import math

import numpy as np

from .. import flightpath as fp
from ..flown import flight_config, ground_of, of_planned
from ..geodesy import ceil_cm
from ..problem import Problem
from .errors import NoPathError
from .grid import _zone_name
from .profile import _need_at, lagged_profile


def _departure(problem: Problem, towards, way_back: float | None = None) -> np.ndarray | None:
    """Where to leave the climb-out if the climb towards ``towards`` meets the terrain (None: it does not).

    NAV_TAKEOFF climbs from home on the first leg's course (as the check flies it); out of a
    valley that course may be blocked. Of the courses whose climb-out clears the terrain and
    whose way out enters no zone, the one closest to the route's is taken, and the route
    leaves from a point just past its end. With ``way_back`` (the altitude a loiter climb
    over home starts at) the climb-out runs to that altitude and its way back to the loiter
    must be clear too (:func:`_way_back_clear`); the route's own course is then not taken.

    Raises:
        NoPathError: no course out of home climbs clear of the terrain and the zones.
    """

    t = problem.terrain
    hx, hy = problem.start_m[:2]
    top_z = problem.takeoff_alt_m if way_back is None else way_back
    cfg, ground = flight_config(problem, takeoff_z=top_z), ground_of(t)
    clearance = float(problem.clearance_m)
    best: list = []  # the course that came closest to the surface: (margin, course, clearance, needed)

    def run_on(course: float) -> float:  # the climb-out's run on this course (the wind may favour one)
        return problem.climb_out_run_m((hx + math.cos(course), hy + math.sin(course)), top_z)

    def reach(course: float) -> float:
        return run_on(course) + max(problem.turn_radius_m, problem.limits.wp_radius_m) + 2 * t.cell_m

    def clear(course: float, zones: bool = True) -> bool:
        run = run_on(course)
        tx, ty = hx + math.cos(course) * (run + 1.0), hy + math.sin(course) * (run + 1.0)
        # the climb-out of a mission whose first leg is on this course, as the check flies it
        row = fp.climb_out_of(of_planned(np.array([[hx, hy, top_z], [tx, ty, top_z]]), cfg), ground, clearance)
        if row[fp.OFF_DEM] <= 0.0 and (not best or -row[fp.SHORTFALL] > best[0]):
            best[:] = [-row[fp.SHORTFALL], course, row[fp.SHORT_CLEARANCE], row[fp.SHORT_NEEDED]]
        if way_back is not None and not _way_back_clear(problem, (tx, ty), top_z):
            return False
        # another course must not fly into a zone on its way out to the departure point (the
        # route's own course is the search's, which keeps clear of the zones already)
        ex, ey = hx + math.cos(course) * reach(course), hy + math.sin(course) * reach(course)
        if zones and any(fp.zone_fraction(hx, hy, ex, ey, zx, zy, d / 2) > 0.0 for zx, zy, d in problem.zones_m):
            return False
        return fp.climb_out_ok(-row[fp.SHORTFALL]) and row[fp.OFF_DEM] <= 0.0 and t.known_within(tx, ty, 0.0)

    route_course = math.atan2(towards[1] - hy, towards[0] - hx)
    if way_back is None and (
        run_on(route_course) <= fp.TAKEOFF_RUN_CELLS * t.cell_m or clear(route_course, zones=False)
    ):
        return None
    # 5 degree steps either way, the nearest first; for a loiter climb no more than a right angle
    # off (its first leg leaves home on that course and turns onto the route at the departure point)
    for k in range(1, 19 if way_back is not None else 37):
        for course in (route_course + math.radians(5 * k), route_course - math.radians(5 * k)):
            if clear(course):
                return np.array([hx + math.cos(course) * reach(course), hy + math.sin(course) * reach(course)])
    if way_back is not None:
        return None
    closest = ""
    if best and best[0] < 0:
        margin, course, above, needed = best
        where = f"{above:.1f} m above" if above >= 0 else f"{-above:.1f} m below the top of"
        closest = (
            f" (the closest, course {math.degrees(math.pi / 2 - course) % 360:03.0f} deg, passes {where} the terrain "
            f"where the surface needs {needed:.1f} m)"
        )
    raise NoPathError(
        f"no path: no course out of home climbs clear of the take-off surface and the zones at the "
        f"{100 * problem.climb_out_gradient(towards, top_z):.0f} % design climb to the takeoff altitude{closest}"
    )


def _longer_climb_out(problem: Problem, route, pts, need, s, corner_idx, climb, sink, takeoff_z, z_goal, lag_m=0.0):
    """A higher NAV_TAKEOFF altitude that makes a loiter climb over home unneeded, if there is one.

    The climb-out then runs on along the first leg (never past its end) until the first leg's
    profile can take over; it must stay above the terrain, as ``check`` flies it. Returns
    ``(takeoff_z, run, need, profile)`` or None.
    """
    lim, t = problem.limits, problem.terrain
    hx, hy = problem.start_m[:2]
    # the climb-out ends before the first corner's turn begins (WP_RADIUS or the turn's own room)
    first_m = float(s[corner_idx[1]])
    if len(route) > 2:  # the room the first corner's turn takes (its angle's, as the check judges it)
        u, v = np.subtract(route[1], route[0]), np.subtract(route[2], route[1])
        nu, nv = float(np.hypot(*u)), float(np.hypot(*v))
        room = fp.turn_room(u[0] / nu, u[1] / nu, v[0] / nv, v[1] / nv, problem.turn_radius_m, lim.wp_radius_m)
        first_m -= max(room, lim.wp_radius_m, problem.turn_radius_m) + t.cell_m
    z = takeoff_z
    for _ in range(300):  # each round raises the altitude to what the profile then needs
        run = problem.climb_out_run_m(route[1], z)
        if run > first_m:
            return None
        co = need.copy()
        co[s < run] = -np.inf
        ds = np.maximum(s[1:] - np.maximum(s[:-1], run), 0.0)
        p = lagged_profile(co, s, ds, climb, sink, z, z_goal, lag_m)
        p[0] = max(p[0], _need_at(problem, route, pts, s, run))  # clear where the climb-out ends
        if p[0] <= z + 0.01:
            first = of_planned(np.array([[hx, hy, z], [route[1][0], route[1][1], z]]), flight_config(problem, z))
            row = fp.climb_out_of(first, ground_of(t), float(problem.clearance_m))
            return (z, run, co, p) if fp.climb_out_ok(-row[fp.SHORTFALL]) and row[fp.OFF_DEM] <= 0.0 else None
        z = ceil_cm(float(p[0]))
    return None


def _way_back_clear(problem: Problem, towards, z: float) -> bool:
    """Whether the climb-out to ``z`` (towards ``towards``) can turn and fly back clear to a loiter
    over home, judged by :func:`mavplan.flightpath.back_to_home_loiter`, ``check``'s own rule."""
    leg = np.zeros(fp.N_FIELDS)
    fp.reset_leg(leg)
    # the climb-out of a mission whose first leg heads for ``towards``, and its way back to the loiter
    first = of_planned(np.array([[*problem.start_m[:2], z], [towards[0], towards[1], z]]), flight_config(problem, z))
    zones = np.ascontiguousarray(problem.zones_m, float).reshape(-1, 3)
    fp.way_back_of(
        leg, first, ground_of(problem.terrain), zones, float(problem.clearance_m), problem.limits.loiter_radius_m
    )
    return bool(fp.clearance_ok(leg[fp.SHORTFALL]) and leg[fp.ZONE] <= 0.0 and leg[fp.OFF_DEM] <= 0.0)


def _loiter_room(problem: Problem, centre, z: float, name: str, height: float, s, need) -> None:
    """A climb (or descent) in a loiter needs its circle clear of zones and terrain at its lower altitude."""

    lim = problem.limits
    r = max(lim.loiter_radius_m, lim.turn_radius_at(z + height))
    t = problem.terrain
    ang = np.linspace(0, 2 * np.pi, max(int(2 * np.pi * r / (t.cell_m / 4)), 8), endpoint=False)
    x, y = centre[0] + r * np.cos(ang), centre[1] + r * np.sin(ang)
    ground = t.highest_near(x, y)
    short = float((ground + problem.clearance_m - z).max())
    verb = "climb" if name == "start" else "descend"
    why = f"no path: at the {name} the route must {verb} {height:.0f} m more than its {s[-1] / 1000:.1f} km allow"
    for q, (zx, zy, d) in enumerate(problem.zones_m):
        if np.hypot(x - zx, y - zy).min() < d / 2:
            raise NoPathError(
                f"{why}, and the {r:.0f} m loiter circle over the {name} to {verb} in enters zone "
                f"{_zone_name(problem, q)} (loiters elsewhere on the route are not searched)"
            )
    if short > 0:
        raise NoPathError(
            f"{why}, and the {r:.0f} m loiter circle over the {name} to {verb} in passes {short:.0f} m too "
            "close to the terrain (loiters elsewhere on the route are not searched)"
        )


def _circle_clear_of_zones(problem: Problem, centre, what: str) -> None:
    """A loiter circle (at ``centre``) must keep out of every zone."""

    r = max(problem.limits.loiter_radius_m, problem.turn_radius_m)
    for q, (zx, zy, d) in enumerate(problem.zones_m):
        if math.hypot(centre[0] - zx, centre[1] - zy) < d / 2 + r:
            raise NoPathError(f"no path: {what} (a {r:.0f} m circle) enters danger zone {_zone_name(problem, q)}")
