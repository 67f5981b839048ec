"""``mavplan simulate``: fly a mission in JSBSim under the simulated ArduPlane, and judge the flight.

:func:`simulate_mission` checks the mission as ``check`` does (the model it is compared with),
flies it once or as a sweep of winds and turbulence seeds (:func:`flight_variants`, on the
process pool: :func:`fly`), and judges each track (:func:`mavplan.sim.judge.judge_track`)
against the DEM's own pixels and the zones. The worst flight is the one with the least margin
over the terrain; a zone entered, a crash or a track off the DEM is worse than any margin.

Every flight is reproducible: its wind, turbulence and seed are in its :class:`Conditions`,
and a worker gets the terrain as arrays (:class:`~mavplan.terrain_io.RawPixels`), never a
file handle.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

from ..check import MissionCheck
from ..errors import InputError
from ..mission import Command, MissionItem
from ..terrain import TerrainGrid
from ..vehicle import VehicleLimits
from . import TURBULENCE_LEVELS as TURBULENCE
from .judge import FlightVerdict, judge_track, landing_of
from .track import SAMPLE_HZ, Track, TrackRecorder, write_track  # noqa: F401  (write_track: the writers' API)

#: the loiter at the mission's end (the goal's, or RTL's over home) is flown this many full circles
END_CIRCLES = 2
#: how far around the route the terrain is held for the flight, metres (it may stray, turn wide, return)
TERRAIN_MARGIN_M = 3000.0


@dataclass(frozen=True)
class Conditions:
    """The air one flight is flown in: a steady wind (m/s, from degrees true), turbulence, its seed."""

    wind_mps: float = 0.0
    wind_from_deg: float = 0.0
    turbulence: str | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.wind_mps) and 0 <= self.wind_mps <= 50):
            raise InputError(f"a simulated wind must be 0-50 m/s, got {self.wind_mps}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < 2**31:
            raise InputError(f"a flight's seed must be a whole number from 0 to 2147483647, got {self.seed}")
        if not math.isfinite(self.wind_from_deg):
            raise InputError("a simulated wind needs its direction (--wind SPEED@FROM_DEG), or use --wind-sweep")
        if self.turbulence not in (None, *TURBULENCE):
            raise InputError(f"--turbulence must be one of {', '.join(TURBULENCE)}, got {self.turbulence!r}")

    @property
    def text(self) -> str:
        wind = f"wind {self.wind_mps:g} m/s from {self.wind_from_deg % 360:03.0f}" if self.wind_mps else "calm"
        turb = f", {self.turbulence} turbulence (seed {self.seed})" if self.turbulence else ""
        return wind + turb


def flight_variants(
    base: Conditions, sweep_mps: float | None = None, directions: int = 8, runs: int = 1
) -> list[Conditions]:
    """The flights of a sweep: ``directions`` winds of ``sweep_mps`` evenly round the compass (from
    north), each flown ``runs`` times with turbulence seeds ``base.seed``, ``base.seed + 1``, ..."""
    if not 1 <= directions <= 360:
        raise InputError(f"--directions must be 1-360, got {directions}")
    if not 1 <= runs <= 1000:
        raise InputError(f"--runs must be 1-1000, got {runs}")
    winds = [(base.wind_mps, base.wind_from_deg)]
    if sweep_mps is not None:
        winds = [(sweep_mps, 360.0 * k / directions) for k in range(directions)]
    if base.seed + runs - 1 >= 2**31:
        raise InputError(f"--seed {base.seed} with --runs {runs} goes past the largest seed, 2147483647")
    return [replace(base, wind_mps=w, wind_from_deg=d, seed=base.seed + r) for w, d in winds for r in range(runs)]


def flights_for(
    limits: VehicleLimits, *, turbulence: str | None = None, seed: int = 0, sweep_mps: float | None = None,
    directions: int = 8, runs: int = 1,
) -> list[Conditions]:  # fmt: skip
    """The flights to fly: in the limits' wind (which needs a direction: a wind "from any direction" is
    flown only as a sweep), or a sweep of ``sweep_mps`` from ``directions`` directions; ``runs`` each."""
    wind_dir = limits.wind_from_deg
    if limits.wind_mps and math.isnan(wind_dir) and sweep_mps is None:
        raise InputError("a flight needs the wind's direction: --wind SPEED@FROM_DEG, or --wind-sweep SPEED")
    base = Conditions(limits.wind_mps, 0.0 if math.isnan(wind_dir) else wind_dir,
                      turbulence.lower() if turbulence else None, seed)  # fmt: skip
    return flight_variants(base, sweep_mps, directions, runs)


@dataclass(frozen=True)
class FlightJob:
    """Everything one flight needs, picklable for a worker."""

    items: tuple[MissionItem, ...]
    rally: tuple[MissionItem, ...]
    params: dict
    conditions: Conditions
    isa_dev_k: float
    terrain: object  # RawPixels
    aircraft: str | None = None
    t_max_s: float = 3600.0
    end_circles: int = END_CIRCLES


def fly(job: FlightJob) -> Track:
    """Fly one mission in JSBSim from the launch at home to its end (landed, the end's loiter held
    for ``end_circles``, a crash, or ``t_max_s``): :func:`mavplan.sim.plane.fly_items`, as a track at
    :data:`~mavplan.sim.track.SAMPLE_HZ`."""
    from .plane import fly_items

    c = job.conditions
    try:
        flight = fly_items(
            list(job.items), params=job.params, aircraft=job.aircraft, terrain_amsl=job.terrain,
            wind=(c.wind_mps, c.wind_from_deg), turbulence=c.turbulence, seed=c.seed, isa_dev_k=job.isa_dev_k,
            rally=list(job.rally), end_circles=job.end_circles, t_max_s=job.t_max_s,
        )  # fmt: skip
    except KeyboardInterrupt as exc:  # the track so far goes with it: :func:`interrupted_track`
        if getattr(exc, "flight", None) is not None:
            exc.track = _track_of(exc.flight)
        raise
    return _track_of(flight)


def interrupted_track(exc: BaseException) -> Track | None:
    """The track so far of a flight that Ctrl-C cut short in this process (None: none was flying here)."""
    return getattr(exc, "track", None)


def _track_of(flight) -> Track:
    rec = TrackRecorder()
    for s, seq in zip(flight.states, flight.seqs):
        rec.add(s.t_s, s, seq)
    for t, text in flight.events:
        rec.event(t, text)
    return rec.track(flight.ending)


@dataclass
class Simulation:
    """One flight and its verdict."""

    conditions: Conditions
    track: Track
    verdict: FlightVerdict


@dataclass
class SimulationReport:
    """The check the flights are compared with, and every flight (the worst first in :attr:`worst`)."""

    check: MissionCheck
    terrain: TerrainGrid
    flights: list[Simulation] = field(default_factory=list)

    @property
    def worst(self) -> Simulation:
        return min(self.flights, key=_badness)

    @property
    def ok(self) -> bool:
        return all(f.verdict.ok for f in self.flights)

    def summary(self) -> dict:
        w = self.worst
        return {
            "ok": self.ok,
            "flights": len(self.flights),
            "worst": {"conditions": w.conditions.text, **w.verdict.summary()},
            "each": [
                {
                    "conditions": f.conditions.text,
                    "ok": f.verdict.ok,
                    "lowest_margin_m": None if f.verdict.lowest is None else f.verdict.lowest.margin_m,
                    "closest_zone_m": min((z.closest_m for z in f.verdict.zones), default=None),
                    "ending": f.track.ending,
                }
                for f in self.flights
            ],  # fmt: skip
        }


def _badness(f: Simulation) -> tuple:
    """Failing before passing, then the least margin: over the terrain, the take-off surface or a zone."""
    v = f.verdict
    margins = [x.margin_m for x in (v.lowest, v.climb_out) if x is not None]
    margins += [z.closest_m for z in v.zones]
    return (v.ok, min(margins, default=math.inf))


#: limits no option sets: the file's values stand as they are (a loiter radius's sign is its direction,
#: which :func:`mavplan.sim.params.sim_params` reads and the planner's limits drop)
FILE_ONLY = frozenset({"WP_LOITER_RAD", "RTL_RADIUS"})


def flight_params(file_params: dict | None, limits: VehicleLimits) -> dict:
    """The parameters the simulated autopilot reads: the file's, then the limits the planner used
    (the options win over the file there too)."""
    out = dict(file_params or {})
    out.update({name: value for name, value in limits.as_params().items() if name not in FILE_ONLY})
    return out


def flight_time_bound_s(items: Sequence[MissionItem], params: dict, limits: VehicleLimits, wind_mps: float) -> float:
    """A generous bound on the flight (:func:`mavplan.sim.plane.default_t_max_s`: its legs, timed loiters and
    the end's circles), stretched for the slowest ground speed into a headwind."""
    from .plane import default_t_max_s

    slow = max(limits.airspeed_mps - wind_mps, 0.25 * limits.airspeed_mps)
    return default_t_max_s(items, params, END_CIRCLES) * limits.airspeed_mps / slow


def simulate_mission(
    items: Sequence[MissionItem],
    dem,
    *,
    zones: Sequence = (),
    params: dict | None = None,
    limits: VehicleLimits | None = None,
    clearance_m: float = 50.0,
    rally: Sequence[MissionItem] = (),
    flights: Sequence[Conditions] = (Conditions(),),
    aircraft: str | None = None,
    dem_crs: str | None = None,
    dem_band: int | None = None,
    workers: int | None = None,
    check: tuple[MissionCheck, TerrainGrid] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SimulationReport:
    """Check ``items`` on the DEM (the model; or take ``check``, a ``(MissionCheck, TerrainGrid)``
    already made for them), fly each of ``flights`` and judge every track.

    ``params``: the ArduPilot parameter file's values, read by the simulated autopilot as by the
    planner (``limits`` are the planner's, from the same file and the options).

    Raises:
        InputError, DEMError: a mission, DEM or condition that cannot be flown or judged.
    """
    from ..check_dem import check_against_dem
    from ..dem import mosaic_of
    from ..executors import map_jobs
    from ..terrain_io import RawPixels

    limits = limits or VehicleLimits()
    items = list(items)
    if not any(it.command == Command.NAV_TAKEOFF for it in items[1:]):
        raise InputError("the simulator launches with NAV_TAKEOFF: the mission has none (ArduPlane would not "
                         "take off in AUTO without it)")  # fmt: skip
    with mosaic_of(dem, dem_crs, dem_band=dem_band) as mosaic:
        if check is None:
            check = check_against_dem(items, mosaic, zones=zones, limits=limits, clearance_m=clearance_m,
                                      rally=rally)  # fmt: skip
        result, terrain = check
        if result.flight is None:
            raise InputError("the mission has no leg to fly")
        lat, lon = terrain.frame.to_geo(result.flight.pts[:, 0], result.flight.pts[:, 1])
        pixels = RawPixels(mosaic, lat, lon, TERRAIN_MARGIN_M)
        wind = max((c.wind_mps for c in flights), default=0.0)
        t_max = flight_time_bound_s(items, dict(params or {}), limits, wind)
        jobs = [FlightJob(tuple(items), tuple(rally), dict(params or {}), c, result.limits.isa_dev_k, pixels,
                          aircraft, t_max) for c in flights]  # fmt: skip
        tracks = map_jobs(fly, jobs, workers=workers if len(jobs) > 1 else 1, progress=progress)
        report = SimulationReport(result, terrain)
        landing = landing_of(items, pixels)
        for c, track in zip(flights, tracks):
            verdict = judge_track(track, result, terrain, pixels, zones, landing=landing)
            report.flights.append(Simulation(c, track, verdict))
    return report
