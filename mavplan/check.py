"""Is a mission safe to fly over this terrain? The check behind ``mavplan check`` and the planner.

:func:`check_mission` takes any mission (QGC WPL items from any tool), resolves it with
:func:`mavplan.flight.resolve_mission` (frames 0/5 AMSL, 3/6 above home, 10/11 above terrain
from the DEM; the commands that change altitude, home, speed or path; any command it cannot
model makes the mission fail) and follows what a fixed-wing aircraft flies:

* the climb-out from home along the first leg at the design climb, which must stay above
  the take-off surface (:data:`mavplan.flightpath.TAKEOFF_SURFACE` of its distance from
  home, up to the clearance);
* all of it in the air of :mod:`mavplan.air`: the true airspeed at each altitude, the
  design climb, and the wind over the ground;
* each leg, walked exactly square by square against the *highest* of the four cells around
  each square (conservative between cells), and the fillet arc of the minimum turn radius at
  each waypoint as chords a quarter cell long, with the required clearance;
* each turn: the room it needs (``max(R tan(theta/2), WP_RADIUS min(theta/90, 1))``) must
  fit in both adjacent legs together with the neighbouring turns and the climb-out;
* each leg's climb or sink gradient against the TECS limits;
* loiter circles (the radius ArduPlane flies, never tighter than R), and RTL's return to
  home at RTL_ALTITUDE (also where the mission ends on an item that completes);
* a landing approach keeps as much clearance as its height above the touchdown point (at
  most the full clearance), down to ``flightpath.LANDING_FINAL_M`` above it (below that a DEM
  cannot judge a landing), and may not descend more steeply than the aircraft follows a line
  (:func:`mavplan.air.line_sink_gradient`);
* the length of each leg inside danger zones, which must be zero.

The flown path is built by :func:`mavplan.flown.of_mission` and judged by
:func:`mavplan.flightpath.evaluate_flight`, the geometry the planner's cost judges its paths
by (only ``--paper``'s Bresenham collision term is separate): the plan and the check share one
model and one set of thresholds, so a feasible plan is a mission that passes.

This module holds the rules and the verdict (:class:`MissionCheck`, with the warnings a pilot
must see); reading the DEM around a mission for them is :mod:`mavplan.check_dem`, and the
advice for a failing RTL is :mod:`mavplan.advice`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from . import flightpath as fp
from .failsafe import Failsafe
from .fileio import json_ready, shown
from .flight import ALTITUDE_COMMANDS, RELATIVE_FRAMES, TERRAIN_FRAMES, resolve_mission
from .flightpath import FlownPath
from .flown import ground_of, judge, of_mission
from .mission import Frame, MissionItem
from .terrain import TerrainGrid
from .vehicle import VehicleLimits


@dataclass
class Leg:
    """One flown leg, from mission item ``start_seq`` to ``end_seq`` (points in the local frame)."""

    index: int
    kind: str  # "leg", "rtl" or "landing"
    start_seq: int
    end_seq: int
    a_m: np.ndarray
    b_m: np.ndarray
    run_m: float = 0.0
    gradient: float = 0.0
    gradient_limit: float = 0.0
    min_clearance_m: float = math.inf
    lowest_at_m: tuple[float, float] = (0.0, 0.0)
    #: the most the leg falls short of the clearance it needs there (<= 0: never), and that
    #: point's clearance and need (a landing approach needs less and less towards touchdown)
    shortfall_m: float = -math.inf
    short_clearance_m: float = math.inf
    short_needed_m: float = 0.0
    zone_m: float = 0.0
    #: turn at the leg's end: the room it needs and the room this leg leaves it
    turn_needed_m: float = 0.0
    turn_room_m: float = math.inf
    #: some of what the aircraft flies on this leg lies where the DEM has no data
    off_dem: bool = False

    # the rules' thresholds are the geometry's, the cost's kernel's too (one set, in flightpath)
    @property
    def turn_ok(self) -> bool:
        return fp.turn_ok(self.turn_needed_m, self.turn_room_m)

    @property
    def gradient_ok(self) -> bool:
        return fp.gradient_ok(self.gradient, self.gradient_limit)

    @property
    def clearance_ok(self) -> bool:
        return fp.clearance_ok(self.shortfall_m)

    @property
    def flags(self) -> list[str]:
        """What fails on this leg: CLEARANCE, ZONE, OFF-DEM, GRADIENT, TURN (empty when it passes)."""
        checks = (
            ("CLEARANCE", self.clearance_ok),
            ("ZONE", self.zone_m <= 0),
            ("OFF-DEM", not self.off_dem),
            ("GRADIENT", self.gradient_ok),
            ("TURN", self.turn_ok),
        )
        return [name for name, ok in checks if not ok]


@dataclass(frozen=True)
class ClimbOut:
    """The climb-out, judged against the take-off surface."""

    run_m: float
    #: how far it stays above the surface at its worst (negative: below it) ...
    surface_margin_m: float
    #: ... and its lowest height above the terrain, and how far from home that is
    min_clearance_m: float
    lowest_from_home_m: float
    gradient: float
    off_dem: bool

    @property
    def ok(self) -> bool:
        return fp.climb_out_ok(self.surface_margin_m) and not self.off_dem

    def summary(self) -> dict:
        return {
            "run_m": self.run_m,
            "surface_margin_m": self.surface_margin_m,
            "min_clearance_m": self.min_clearance_m,
            "lowest_from_home_m": self.lowest_from_home_m,
            "gradient": self.gradient,
            "surface_gradient": fp.TAKEOFF_SURFACE,
        }


@dataclass
class MissionCheck:
    """Everything found, leg by leg; ``problems`` lists what fails."""

    legs: list[Leg]
    clearance_m: float
    limits: VehicleLimits
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    home_alt_m: float = 0.0
    #: the climb-out as judged against the take-off surface (None: the mission has none)
    climb_out: ClimbOut | None = None
    #: for a mission with above-terrain (frame 10/11) items: the check of the same mission flown
    #: with those altitudes above home, as ArduPlane does without terrain data
    fallback: MissionCheck | None = None
    #: what was judged (:mod:`mavplan.flown`), for the figures to draw (None: no leg to fly)
    flight: FlownPath | None = None
    #: the mission item each point of ``flight`` stands for (the last one merged into it)
    flight_seqs: list[int] = field(default_factory=list)
    #: the failsafe RTL from every point of the route (:mod:`mavplan.failsafe`; None: no leg to fly)
    failsafe: Failsafe | None = None
    #: above-home (frame 3/6) items below home: the lowest such altitude (m, negative) and its item
    below_home: tuple[float, int] | None = None

    @property
    def ok(self) -> bool:
        return not self.problems

    @property
    def min_clearance_m(self) -> float:
        return min((leg.min_clearance_m for leg in self.legs if leg.kind != "landing"), default=math.inf)

    @property
    def zone_m(self) -> float:
        return sum(leg.zone_m for leg in self.legs)

    @property
    def steepest(self) -> Leg | None:
        flown = [leg for leg in self.legs if leg.kind != "landing"]
        return max(flown, key=lambda leg: abs(leg.gradient) / max(leg.gradient_limit, 1e-9), default=None)

    @property
    def tightest_turn(self) -> Leg | None:
        turns = [leg for leg in self.legs if leg.turn_needed_m > 0]
        return max(turns, key=lambda leg: leg.turn_needed_m / max(leg.turn_room_m, 1e-9), default=None)

    def summary(self) -> dict:
        """The verdict as plain data, ready for JSON (a value that is not finite is None)."""
        turn, steep = self.tightest_turn, self.steepest
        return json_ready(
            {
                "ok": self.ok,
                "problems": list(self.problems),
                "warnings": warning_lines(self),
                "min_clearance_m": self.min_clearance_m,
                "required_clearance_m": self.clearance_m,
                "climb_out": None if self.climb_out is None else self.climb_out.summary(),
                "failsafe": None if self.failsafe is None else self.failsafe.summary(),
                "zone_incursion_m": self.zone_m,
                **self.air_at_top(),
                "tightest_turn_m": None if turn is None else {"needed": turn.turn_needed_m, "room": turn.turn_room_m},
                "steepest": None if steep is None else {"gradient": steep.gradient, "limit": steep.gradient_limit},
            }
        )

    def air_at_top(self) -> dict:
        """The aircraft in the air at the route's highest point: TAS, turn radius, design climb."""
        lim = self.limits
        top = float(self.flight.pts[:, 2:].max()) if self.flight is not None else self.home_alt_m
        return {
            "highest_m": top,
            "tas_mps": lim.tas_at(top),
            "turn_radius_m": lim.turn_radius_at(top),
            "climb_gradient": lim.climb_gradient_at(top),
            "wind": None if not lim.wind_mps else {
                "speed_mps": lim.wind_mps, "from_deg": None if lim.wind_any_direction else lim.wind_from_deg},
        }  # fmt: skip


