"""What a plan is asked for: every setting with its default, and the one rule of which input wins.

- :class:`PlanSettings`: every planner setting and its default (written here once), validated;
  :meth:`PlanSettings.resolve` is the precedence every command follows: the defaults, then the
  scenario's ``[planner]`` table (``batch``: the route's columns), then the options given.
- :func:`coerce`: the one typing of a raw setting value, whichever front end read it (a routes
  file's cell, a TOML value, an option click parsed, a library call).
- :func:`plan_inputs`: where and what to fly (DEM, start, goal, zones) from a scenario and the options.

It imports no terrain or compiled code (``check`` takes its clearance default from here).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import InputError
from .fileio import as_number, parse_float, parse_int, shown
from .flight import DEFAULT_CLEARANCE_M
from .mission import END_ACTIONS, FRAMES
from .optimisers import ALGORITHMS
from .optimisers.pso import ParticleSwarm

if TYPE_CHECKING:
    from .scenario import Scenario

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
#: the settings that name one of a registry's entries
CHOICES = {"algorithm": ALGORITHMS, "frame": tuple(FRAMES), "end": END_ACTIONS, "rally": ("auto",)}


def _called(name: str) -> str:
    """A setting as the user wrote it: the option, and the scenario key ([planner] table)."""
    option = OPTIONS.get(name, "--" + name.replace("_", "-"))
    return f"{option} ({name} in a scenario)"


@dataclass
class PlanSettings:
    """Every setting of a plan, with its default. Names are the scenario file's keys."""

    clearance_m: float = DEFAULT_CLEARANCE_M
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
    #: the swarms' coefficients (eq. 12), the optimiser's own defaults
    w: float = ParticleSwarm.w
    a1: float = ParticleSwarm.a1
    a2: float = ParticleSwarm.a2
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
    #: "auto": place rally points that make the failsafe RTL safe from the whole route
    rally: str | None = None
    #: refuse a mission whose failsafe RTL is unsafe from some point (else a warning)
    strict_failsafe: bool = False
    #: the clearance a failsafe RTL must keep (None: half the clearance)
    failsafe_clearance_m: float | None = None

    @classmethod
    def paper(cls, **changes) -> PlanSettings:
        """The paper's exact model, unseeded: terrain compared at the Bresenham cell only
        (eq. 10), no turn or climb terms, no clearance; ``changes`` on top."""
        return cls(corridor=False, flyable=False, seeded=False, clearance_m=0.0).updated(**changes)

    @classmethod
    def resolve(
        cls,
        scenario: dict,
        options: dict,
        *,
        paper: bool = False,
        no_seed: bool = False,
        base: PlanSettings | None = None,
    ) -> PlanSettings:
        """The settings of a plan, the one rule of which input wins: the defaults (``base``, else
        :class:`PlanSettings`'s own), then the scenario's ``[planner]`` table (``batch``: the
        route's columns), then the options given (``None``: not given).

        ``paper`` (``--paper``) takes the paper's model over both, but a clearance given as an
        option is kept; ``no_seed`` (``--no-seed``) starts the swarm at random.
        """
        s = (base or cls()).updated(**scenario).updated(**options)
        if paper:
            s = cls.paper(**{f.name: getattr(s, f.name) for f in fields(s) if f.name not in _PAPER}).updated(
                clearance_m=options.get("clearance_m")
            )
        return s.updated(seeded=False) if no_seed else s

    def updated(self, **changes) -> PlanSettings:
        """A copy with ``changes`` applied (each through :func:`coerce`); ``None`` values are
        ignored, unknown keys refused."""
        names = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise InputError(f"unknown planner setting(s): {', '.join(unknown)}")
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update({k: coerce(k, v) for k, v in changes.items() if v is not None})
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
        for name, choices in CHOICES.items():
            v = getattr(self, name)
            if (v is not None or name != "rally") and (not isinstance(v, str) or v not in choices):  # (rally: optional)
                raise InputError(f"{_called(name)} must be one of {', '.join(choices)}, got {shown(v)}")
        if self.failsafe_clearance_m is not None and (
            isinstance(self.failsafe_clearance_m, bool)
            or not isinstance(self.failsafe_clearance_m, (int, float))
            or not 0 <= self.failsafe_clearance_m <= MAX_CLEARANCE_M
        ):
            raise InputError(
                f"{_called('failsafe_clearance_m')} must be a number from 0 to {MAX_CLEARANCE_M:g} m, "
                f"got {shown(self.failsafe_clearance_m)}"
            )
        for name in ("corridor", "flyable", "seeded", "strict_failsafe"):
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


def _kind(annotation: str) -> str:
    """A setting's kind, from its annotation's first type: "bool", "int", "float" or "str"."""
    return annotation.split("|")[0].strip()


