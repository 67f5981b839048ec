"""Judging a flown track (simulated or a vehicle's) by ``check``'s rules, against the raw DEM pixels.

:func:`judge_track` takes a whole :class:`~mavplan.sim.track.Track` and the mission's
:class:`~mavplan.check.MissionCheck` and reports, as :class:`FlightVerdict`:

* the lowest height over the DEM's own pixels (:class:`mavplan.terrain_io.RawPixels`, not
  the planner's grid) at every sample, where, when and under which item; each sample needs the
  clearance, except the climb-out, which needs the take-off surface's
  (:data:`~mavplan.flightpath.TAKEOFF_SURFACE` of its distance from home, up to the clearance,
  nothing over its first :data:`~mavplan.flightpath.TAKEOFF_RUN_CELLS` cells), and a landing
  approach, whose clearance tapers with its height above touchdown as the check's does (its
  last :data:`~mavplan.flightpath.LANDING_FINAL_M` not judged);
* each zone's closest approach (geodesic, pyproj), negative inside;
* the lateral and vertical deviation from the flown path ``check`` judged
  (:func:`mavplan.flown.trace`): each sample against the part of the model for the item it
  flies (a turn belongs to the legs on both sides; inside a cut corner's triangle counts as on
  it; a loiter that climbs allows its altitude band), p50, p95 and max;
* flight time and distance, the gaps in the samples, how it ended;

and ``problems``, in ``check``'s words, that make it fail. :class:`LiveJudge` is the same rule
one sample at a time, for ``mavplan fly``: a warning the moment the aircraft is below the
clearance over the DEM or strays from the model by more than a tolerance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from pyproj import Geod
from scipy.spatial import cKDTree

from .. import flightpath as fp
from ..check import MissionCheck
from ..flown import Trace, trace
from ..terrain import TerrainGrid
from ..terrain_io import RawPixels
from ..zones import DangerZone
from .state import AircraftState
from .track import Track

GEOD = Geod(ellps="WGS84")
#: how far the live judge lets the aircraft stray from the model before a warning, metres
TOLERANCE_M = 30.0
#: the model's points looked at around each sample (where parts of it overlap)
NEIGHBOURS = 16


@dataclass
class Lowest:
    """The sample with the least margin over what it needs above the DEM's pixels."""

    height_m: float
    needed_m: float
    t_s: float
    lat_deg: float
    lon_deg: float
    seq: int

    @property
    def margin_m(self) -> float:
        return self.height_m - self.needed_m


@dataclass
class ZoneApproach:
    name: str
    #: the closest the track came to the zone's edge (negative: that far inside)
    closest_m: float
    t_s: float
    lat_deg: float
    lon_deg: float
    seq: int


@dataclass
class Deviation:
    """Distances of the samples from the model, metres: lateral (>= 0), vertical (signed: above > 0)."""

    lateral: tuple[float, float, float]
    vertical: tuple[float, float, float]
    #: where the largest lateral deviation was: t_s, lat, lon, seq
    worst_lateral_at: tuple[float, float, float, int] = (0.0, 0.0, 0.0, 0)
    worst_vertical_at: tuple[float, float, float, int] = (0.0, 0.0, 0.0, 0)
    #: the vertical deviations below the model only (the side that eats the clearance), as magnitudes
    below: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def summary(self) -> dict:
        keys = ("p50", "p95", "max")
        return {"lateral_m": dict(zip(keys, self.lateral)), "vertical_m": dict(zip(keys, self.vertical)),
                "below_m": dict(zip(keys, self.below))}  # fmt: skip