def check_mission(
    items: Sequence[MissionItem],
    terrain: TerrainGrid,
    zones_m: np.ndarray,
    limits: VehicleLimits,
    clearance_m: float,
    *,
    rally: Sequence[MissionItem] = (),
    failsafe_clearance_m: float | None = None,
    strict_failsafe: bool = False,
    failsafe: bool = True,
) -> MissionCheck:
    """Check a mission against terrain, zones and the aircraft's limits (see the module docstring).

    The failsafe RTL from every point of the route (to home or the nearest of the ``rally``
    points) is judged too (:func:`mavplan.failsafe.judge_failsafe`), with
    ``failsafe_clearance_m`` (default :data:`~mavplan.failsafe.FAILSAFE_SHARE` of the
    clearance): a warning, or with ``strict_failsafe`` a problem. ``failsafe=False`` leaves it out, for
    the internal re-checks that read only the legs.

    Raises:
        InputError: items MAVLink cannot carry, a frame no autopilot flies to, a bad clearance.
    """
    from .errors import InputError

    if isinstance(clearance_m, bool) or not isinstance(clearance_m, (int, float)) or not 0 <= clearance_m <= 10_000:
        raise InputError(f"the clearance must be a number from 0 to 10000 m, got {shown(clearance_m)}")
    resolved = resolve_mission(items, terrain.amsl_at, limits, rally)
    home_alt_m = resolved.points[0].alt_m
    limits = resolved.points[0].limits  # the air resolved at home
    result = MissionCheck([], float(clearance_m), limits, list(resolved.problems), list(resolved.notes), home_alt_m)
    mission = of_mission(resolved.points, terrain.frame)
    if mission.no_takeoff:
        result.notes.append("no NAV_TAKEOFF: the climb from home to the first altitude is checked as a climb-out")
    if mission.path is None:
        result.problems.append("the mission has no leg to fly")
        return result
    flight, kinds = mission.path, mission.kinds
    seqs = [p.seq for p in mission.at]
    table, co = judge(flight, ground_of(terrain), clearance_m, zones_m)
    result.flight, result.flight_seqs = flight, seqs
    flown = flight.pts
    if kinds[0] in ("takeoff", "start") and co[fp.RUN] > 0:
        home = flight.home
        result.climb_out = climb = ClimbOut(
            float(co[fp.RUN]), float(-co[fp.SHORTFALL]), float(co[fp.MIN_CLEARANCE]),
            float(np.hypot(co[fp.LOWEST_X] - home[0], co[fp.LOWEST_Y] - home[1])), float(flight.climb_g[0]),
            bool(co[fp.OFF_DEM]),
        )  # fmt: skip
        if climb.off_dem:
            result.problems.append("the climb-out from home leaves the area the DEM covers")
        if not fp.climb_out_ok(climb.surface_margin_m):
            result.problems.append(
                f"the climb-out from home at its {100 * climb.gradient:.1f} % design climb passes "
                f"{co[fp.SHORT_CLEARANCE]:.1f} m above the terrain (needs {co[fp.SHORT_NEEDED]:.1f} m there: the "
                f"take-off surface, {100 * fp.TAKEOFF_SURFACE:g} % of the distance from home up to {clearance_m:g} m)"
                f"{wind_text(limits)}"
            )
    _loiters_widened(result, mission, flight)
    if failsafe:
        _judge_failsafe(result, flight, terrain, zones_m, rally, failsafe_clearance_m, strict_failsafe)
    for j, row in enumerate(table):
        kind = {"rtl": "rtl", "landing": "landing"}.get(kinds[j + 1], "leg")
        leg = Leg(j + 1, kind, seqs[j], seqs[j + 1], flown[j][[0, 1, 3]], flown[j + 1][[0, 1, 2]])
        leg.run_m, leg.gradient_limit = row[fp.RUN], row[fp.GRADIENT_LIMIT]
        g = row[fp.GRADIENT]
        leg.gradient = g if abs(g) < 1e299 else math.copysign(math.inf, g)
        leg.turn_needed_m, leg.turn_room_m = row[fp.TURN_NEEDED], row[fp.TURN_ROOM]
        leg.min_clearance_m = row[fp.MIN_CLEARANCE]
        leg.lowest_at_m = (row[fp.LOWEST_X], row[fp.LOWEST_Y])
        leg.shortfall_m, leg.short_clearance_m, leg.short_needed_m = (
            row[fp.SHORTFALL],
            row[fp.SHORT_CLEARANCE],
            row[fp.SHORT_NEEDED],
        )
        leg.zone_m, leg.off_dem = row[fp.ZONE], bool(row[fp.OFF_DEM])
        result.legs.append(leg)
        if kind == "landing":
            result.notes.append(
                f"the last {fp.LANDING_FINAL_M:g} m of height of the landing approach (leg {leg.index}) are not judged "
                "at the DEM's resolution"
            )

    wind = wind_text(limits)
    for leg in result.legs:
        name = f"leg {leg.index}"
        if leg.kind == "rtl":
            at = "its altitude" if limits.rtl_at_current_altitude else f"{limits.rtl_altitude_m:g} m above home"
            name = f"the RTL return (leg {leg.index}, at {at})"
        elif leg.kind == "landing":
            name = f"the landing approach (leg {leg.index})"
        if leg.off_dem:
            result.problems.append(
                f"{name} (or its turn or loiter) leaves the area the DEM covers (or crosses a void too wide to fill)"
            )
        if not leg.clearance_ok:
            needs = f"{clearance_m:g} m"
            if leg.kind == "landing":
                needs = f"{leg.short_needed_m:.1f} m there: its height above touchdown, at most {clearance_m:g} m"
            lag = f" as flown, its climb {limits.climb_lag_s:g} s behind its line (TECS_HDEM_TCONST)" if (
                leg.gradient > 0 and limits.climb_lag_s > 0 and leg.kind != "landing") else ""  # fmt: skip
            result.problems.append(
                f"{name} passes {leg.short_clearance_m:.1f} m above terrain{lag} (needs {needs}){wind}"
            )
        if leg.zone_m > 0:
            result.problems.append(f"{name} flies {leg.zone_m:.0f} m inside danger zones")
        if not leg.gradient_ok:
            what = "climbs" if leg.gradient > 0 else "sinks"
            result.problems.append(
                f"{name} {what} at {100 * abs(leg.gradient):.0f} % (limit {100 * leg.gradient_limit:.0f} %{wind})"
            )
        if not leg.turn_ok and leg.turn_needed_m >= fp.REVERSAL_M:
            result.problems.append(f"{name} ends in a reversal (a hairpin) that no leg has room to turn in")
        elif not leg.turn_ok:
            need = leg.run_m - leg.turn_room_m + leg.turn_needed_m
            result.problems.append(
                f"{name} is too short for the turns (and climb-out) at its ends: they need {need:.0f} m of its "
                f"{leg.run_m:.0f} m{wind}"
            )
    relative = [it for it in items[1:] if it.frame in RELATIVE_FRAMES and it.command in ALTITUDE_COMMANDS]
    lowest = min(relative, key=lambda it: it.alt_m, default=None)
    if lowest is not None and lowest.alt_m < 0:
        result.below_home = (float(lowest.alt_m), lowest.seq)
    if any(it.frame in TERRAIN_FRAMES for it in items[1:]):
        # ArduPlane flies frame-10 altitudes only with TERRAIN_ENABLE and terrain data for the
        # route; without it, it refuses the items at upload or flies them above home
        as_home = [
            dataclasses.replace(it, frame=Frame.GLOBAL_RELATIVE_ALT) if k and it.frame in TERRAIN_FRAMES else it
            for k, it in enumerate(items)
        ]
        result.fallback = check_mission(as_home, terrain, zones_m, limits, clearance_m, rally=rally,
                                        failsafe_clearance_m=failsafe_clearance_m, failsafe=failsafe)  # fmt: skip
    return result


