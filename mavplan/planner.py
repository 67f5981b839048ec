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
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from .check import MissionCheck, check_mission, json_ready, rtl_advice
from .errors import InputError, MavplanWarning
from .fileio import shown
from .mission import END_ACTIONS, FRAMES, MissionItem, build_mission
from .optimisers import ALGORITHMS, OptimiseResult
from .problem import GeoPoint, Problem, build_problem
from .seed import NoPathError, Seed
from .solve import Termination, Trace, prepare, run_once
from .vehicle import VehicleLimits
from .zones import DangerZone

#: intermediate waypoints of an unseeded plan with ``waypoints = "auto"`` (the paper's count)
DEFAULT_WAYPOINTS = 5
#: the highest DEM band number a setting may name (GDAL's own limit is far above any DEM's)
MAX_BANDS = 65535
#: the largest clearance above terrain, metres: far above what a fixed-wing keeps over terrain
#: (5 km is already more than a short route can climb); a larger one is a typo, refused
MAX_CLEARANCE_M = 5000.0
#: the largest search margin around the route, metres (the area is cut to the DEM anyway)
MAX_MARGIN_M = 100_000.0


#: what the paper's model sets (:meth:`PlanSettings.paper`)
_PAPER = ("corridor", "flyable", "seeded", "clearance_m")
#: the command-line option of each setting whose name differs from its scenario key
OPTIONS = {
    "clearance_m": "--clearance",
    "margin_m": "--margin",
    "time_limit_s": "--time-limit",
    "swarm_size": "--swarm-size",
    "seeded": "--no-seed",
    "corridor": "--paper",
    "flyable": "--paper",
}


def _called(name: str) -> str:
    """A setting as the user wrote it: the option, and the scenario key ([planner] table)."""
    option = OPTIONS.get(name, "--" + name.replace("_", "-"))
    return f"{option} ({name} in a scenario)"


