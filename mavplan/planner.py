"""The library's main entry: plan a mission from DEM tiles, start, goal and zones.

:func:`plan_mission` reads the terrain into a :class:`~mavplan.problem.Problem`, then
:func:`plan_problem` plans it:

1. **Seed** (``settings.seeded``, the default): :func:`~mavplan.seed.find_seed` searches
   the grid for a path the aircraft can fly, or proves there is none
   (:class:`~mavplan.seed.NoPathError`). The problem is set up around it (its waypoint
   count when ``waypoints = "auto"``, its climb and descent loiters) and the seed, lifted
   where it falls short as flown (:func:`~mavplan.solve.repair`), goes into the first swarm
   (:func:`~mavplan.solve.prepare`).
2. **Optimise and judge as written** (:func:`~mavplan.solve.run_once`, the one run that
   ``experiment`` and ``batch`` make too): the optimiser minimises the
   :class:`~mavplan.cost.PathCost`; its best path is taken as its mission carries it (1e-7
   degree, centimetres up) and judged again; a path that falls short is lifted and judged again.
3. **Runs**: while the path is still infeasible further runs (seeds ``seed + 1``, ...) are made
   as :class:`~mavplan.solve.Termination` says: within ``settings.time_limit_s`` (or up to
   ``settings.max_runs`` runs in all); the seed path is the fallback.
4. **Mission and check**: the path is laid out as mission items and checked independently
   (:func:`~mavplan.check.check_mission`) against the aircraft's own limits.

With ``end = "return"`` the way home is planned the same way (:func:`return_problem`: from
the goal's loiter, in the air, to a loiter over home at the takeoff's altitude), and the
mission turns back at the goal on a NAV_LOITER_TO_ALT circle; the whole is checked.

It returns a :class:`Plan`; writing or uploading it is the caller's decision
(:attr:`Plan.feasible`: the check passed).
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .advice import rtl_advice
from .check import MissionCheck, check_mission
from .errors import MavplanWarning
from .fileio import json_ready
from .mission import MissionItem, build_mission
from .optimisers import OptimiseResult
from .problem import GeoPoint, Problem, build_problem
from .request import DEFAULT_WAYPOINTS, PlanSettings  # (the settings' home; imported from here too)
from .seed import NoPathError, Seed
from .solve import Termination, Trace, prepare, run_once
from .vehicle import VehicleLimits
from .zones import DangerZone


@dataclass
class Plan:
    """A planned path, its cost terms, its safety check and its mission items."""

    problem: Problem
    settings: PlanSettings
    #: path points ``(M, 3)`` in the local frame: start, waypoints, goal
    path_m: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_amsl_m: np.ndarray
    terms: dict[str, float]
    check: MissionCheck
    items: list[MissionItem]
    result: OptimiseResult
    #: the last optimiser run as its objective saw it (the convergence figure draws it)
    trace: Trace
    timings_s: dict[str, float] = field(default_factory=dict)
    #: the grid search's path (None: unseeded)
    seed: Seed | None = None
    #: optimiser runs made (more than one when the first best path was infeasible)
    runs: int = 1
    #: what the plan did that a pilot should know (a loiter climb, more waypoints than asked)
    notes: list[str] = field(default_factory=list)
    #: ``end = "return"``: the way home's own plan (:func:`return_problem`); ``items`` and
    #: ``check`` are then the whole mission's, out and back
    way_home: Plan | None = None
    #: rally points (MAV_CMD_NAV_RALLY_POINT items, :mod:`mavplan.rally`) written and uploaded with the mission
    rally: list[MissionItem] = field(default_factory=list)

    @property
    def cost(self) -> float:
        return self.terms["total"]

    @property
    def feasible(self) -> bool:
        """The mission passes :func:`~mavplan.check.check_mission`. The planner judges its paths
        with the same geometry (:attr:`~mavplan.cost.CostTerms.feasible`), so the two agree."""
        return self.check.ok

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.path_m, axis=0), axis=1).sum())

    def summary(self) -> dict:
        """The plan as plain data, ready for JSON (a value that is not finite is None): costs,
        the check, the search and the timings. ``mavplan plan`` prints its text from this, and
        ``--json`` prints it as it is."""
        c, r, s = self.check, self.result, self.settings
        stopped = r.stopped
        if stopped == "iterations" and s.evaluations is not None:  # the iterations came from the budget
            stopped = "budget"
        return json_ready(
            {
                "cost": dict(self.terms),
                "model": "flight" if s.flyable else "paper",
                "feasible": self.feasible,
                "path_km": self.length_m / 1000,
                "way_home_km": None if self.way_home is None else self.way_home.length_m / 1000,
                "items": len(self.items),
                "algorithm": s.algorithm,
                "seed": s.seed,
                "seeded": self.seed is not None,
                "waypoints": self.problem.n_waypoints,
                "swarm_size": s.swarm_size,
                "budget": s.budget,
                "runs": self.runs,
                "evaluations": r.evaluations,
                "iterations": r.iterations,
                "stopped": stopped,
                "check": c.summary(),
                "notes": list(self.notes),
                "timings_s": dict(self.timings_s),
            }
        )


def plan_mission(
    dem_paths: Sequence[str | Path],
    start: GeoPoint,
    goal: GeoPoint,
    zones: Sequence[DangerZone] = (),
    settings: PlanSettings | None = None,
    limits: VehicleLimits | None = None,
    progress: Callable[[int, int, float, bool], None] | None = None,
) -> Plan:
    """Plan a mission; see the module docstring. Raises :class:`~mavplan.errors.MavplanError`
    (:class:`~mavplan.seed.NoPathError` when the grid search proves there is no path).

    ``limits`` are the aircraft's (ArduPlane's defaults if None); the planner honours them
    unless ``settings.flyable`` is False, and the mission is checked against them always.
    ``progress(evaluations, budget, best cost, best is feasible)`` is called after each batch.
    """
    limits = limits or VehicleLimits()
    s = settings or PlanSettings()
    s.validate()
    if s.end == "land":
        warnings.warn(
            "--end land puts NAV_LAND at the goal right after its waypoint: no approach leg is planned "
            "or checked against terrain; add an approach before flying it",
            MavplanWarning,
            stacklevel=2,
        )
    t0 = time.perf_counter()
    problem = read_problem(dem_paths, start, goal, zones, s, limits)
    t1 = time.perf_counter()
    plan = plan_problem(problem, s, progress)
    plan.timings_s = {"terrain": t1 - t0, **plan.timings_s, "total": time.perf_counter() - t0}
    return plan


def read_problem(
    dem_paths: Sequence[str | Path],
    start: GeoPoint,
    goal: GeoPoint,
    zones: Sequence[DangerZone],
    settings: PlanSettings,
    limits: VehicleLimits | None = None,
) -> Problem:
    """The problem :func:`plan_problem` plans: the terrain read around start, goal and zones, and
    the aircraft's limits (ArduPlane's defaults if None)."""
    s = settings
    return build_problem(
        dem_paths,
        start,
        goal,
        zones,
        clearance_m=s.clearance_m,
        margin_m=s.margin_m,
        n_waypoints=s.waypoint_count or DEFAULT_WAYPOINTS,
        dem_crs=s.dem_crs,
        dem_band=s.dem_band,
        limits=limits or VehicleLimits(),
        end="loiter" if s.end == "return" else s.end,  # the way out ends in the loiter it turns back on
        round_trip=s.end == "return",
    )


def return_problem(problem: Problem, arrive_z: float) -> Problem:
    """The way home of a (seeded) ``problem`` whose path arrives at the goal at ``arrive_z``:
    from the goal's loiter back to a loiter over home.

    It starts in the air, at the arriving altitude or the goal loiter's if that is higher
    (home is taken there, so there is no climb-out; a climb it needs is made on the goal's
    circle; ``check`` judges the turn at the goal at the lower of the two), and ends in a
    loiter over home at the takeoff's altitude (at least the highest ground within 150 m of
    home plus the clearance, so the 60 m circle clears the ground), on the same terrain,
    zones and aircraft.
    """
    z = max(float(problem.goal_loiter_alt_m), float(arrive_z))
    return dataclasses.replace(
        problem,
        start_m=np.array([*problem.goal_m[:2], z]),
        goal_m=np.array([*problem.start_m[:2], problem.takeoff_alt_m]),
        home_alt_m=z,
        takeoff_alt_m=z,
        goal_loiter_alt_m=None,
        end="loiter",
        route_m=None,
    )


def plan_problem(
    problem: Problem,
    settings: PlanSettings,
    progress: Callable[[int, int, float, bool], None] | None = None,
) -> Plan:
    """Plan a problem already read (steps 1-4 of the module docstring)."""
    s = settings
    t0 = time.perf_counter()
    setup = prepare(problem, s)
    problem, seed, fallback, notes = setup.problem, setup.seed, setup.fallback, setup.notes
    judge = setup.judge  # the final word on a path as written: exactly check's
    stop = Termination.of(s)

    def on_batch(done: int, best: float, feasible: bool) -> None:
        if progress is not None:
            progress(done, s.budget, best, feasible)

    runs = 0
    while True:
        run = run_once(setup, s.seed + runs, repair_short=s.flyable, on_batch=on_batch)
        runs += 1
        result, trace, path_m, ok = run.result, run.trace, run.path_m, run.feasible
        if not ok and fallback is not None:  # never worse than the safe seed
            notes.append("the optimiser's best path fell short as written; the seed path is used")
            path_m, ok = fallback, True
        if stop.done(runs, time.perf_counter() - t0, ok):
            break
        if s.end == "rtl" and _only_rtl_fails(problem, path_m, s):
            break  # RTL flies a straight line home at RTL_ALTITUDE: no other path moves it
    t1 = time.perf_counter()
    if runs > 1:
        notes.append(f"{runs} optimiser runs (seeds {s.seed} to {s.seed + runs - 1})")

    terms = judge.terms(path_m[None]).row(0)
    lat, lon = problem.frame.to_geo(path_m[:, 0], path_m[:, 1])
    if problem.climb_out_run_m(path_m[1]) > 0:  # the climb-out (and any way back to a loiter over home) was judged
        course = launch_course_deg(lat, lon)
        notes.append(
            f"launch on course {course:03.0f} deg (the first leg's): NAV_TAKEOFF climbs out on the heading "
            "it is launched on, and the climb-out was checked on that course"
        )
    way_home = None
    if s.end == "return":
        try:
            way_home = plan_problem(return_problem(problem, path_m[-1, 2]), s.updated(end="loiter"), progress)
        except NoPathError as exc:
            raise NoPathError(f"no path home from the goal: {str(exc).removeprefix('no path: ')}") from None
        notes.append(
            f"the way home: {way_home.length_m / 1000:.2f} km from the goal's loiter to a loiter over home at "
            f"{way_home.problem.goal_loiter_alt_m:.0f} m"
        )
    items = mission_for(problem, path_m, s.frame, way_home)
    rally = _rally_for(problem, items, s, notes) if s.rally == "auto" else []
    check = check_mission(items, problem.terrain, problem.zones_m, problem.limits, s.clearance_m, rally=rally,
                          failsafe_clearance_m=s.failsafe_clearance_m, strict_failsafe=s.strict_failsafe)  # fmt: skip
    if s.end == "rtl" and not check.ok:
        advice = rtl_advice(items, check, problem.terrain, problem.zones_m, s.clearance_m)
        if advice:
            notes.append(advice)
    t2 = time.perf_counter()
    return Plan(
        problem,
        s,
        path_m,
        np.asarray(lat),
        np.asarray(lon),
        path_m[:, 2].copy(),
        terms,
        check,
        items,
        result,
        trace,
        {"optimise": t1 - t0, "mission": t2 - t1, "total": t2 - t0},
        seed,
        runs,
        notes,
        way_home,
        rally,
    )


def _rally_for(problem: Problem, items: list[MissionItem], s: PlanSettings, notes: list[str]) -> list[MissionItem]:
    """``--rally auto``: the rally points :func:`mavplan.failsafe.place_rally` chooses for this
    mission, as rally items (none where RTL home is safe already)."""
    from .failsafe import FAILSAFE_SHARE, place_rally
    from .flown import ground_of
    from .rally import rally_items

    first = check_mission(items, problem.terrain, problem.zones_m, problem.limits, s.clearance_m, failsafe=False)
    if first.flight is None:
        return []
    need = FAILSAFE_SHARE * s.clearance_m if s.failsafe_clearance_m is None else s.failsafe_clearance_m
    points, failsafe = place_rally(first.flight, ground_of(problem.terrain), problem.zones_m, first.limits, need)
    if not len(points):
        return []
    lat, lon = problem.frame.to_geo(points[:, 0], points[:, 1])
    home_alt = first.home_alt_m
    rally = rally_items([(float(a), float(b), float(z)) for a, b, z in zip(lat, lon, points[:, 2])], home_alt)
    notes.append(
        f"--rally auto: {len(rally)} rally point(s) at "
        + ", ".join(f"{it.lat_deg:.5f},{it.lon_deg:.5f} {it.alt_m:.0f} m above home" for it in rally)
    )
    return rally


def _only_rtl_fails(problem: Problem, path_m: np.ndarray, s: PlanSettings) -> bool:
    """Whether the mission of ``path_m`` fails the check on its RTL return alone."""
    items = mission_for(problem, path_m, s.frame)
    check = check_mission(items, problem.terrain, problem.zones_m, problem.limits, s.clearance_m, failsafe=False)
    kinds = {leg.kind for leg in check.legs if leg.flags}
    from_legs = sum(len(leg.flags) for leg in check.legs)  # one problem per flag; others are not a leg's
    return kinds == {"rtl"} and len(check.problems) == from_legs


def launch_course_deg(lat_deg: np.ndarray, lon_deg: np.ndarray) -> float:
    """The true course (degrees, 0-360) from the first point to the second: the first leg's."""
    from pyproj import Geod

    course, _, _ = Geod(ellps="WGS84").inv(lon_deg[0], lat_deg[0], lon_deg[1], lat_deg[1])
    return float(course) % 360.0