def wind_text(limits: VehicleLimits) -> str:
    """The wind a verdict holds in, as a refusal names it ("" in calm air)."""
    if not limits.wind_mps:
        return ""
    where = "any direction" if limits.wind_any_direction else f"{limits.wind_from_deg:03.0f} deg"
    return f" in the {limits.wind_mps:g} m/s wind from {where}"


def _judge_failsafe(result: MissionCheck, flight: FlownPath, terrain: TerrainGrid, zones_m, rally, clearance_m,
                    strict: bool) -> None:  # fmt: skip
    from .errors import InputError
    from .failsafe import FAILSAFE_SHARE, judge_failsafe
    from .rally import rally_points_amsl

    need = FAILSAFE_SHARE * result.clearance_m if clearance_m is None else clearance_m
    if isinstance(need, bool) or not isinstance(need, (int, float)) or not 0 <= need <= 10_000:
        raise InputError(f"the failsafe clearance must be a number from 0 to 10000 m, got {shown(need)}")
    points = rally_points_amsl(rally, result.home_alt_m)
    rally_m = np.array([[*terrain.frame.to_local(lat, lon), alt] for lat, lon, alt in points], float).reshape(-1, 3)
    result.failsafe = fs = judge_failsafe(flight, ground_of(terrain), zones_m, result.limits, float(need), rally_m)
    if fs.ok:
        result.notes.append(fs.line())
    elif strict:
        result.problems.append(f"--strict-failsafe: {fs.line()}")