@dataclass
class FlightVerdict:
    """What the flight shows (see the module docstring); ``problems`` lists what fails."""

    track: Track
    clearance_m: float
    lowest: Lowest | None
    #: the lowest height over the pixels of the climb-out (where the take-off surface applies)
    climb_out: Lowest | None
    zones: list[ZoneApproach]
    deviation: Deviation | None
    distance_m: float
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    #: per sample: height over the DEM's pixel, what it needs there, lateral and vertical deviation
    height_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    needed_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lateral_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    vertical_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def ok(self) -> bool:
        return not self.problems

    def summary(self) -> dict:
        """The verdict as plain data for ``--json`` (non-finite values as None)."""
        from ..fileio import json_ready

        def low(x: Lowest | None):
            if x is None:
                return None
            return {"height_m": x.height_m, "needed_m": x.needed_m, "margin_m": x.margin_m, "t_s": x.t_s,
                    "lat": x.lat_deg, "lon": x.lon_deg, "item": x.seq}  # fmt: skip

        t = self.track
        return json_ready(
            {
                "ok": self.ok,
                "problems": list(self.problems),
                "notes": list(self.notes),
                "ending": t.ending,
                "flight_time_s": t.duration_s,
                "distance_m": self.distance_m,
                "samples": len(t),
                "gaps": [{"from_s": a, "to_s": b} for a, b in t.gaps],
                "required_clearance_m": self.clearance_m,
                "lowest": low(self.lowest),
                "climb_out": low(self.climb_out),
                "zones": [
                    {
                        "name": z.name,
                        "closest_m": z.closest_m,
                        "t_s": z.t_s,
                        "lat": z.lat_deg,
                        "lon": z.lon_deg,
                        "item": z.seq,
                    }
                    for z in self.zones
                ],  # fmt: skip
                "deviation": None if self.deviation is None else self.deviation.summary(),
            }
        )


class ModelMatch:
    """The model's trace, and for each mission item the part of it the aircraft flies then."""

    def __init__(self, check: MissionCheck, terrain: TerrainGrid, step_m: float = 2.0):
        self.frame = terrain.frame
        self.trace: Trace = trace(check.flight, step_m, check.limits)
        self.step_m = step_m
        self.seqs = np.asarray(check.flight_seqs, int)
        self._trees: dict[int, tuple[cKDTree | None, np.ndarray, np.ndarray]] = {}

    def flown_index(self, seq: np.ndarray) -> np.ndarray:
        """The flown point each sample flies towards, from its active item."""
        j = np.searchsorted(self.seqs, np.asarray(seq), side="left")
        return np.clip(j, 0, len(self.seqs) - 1)

    def _part(self, j: int):
        if j not in self._trees:
            tr = self.trace
            last = len(self.seqs) - 1
            hi = last if j >= last else j
            pick = np.flatnonzero((tr.tag_lo <= hi) & (tr.tag_hi >= j))
            tri = np.flatnonzero((tr.corner_tag[:, 0] <= hi) & (tr.corner_tag[:, 1] >= j))
            self._trees[j] = (cKDTree(tr.xy[pick]) if len(pick) else None, pick, tri)
        return self._trees[j]

    def deviation(self, x: np.ndarray, y: np.ndarray, z: np.ndarray, seq: np.ndarray):
        """Lateral and vertical deviation of samples (local x, y, z AMSL) from the model."""
        lateral, vertical = np.full(len(x), np.nan), np.full(len(x), np.nan)
        js = self.flown_index(seq)
        tr = self.trace
        for j in np.unique(js):
            idx = np.flatnonzero(js == j)
            tree, pick, tri = self._part(int(j))
            if tree is None:
                continue
            # where parts of the model overlap (a climb-out under the way back over home, a loiter over a leg),
            # the vertical deviation is from the points as near as the nearest, within two trace steps: the
            # aircraft is below the model only if it is below all of them
            kk = min(NEIGHBOURS, len(pick))
            d, k = tree.query(np.column_stack([x[idx], y[idx]]), k=kk)
            d, k = d.reshape(len(idx), kk), k.reshape(len(idx), kk)
            zi = z[idx][:, None]
            sign = np.where(zi > tr.z_hi[pick[k]], zi - tr.z_hi[pick[k]],
                            np.where(zi < tr.z_lo[pick[k]], zi - tr.z_lo[pick[k]], 0.0))  # fmt: skip
            near_enough = d <= d[:, :1] + 2.0 * self.step_m
            # at or above some part: the least above it; below them all: the least below
            above = np.where(near_enough & (sign >= 0.0), sign, np.inf)
            below = np.where(near_enough & (sign < 0.0), -sign, np.inf)
            best = np.where(np.isfinite(above.min(axis=1)), np.argmin(above, axis=1), np.argmin(below, axis=1))
            rows = np.arange(len(idx))
            near = pick[k[rows, best]]
            d = d[:, 0]  # the lateral deviation: from the nearest part of the model
            lo, hi = tr.z_lo[near], tr.z_hi[near]
            for t in tri:  # inside a cut corner's triangle: on the model, within its altitudes
                inside = _in_triangle(tr.corners[t], x[idx], y[idx])
                d = np.where(inside, 0.0, d)
                lo = np.where(inside, np.minimum(lo, tr.corner_z[t, 0]), lo)
                hi = np.where(inside, np.maximum(hi, tr.corner_z[t, 1]), hi)
            lateral[idx] = d
            zi = z[idx]
            vertical[idx] = np.where(zi > hi, zi - hi, np.where(zi < lo, zi - lo, 0.0))
        return lateral, vertical


