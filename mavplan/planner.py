"""The library's main entry: plan a mission from DEM tiles, start, goal and zones.

:func:`plan_mission` builds the :class:`~mavplan.problem.Problem`, minimises the
:class:`~mavplan.cost.PathCost` with the chosen optimiser, checks the best path
independently (:mod:`mavplan.check`) and lays it out as mission items. It returns a
:class:`Plan`; writing or uploading it is the caller's decision (see :attr:`Plan.feasible`).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from .check import MissionCheck, check_mission
from .cost import PathCost
from .errors import InputError, MavplanWarning
from .fileio import shown
from .mission import END_ACTIONS, FRAMES, MissionItem, build_mission
from .optimisers import ALGORITHMS, OptimiseResult, make_optimiser
from .problem import GeoPoint, Problem, build_problem
from .vehicle import VehicleLimits
from .zones import DangerZone


@dataclass
class PlanSettings:
    """Every setting of a plan, with its default. Names are the scenario file's keys."""

    clearance_m: float = 50.0
    margin_m: float = 1500.0
    waypoints: int = 5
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
    def budget(self) -> int:
        """Cost evaluations the optimiser may spend."""
        return self.evaluations if self.evaluations is not None else self.swarm_size * (self.iterations + 1)

    def validate(self) -> None:
        """Raise :class:`InputError` for a value of the wrong type or out of range."""
        for name, choices in (("algorithm", ALGORITHMS), ("frame", tuple(FRAMES)), ("end", END_ACTIONS)):
            v = getattr(self, name)
            if not isinstance(v, str) or v not in choices:
                raise InputError(f"{name} must be one of {', '.join(choices)}, got {shown(v)}")
        for name in ("corridor", "flyable"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"{name} must be true or false, got {shown(getattr(self, name))}")
        if self.dem_crs is not None and not isinstance(self.dem_crs, str):
            raise InputError(f"dem_crs must be a CRS string such as 'EPSG:4326', got {shown(self.dem_crs)}")
        limits = (("waypoints", 1, 100), ("swarm_size", 1, 100_000), ("iterations", 0, 1_000_000), ("seed", 0, 2**63))
        for name, least, most in limits:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not least <= v <= most:
                raise InputError(f"{name} must be an integer from {least} to {most}, got {shown(v)}")
        if self.evaluations is not None and (
            isinstance(self.evaluations, bool) or not isinstance(self.evaluations, int) or self.evaluations < 1
        ):
            raise InputError(f"evaluations must be a positive integer, got {shown(self.evaluations)}")
        for name in ("clearance_m", "margin_m", "w", "a1", "a2"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                raise InputError(f"{name} must be a non-negative number, got {shown(v)}")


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
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def cost(self) -> float:
        return self.terms["total"]

    @property
    def feasible(self) -> bool:
        """True when no penalty term is set and the mission passes :func:`check_mission`."""
        return not any(self.terms[k] > 0 for k in ("collision", "turn", "climb")) and self.check.ok

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.path_m, axis=0), axis=1).sum())


def plan_mission(
    dem_paths: Sequence[str | Path],
    start: GeoPoint,
    goal: GeoPoint,
    zones: Sequence[DangerZone] = (),
    settings: PlanSettings | None = None,
    limits: VehicleLimits | None = None,
    progress: Callable[[int, int, float], None] | None = None,
) -> Plan:
    """Plan a mission; see the module docstring. Raises :class:`~mavplan.errors.MavplanError`.

    ``limits`` are the aircraft's (ArduPlane's defaults if None); the planner honours them
    unless ``settings.flyable`` is False, and the mission is checked against them always.
    ``progress(evaluations, budget, best cost)`` is called after each batch of evaluations.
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
    problem = build_problem(
        dem_paths,
        start,
        goal,
        zones,
        clearance_m=s.clearance_m,
        margin_m=s.margin_m,
        n_waypoints=s.waypoints,
        dem_crs=s.dem_crs,
        limits=limits,
    )
    t1 = time.perf_counter()
    cost = PathCost(problem, corridor=s.corridor, flyable=s.flyable)
    try:
        optimiser = make_optimiser(s.algorithm, s.swarm_size, s.budget, w=s.w, a1=s.a1, a2=s.a2, dim=problem.dim)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    objective = cost
    if progress is not None:
        best = [float("inf")]

        def objective(u: np.ndarray) -> np.ndarray:
            f = cost(u)
            best[0] = min(best[0], float(np.min(f)))
            progress(cost.evaluations, s.budget, best[0])
            return f

    result = optimiser.minimise(objective, problem.dim, s.seed)
    t2 = time.perf_counter()

    path_m = problem.decode(result.best_x[None])[0]
    terms = cost.terms(path_m[None]).row(0)
    lat, lon = problem.frame.to_geo(path_m[:, 0], path_m[:, 1])
    terrain = problem.terrain
    items = build_mission(
        lat,
        lon,
        path_m[:, 2],
        home_alt_amsl_m=problem.home_alt_m,
        terrain_amsl_m=terrain.amsl_at,
        frame=s.frame,
        end=s.end,
        goal_ground_amsl_m=float(terrain.height_at(path_m[-1, 0], path_m[-1, 1])),
    )
    check = check_mission(items, terrain, problem.zones_m, limits, problem.clearance_m)
    t3 = time.perf_counter()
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
        {"terrain": t1 - t0, "optimise": t2 - t1, "mission": t3 - t2, "total": t3 - t0},
    )