def _loiters_widened(result: MissionCheck, mission, flight: FlownPath) -> None:
    """A note for each loiter the aircraft cannot hold on its radius in this air: it is judged
    (and flown) on the turn radius there."""
    for j, r in enumerate(flight.radius):
        if 0 < r < flight.turn_r[j] - 0.5:
            result.notes.append(
                f"item {mission.at[j].seq}: the {r:.0f} m loiter cannot be held at this airspeed, altitude and wind: "
                f"it is flown, and checked, on a {flight.turn_r[j]:.0f} m circle"
            )


def warning_lines(result: MissionCheck) -> list[str]:
    """What a pilot must know about a mission that passes or fails alike: each a line, for every
    command (``plan``, ``check``, ``upload``) to print."""
    unsafe = None if result.failsafe is None or result.failsafe.ok else result.failsafe.line()
    return [line for line in (fallback_line(result), below_home_line(result), unsafe) if line]


def below_home_line(result: MissionCheck) -> str | None:
    """Above-home altitudes below home, in one line (None: there are none)."""
    if result.below_home is None:
        return None
    alt_m, seq = result.below_home
    return (
        f"above-home (frame 3) altitudes go down to {alt_m:.0f} m (item {seq}): ArduPlane measures them from "
        "the home it sets where it arms, so armed anywhere but this mission's home every altitude moves with it"
    )


def fallback_line(result: MissionCheck) -> str | None:
    """What a terrain-frame mission does on a vehicle without terrain data, in one line (None: no such items)."""
    fb = result.fallback
    if fb is None:
        return None
    head = (
        "above-terrain (frame 10) items need ArduPlane's terrain support (TERRAIN_ENABLE 1 and terrain data loaded "
        "for the whole route); without it they are refused or flown above home, and then the mission"
    )
    if fb.ok:
        return f"{head} still passes (clears the terrain by {fb.min_clearance_m:.1f} m)"
    more = f" and {len(fb.problems) - 1} more" if len(fb.problems) > 1 else ""
    return f"{head} FAILS: {fb.problems[0]}{more}"