def _in_triangle(tri: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    (ax, ay, bx, by, cx, cy) = tri
    d1 = (bx - ax) * (y - ay) - (by - ay) * (x - ax)
    d2 = (cx - bx) * (y - by) - (cy - by) * (x - bx)
    d3 = (ax - cx) * (y - cy) - (ay - cy) * (x - cx)
    return ((d1 >= 0) & (d2 >= 0) & (d3 >= 0)) | ((d1 <= 0) & (d2 <= 0) & (d3 <= 0))


def needed_heights(
    track_xy: tuple[np.ndarray, np.ndarray], seq: np.ndarray, alt_m: np.ndarray, check: MissionCheck,
    terrain: TerrainGrid, landing_seqs: Sequence[int] = (), touchdown_m: float = math.nan,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """What each sample needs above the DEM, metres (NaN: not judged), and whether it is in the climb-out.

    The climb-out (until the take-off surface first reaches the clearance, or the aircraft leaves
    its first item) needs :data:`~mavplan.flightpath.TAKEOFF_SURFACE` of its distance from home,
    nothing over its first cells; a landing approach the clearance tapered by its height above
    touchdown; everything else the clearance.
    """
    clearance = check.clearance_m
    x, y = track_xy
    home = check.flight.home
    out = np.hypot(x - home[0], y - home[1])
    surface = fp.TAKEOFF_SURFACE * out
    first = check.flight_seqs[0] if check.flight_seqs else 0
    # the climb-out lasts while the surface is below the clearance, from the launch on
    past = np.cumsum((surface >= clearance) | (seq > first)) > 0
    climbing = ~past
    needed = np.where(climbing, np.minimum(surface, clearance), clearance)
    needed = np.where(climbing & (out <= terrain.cell_m * fp.TAKEOFF_RUN_CELLS), np.nan, needed)
    if len(landing_seqs) and math.isfinite(touchdown_m):
        landing = np.isin(seq, list(landing_seqs))
        above = alt_m - touchdown_m
        taper = np.where(above <= fp.LANDING_FINAL_M, np.nan, np.minimum(clearance, above))
        needed = np.where(landing, taper, needed)
    return needed, climbing


def landing_of(items: Sequence, pixels: RawPixels) -> tuple[list[int], float]:
    """A mission's NAV_LAND items and the touchdown's altitude AMSL (the DEM's pixel under the first landing;
    NaN: none), for :func:`needed_heights`' tapered approach."""
    from ..mission import Command

    land = [it for it in items if it.command == Command.NAV_LAND]
    return [it.seq for it in land], (pixels.at(land[0].lat_deg, land[0].lon_deg) if land else math.nan)


def judge_track(
    track: Track,
    check: MissionCheck,
    terrain: TerrainGrid,
    pixels: RawPixels,
    zones: Sequence[DangerZone] = (),
    *,
    landing: tuple[Sequence[int], float] = ((), math.nan),
) -> FlightVerdict:
    """Judge a flown ``track`` by the rules ``check`` applied to the mission (``check``, on ``terrain``),
    against the DEM's own ``pixels`` (:class:`~mavplan.terrain_io.RawPixels` around the route) and the ``zones``.

    ``landing``: the NAV_LAND items' seqs and the touchdown altitude AMSL (its approach tapers the
    clearance as the check's does).
    """
    clearance = check.clearance_m
    if len(track) == 0:
        return FlightVerdict(track, clearance, None, None, [], None, 0.0, problems=["the flight has no samples"])
    lat, lon, alt, seq, t = track.lat_deg, track.lon_deg, track.alt_m, track.seq, track.t_s
    ground = pixels.many(lat, lon)
    height = alt - ground
    x, y = terrain.frame.to_local(lat, lon)
    x, y = np.asarray(x, float), np.asarray(y, float)
    needed, climbing = needed_heights((x, y), seq, alt, check, terrain, *landing)
    verdict = FlightVerdict(track, clearance, None, None, [], None, 0.0, height_m=height, needed_m=needed)

    def lowest_of(mask: np.ndarray) -> Lowest | None:
        ok = mask & np.isfinite(needed) & np.isfinite(height)
        if not ok.any():
            return None
        k = int(np.flatnonzero(ok)[np.argmin((height - needed)[ok])])
        return Lowest(float(height[k]), float(needed[k]), float(t[k]), float(lat[k]), float(lon[k]), int(seq[k]))

    verdict.lowest = lowest_of(~climbing)
    verdict.climb_out = lowest_of(climbing)
    off = ~np.isfinite(ground)
    if off.any():
        k = int(np.flatnonzero(off)[0])
        verdict.problems.append(f"the flown track leaves the DEM at {lat[k]:.6f},{lon[k]:.6f} (t {t[k]:.1f} s, "
                                f"item {seq[k]})")  # fmt: skip
    for low, what in ((verdict.climb_out, "the flown climb-out"), (verdict.lowest, "the flown track")):
        if low is not None and low.margin_m < 0:
            verdict.problems.append(
                f"{what} passes {low.height_m:.1f} m above the terrain at {low.lat_deg:.6f},{low.lon_deg:.6f} "
                f"(t {low.t_s:.1f} s, item {low.seq}; needs {low.needed_m:.1f} m there)"
            )
    for n, z in enumerate(zones):
        _, _, dist = GEOD.inv(np.full(len(lat), z.lon_deg), np.full(len(lat), z.lat_deg), lon, lat)
        edge = np.asarray(dist) - z.radius_m
        k = int(np.argmin(edge))
        name = z.name or f"zone {n + 1}"
        verdict.zones.append(ZoneApproach(name, float(edge[k]), float(t[k]), float(lat[k]), float(lon[k]),
                                          int(seq[k])))  # fmt: skip
        if edge[k] < 0:
            verdict.problems.append(
                f"the flown track enters danger zone {name}, {-edge[k]:.0f} m inside at {lat[k]:.6f},{lon[k]:.6f} "
                f"(t {t[k]:.1f} s, item {seq[k]})"
            )
    if check.flight is not None:
        lateral, vertical = ModelMatch(check, terrain).deviation(x, y, alt, seq)
        verdict.lateral_m, verdict.vertical_m = lateral, vertical
        if np.isfinite(lateral).any():
            verdict.deviation = _deviation(lateral, vertical, t, lat, lon, seq)
    _, _, steps = GEOD.inv(lon[:-1], lat[:-1], lon[1:], lat[1:]) if len(t) > 1 else (0, 0, np.zeros(0))
    verdict.distance_m = float(np.sum(steps))
    if track.ending not in ("crashed", "end of mission", "landed"):  # e.g. a timeout: the rest never judged
        verdict.problems.append(f"the flight did not reach the mission's end ({track.ending or 'stopped'} at "
                                f"t {t[-1]:.1f} s, item {seq[-1]}): what follows was not flown")  # fmt: skip
    if track.ending == "crashed":
        verdict.problems.append(f"the aircraft flew into the terrain at {lat[-1]:.6f},{lon[-1]:.6f} "
                                f"(t {t[-1]:.1f} s, item {seq[-1]})")  # fmt: skip
    for a, b in track.gaps:
        verdict.notes.append(f"no sample from t {a:.1f} s to {b:.1f} s ({b - a:.1f} s): not judged there")
    return verdict


def _deviation(lateral, vertical, t, lat, lon, seq) -> Deviation:
    ok = np.isfinite(lateral)
    lat_d, ver_d = lateral[ok], np.abs(vertical[ok])
    kl = int(np.flatnonzero(ok)[np.argmax(lat_d)])
    kv = int(np.flatnonzero(ok)[np.argmax(ver_d)])

    def stats(a):
        return (float(np.percentile(a, 50)), float(np.percentile(a, 95)), float(a.max()))

    return Deviation(
        stats(lat_d), stats(ver_d),
        (float(t[kl]), float(lat[kl]), float(lon[kl]), int(seq[kl])),
        (float(t[kv]), float(lat[kv]), float(lon[kv]), int(seq[kv])),
        stats(np.maximum(-vertical[ok], 0.0)),
    )  # fmt: skip


class LiveJudge:
    """:func:`judge_track`'s rule one sample at a time (``mavplan fly``): :meth:`feed` returns warnings
    the moment the aircraft is lower than it needs over the DEM's pixels, inside a zone, or more than
    ``tolerance_m`` from the model; each once, until it is back within."""

    def __init__(self, check: MissionCheck, terrain: TerrainGrid, pixels: RawPixels, zones: Sequence[DangerZone] = (),
                 tolerance_m: float = TOLERANCE_M, landing: tuple[Sequence[int], float] = ((), math.nan)):  # fmt: skip
        self.check, self.terrain, self.pixels, self.zones = check, terrain, pixels, list(zones)
        self.landing = landing
        self.tolerance_m = tolerance_m
        self.match = ModelMatch(check, terrain) if check.flight is not None else None
        self._climbing = True
        self._state = {"low": False, "zone": False, "lateral": False, "vertical": False, "off": False}
        self.warned = 0

    def _once(self, key: str, bad: bool, text: str) -> list[str]:
        was, self._state[key] = self._state[key], bad
        if bad and not was:
            self.warned += 1
            return [text]
        return []

    def feed(self, t_s: float, s: AircraftState, seq: int) -> list[str]:
        lat, lon = np.array([s.lat_deg]), np.array([s.lon_deg])
        ground = self.pixels.at(s.lat_deg, s.lon_deg)
        x, y = self.terrain.frame.to_local(lat, lon)
        x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
        sq = np.array([seq])
        needed, climbing = needed_heights((x, y), sq, np.array([s.alt_m]), self.check, self.terrain, *self.landing)
        self._climbing = self._climbing and bool(climbing[0])
        # once past the climb-out it never returns (one sample alone cannot tell): the clearance, or a landing's taper
        need = float(needed[0]) if self._climbing or not climbing[0] else self.check.clearance_m
        where = f"at {s.lat_deg:.6f},{s.lon_deg:.6f} (t {t_s:.1f} s, item {seq})"
        out = self._once("off", not math.isfinite(ground), f"over no DEM data {where}: not judged there")
        if math.isfinite(ground) and math.isfinite(need):
            h = s.alt_m - ground
            out += self._once("low", h < need, f"{h:.1f} m above the terrain {where}, below the {need:.1f} m it needs")
        inside = [z.name or f"zone {n + 1}" for n, z in enumerate(self.zones)
                  if GEOD.inv(z.lon_deg, z.lat_deg, s.lon_deg, s.lat_deg)[2] < z.radius_m]  # fmt: skip
        out += self._once("zone", bool(inside), f"inside danger zone {', '.join(inside)} {where}")
        if self.match is not None:
            lateral, vertical = self.match.deviation(x, y, np.array([s.alt_m]), sq)
            if math.isfinite(lateral[0]):
                tol = self.tolerance_m
                out += self._once(
                    "lateral",
                    lateral[0] > tol,
                    f"{lateral[0]:.0f} m off the planned path {where} (tolerance {tol:g} m)",
                )
                out += self._once(
                    "vertical",
                    abs(vertical[0]) > tol,
                    f"{vertical[0]:+.0f} m from the planned altitude {where} (tolerance {tol:g} m)",
                )
        return out