def mission_for(
    problem: Problem, path_m: np.ndarray, frame: str = "amsl", way_home: Plan | None = None
) -> list[MissionItem]:
    """The mission items of a path ``(M, 3)`` of ``problem`` (start, waypoints, goal), as the
    cost lays it out: takeoff, the loiter climb over home if the path starts higher, the legs,
    the problem's end at the goal; or, with ``way_home``, the turn back on a circle at the
    goal (climbing or descending to the way home's first altitude), its legs and the loiter
    over home."""
    end, turn_at, turn_z, goal_loiter = problem.end, None, None, problem.goal_loiter_alt_m
    if way_home is not None:
        end, turn_at, turn_z = "return", len(path_m) - 1, float(way_home.path_m[0, 2])
        goal_loiter = way_home.problem.goal_loiter_alt_m
        path_m = np.vstack([path_m, way_home.path_m[1:]])
    lat, lon = problem.frame.to_geo(path_m[:, 0], path_m[:, 1])
    terrain = problem.terrain
    return build_mission(
        lat,
        lon,
        path_m[:, 2],
        home_alt_amsl_m=problem.home_alt_m,
        terrain_amsl_m=terrain.amsl_at,
        frame=frame,
        end=end,
        goal_ground_amsl_m=float(terrain.height_at(path_m[-1, 0], path_m[-1, 1])),
        takeoff_alt_amsl_m=problem.takeoff_alt_m,
        goal_loiter_alt_amsl_m=goal_loiter if end in ("loiter", "return") else None,
        turn_at=turn_at,
        turn_alt_amsl_m=turn_z,
        loiter_radius_m=lambda z: loiter_radius_for(problem.limits, z),
    )


def loiter_radius_for(limits: VehicleLimits, alt_m: float) -> float:
    """The radius a planned loiter at ``alt_m`` is written with: 0 (WP_LOITER_RAD) where the
    aircraft holds that circle, else the turn radius there in whole metres, rounded up (the
    circle it flies in this air and wind, which the check judges either way)."""
    r = limits.turn_radius_at(alt_m)
    return 0.0 if r <= limits.loiter_radius_m else float(math.ceil(r))