#: each setting's kind ("waypoints" is an integer or the word "auto")
KINDS = {f.name: _kind(f.type) for f in fields(PlanSettings)}


def cell_number(v, what: str) -> float:
    """A routes file's cell (text) or GeoJSON value as a finite float, by the project's own number rules."""
    x = parse_float(v) if isinstance(v, str) else None
    if x is None and not isinstance(v, str):
        try:
            x = as_number(v, what)
        except InputError:
            pass
    if x is None:
        raise InputError(f"{what} must be a finite number, got {shown(v)}")
    return x


def coerce(key: str, raw, where: str = "", *, cell: bool = False):
    """A setting's raw value typed as :class:`PlanSettings` holds it: the one typing every front
    end's values go through (whether the value is allowed is :meth:`PlanSettings.validate`'s).

    ``cell``: a routes file's value (``where`` names it, for the message). Text (a CSV cell, a
    GeoJSON string) is read by the setting's kind: ``true``/``false`` for a flag (any case), an
    integer in decimal digits, a finite number, ``auto`` for waypoints, a registry's name in any
    case; a GeoJSON number or boolean is kept as it is (a number is a float setting's float), a
    list or an object is refused.

    Otherwise a typed value (TOML, an option click parsed, a library call; a TOML string is a
    string, so ``corridor = "false"`` is refused by the validation): kept as it is, but an
    integer given for a float setting is that float.

    Raises:
        InputError: a cell that is not of its setting's kind; a number too large for a float.
    """
    kind = KINDS[key]
    if not cell:
        if kind == "float" and isinstance(raw, int) and not isinstance(raw, bool):
            try:
                return float(raw)
            except OverflowError:
                raise InputError(f"{_called(key)} must be a non-negative number, got {shown(raw)}") from None
        return raw
    if not isinstance(raw, str):
        if kind == "float" and not isinstance(raw, bool) and isinstance(raw, (int, float)):
            return cell_number(raw, f"{where}: {key}")
        if isinstance(raw, int) and not isinstance(raw, bool) and abs(raw) >= 2**63:
            raise InputError(f"{where}: {key} {str(raw)[:40]} is out of range")
        if isinstance(raw, (list, dict)):
            raise InputError(f"{where}: {key} must be a single value, got {str(raw)[:40]}")
        return raw
    text = raw.strip()
    if kind == "bool":
        if text.lower() not in ("true", "false"):
            raise InputError(f"{where}: {key} must be true or false, got {text[:40]!r}")
        return text.lower() == "true"
    if key == "waypoints" and text.lower() == "auto":
        return "auto"
    if kind == "int":
        value = parse_int(text)  # (its range is the validation's)
        if value is None:
            raise InputError(f"{where}: {key} must be an integer, got {text[:40]!r}")
        return value
    if kind == "float":
        return cell_number(text, f"{where}: {key}")
    return text.lower() if key in CHOICES else text


def plan_inputs(
    scenario: str | Path | None = None,
    *,
    dems: Sequence[str | Path] = (),
    start: str | None = None,
    goal: str | None = None,
    zones: str | Path | None = None,
) -> tuple[Scenario, bool]:
    """What to plan, from a scenario file and the options given: the one rule of which wins.

    An option wins over the scenario's key, and fills a key the scenario lacks (``--goal``
    for a scenario without ``goal``); ``--zones`` replaces the scenario's zones. With
    neither a scenario nor ``dems``, the built-in demo is planned (returns ``(scenario,
    True)``); ``start`` and ``goal`` without a DEM are refused.

    Raises:
        InputError: a start, goal or DEM that nothing gives; ScenarioError: a bad scenario.
    """
    # (here, not at the top: reading a scenario imports the terrain, which the settings do not need)
    from .problem import GeoPoint
    from .scenario import Scenario, demo_scenario, load_scenario
    from .zones import read_zones_geojson

    if scenario is not None:
        sc = load_scenario(scenario, partial=True)
    elif dems:
        sc = Scenario(name="mission", dem_paths=[], start=None, goal=None)
    elif start or goal:
        raise InputError("--start and --goal need --dem (or use --scenario)")
    else:
        return demo_scenario(), True
    sc.dem_paths = list(dems) or sc.dem_paths
    sc.start = GeoPoint.parse(start, "start") if start else sc.start
    sc.goal = GeoPoint.parse(goal, "goal") if goal else sc.goal
    if zones is not None:
        sc.zones = read_zones_geojson(zones)
    where = f" in {Path(scenario).name}" if scenario is not None else ""
    for name, value in (("--dem", sc.dem_paths), ("--start", sc.start), ("--goal", sc.goal)):
        if not value:
            raise InputError(f"no {name[2:]}: give {name} (or put '{name[2:]}'{where or ' in a --scenario'})")
    return sc, False