@dataclass
class PlanSettings:
    """Every setting of a plan, with its default. Names are the scenario file's keys."""

    clearance_m: float = 50.0
    margin_m: float = 1500.0
    #: intermediate waypoints: "auto" (the seed's count, or :data:`DEFAULT_WAYPOINTS` unseeded) or a number
    waypoints: int | str = "auto"
    #: start the swarm from the grid search's path (:mod:`mavplan.seed`); False: the paper's unseeded swarm
    seeded: bool = True
    #: further runs while the best path is infeasible stop after this many seconds of planning
    time_limit_s: float = 10.0
    #: or after this many runs in all, whatever the time (a batch: its result then depends on
    #: its inputs alone, not on how busy the machine is); None: the time limit rules
    max_runs: int | None = None
    algorithm: str = "mpso"
    #: particles (PSO), population (GA) or about the population (DE)
    swarm_size: int = 60
    iterations: int = 150
    #: budget of cost evaluations; default swarm_size * (iterations + 1)
    evaluations: int | None = None
    w: float = 0.7298
    a1: float = 1.49618
    a2: float = 1.49618
    seed: int = 0
    #: conservative between-cell collision test; False is the paper's exact model
    corridor: bool = True
    #: turn and climb terms (a mission the aircraft can fly); False is the paper's model
    flyable: bool = True
    frame: str = "amsl"
    end: str = "loiter"
    dem_crs: str | None = None
    #: the DEM band to read (1-based); None: the one that says elevation, or the only one
    dem_band: int | None = None

    @classmethod
    def paper(cls, **changes) -> PlanSettings:
        """The paper's exact model, unseeded: terrain compared at the Bresenham cell only
        (eq. 10), no turn or climb terms, no clearance; ``changes`` on top."""
        return cls(corridor=False, flyable=False, seeded=False, clearance_m=0.0).updated(**changes)

    @classmethod
    def resolve(cls, scenario: dict, options: dict, *, paper: bool = False, no_seed: bool = False) -> PlanSettings:
        """The settings of a plan, the one rule of which input wins: the defaults, then the
        scenario's ``[planner]`` table, then the options given (``None``: not given).

        ``paper`` (``--paper``) takes the paper's model over both, but a clearance given as an
        option is kept; ``no_seed`` (``--no-seed``) starts the swarm at random.
        """
        s = cls().updated(**scenario).updated(**options)
        if paper:
            s = cls.paper(**{f.name: getattr(s, f.name) for f in fields(s) if f.name not in _PAPER}).updated(
                clearance_m=options.get("clearance_m")
            )
        return s.updated(seeded=False) if no_seed else s

    def updated(self, **changes) -> PlanSettings:
        """A copy with ``changes`` applied; ``None`` values are ignored, unknown keys refused."""
        names = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise InputError(f"unknown planner setting(s): {', '.join(unknown)}")
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update({k: v for k, v in changes.items() if v is not None})
        new = PlanSettings(**values)
        new.validate()
        return new

    @property
    def waypoint_count(self) -> int | None:
        """The number of waypoints asked for, or None for "auto"."""
        return None if self.waypoints == "auto" else int(self.waypoints)

    @property
    def budget(self) -> int:
        """Cost evaluations the optimiser may spend."""
        return self.evaluations if self.evaluations is not None else self.swarm_size * (self.iterations + 1)

    def validate(self) -> None:
        """Raise :class:`InputError` for a value of the wrong type or out of range."""
        for name, choices in (("algorithm", ALGORITHMS), ("frame", tuple(FRAMES)), ("end", END_ACTIONS)):
            v = getattr(self, name)
            if not isinstance(v, str) or v not in choices:
                raise InputError(f"{_called(name)} must be one of {', '.join(choices)}, got {shown(v)}")
        for name in ("corridor", "flyable", "seeded"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"{_called(name)} must be true or false, got {shown(getattr(self, name))}")
        if self.dem_crs is not None and not isinstance(self.dem_crs, str):
            raise InputError(
                f"{_called('dem_crs')} must be a CRS string such as 'EPSG:4326', got {shown(self.dem_crs)}"
            )
        if self.dem_band is not None and (
            isinstance(self.dem_band, bool) or not isinstance(self.dem_band, int) or not 1 <= self.dem_band <= MAX_BANDS
        ):
            raise InputError(
                f"{_called('dem_band')} must be a band number from 1 to {MAX_BANDS}, got {shown(self.dem_band)}"
            )
        if self.waypoints != "auto" and (
            isinstance(self.waypoints, bool) or not isinstance(self.waypoints, int) or not 1 <= self.waypoints <= 100
        ):
            raise InputError(
                f"{_called('waypoints')} must be 'auto' or an integer from 1 to 100, got {shown(self.waypoints)}"
            )
        if self.flyable and not self.corridor:
            raise InputError("the paper's model (corridor = false) has no turn or climb terms: set flyable = false too")
        if self.seeded and not self.corridor:
            raise InputError("the seed plans the flown path; the paper's model (corridor = false) runs unseeded")
        limits = (("swarm_size", 1, 100_000), ("iterations", 0, 1_000_000), ("seed", 0, 2**63))
        for name, least, most in limits:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not least <= v <= most:
                raise InputError(f"{_called(name)} must be an integer from {least} to {most}, got {shown(v)}")
        if self.max_runs is not None and (
            isinstance(self.max_runs, bool) or not isinstance(self.max_runs, int) or not 1 <= self.max_runs <= 1000
        ):
            raise InputError(f"{_called('max_runs')} must be an integer from 1 to 1000, got {shown(self.max_runs)}")
        if self.evaluations is not None and (
            isinstance(self.evaluations, bool) or not isinstance(self.evaluations, int) or self.evaluations < 1
        ):
            raise InputError(f"{_called('evaluations')} must be a positive integer, got {shown(self.evaluations)}")
        for name in ("clearance_m", "margin_m", "w", "a1", "a2", "time_limit_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                raise InputError(f"{_called(name)} must be a non-negative number, got {shown(v)}")
        for name, most, what in (("clearance_m", MAX_CLEARANCE_M, "m above the terrain"),
                                 ("margin_m", MAX_MARGIN_M, "m around the route")):  # fmt: skip
            if getattr(self, name) > most:
                raise InputError(f"{_called(name)} must be from 0 to {most:g} {what}, got {shown(getattr(self, name))}")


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
    if problem.takeoff_run_m > 0:  # the climb-out (and the way back to a loiter over home) was judged on it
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
    check = check_mission(items, problem.terrain, problem.zones_m, problem.limits, s.clearance_m)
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
    )


def _only_rtl_fails(problem: Problem, path_m: np.ndarray, s: PlanSettings) -> bool:
    """Whether the mission of ``path_m`` fails the check on its RTL return alone."""
    items = mission_for(problem, path_m, s.frame)
    check = check_mission(items, problem.terrain, problem.zones_m, problem.limits, s.clearance_m)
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
    )
