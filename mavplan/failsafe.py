"""The failsafe RTL from every point of the route, and the rally points that make it safe.

A lost link or a low battery switches ArduPlane to RTL wherever the aircraft is. RTL
(ArduPlane's ``mode_rtl.cpp``, ``altitude.cpp``; the "RTL Mode" and "Rally Points" pages) then

* turns for its destination at once: the nearest rally point if it lies within
  RALLY_LIMIT_KM (with RALLY_INCL_HOME 0, ArduPlane's default, even when home is nearer;
  with 1, the nearer of it and home), else home;
* flies straight there, towards the destination's altitude (RTL_ALTITUDE above home, or the
  rally point's own): below it, it climbs at once at the design climb; above it, it glides
  down in proportion to the distance (never more steeply than it can sink);
* loiters there at RTL_RADIUS (0: WP_LOITER_RAD), never tighter than the turn radius.

:func:`judge_failsafe` samples a flown path (:class:`~mavplan.flightpath.FlownPath`) every
:data:`SAMPLE_M` along its legs after the climb-out, and around its loiters, and judges the
RTL from each sample with the one geometry (:mod:`mavplan.flightpath`): the turn at the turn
radius towards the destination's side (either way where it lies dead astern), the straight
line from where the course points at it, and the loiter there, each with the failsafe
clearance and no zone. (ArduPlane's L1 guidance converges on the line from where RTL began
rather than flying the tangent exactly; within the turn radius of it.)
The air is the flown path's (:mod:`mavplan.air`).

:func:`place_rally` chooses the fewest rally points (greedily, from candidate loiters along
the route that are themselves safe) that make the RTL from every sample safe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from . import air
from . import flightpath as fp
from .flightpath import FlownPath, Ground
from .rally import choose_rally
from .vehicle import VehicleLimits

#: the failsafe is judged from a point of the route every this many metres
SAMPLE_M = 100.0
#: rally points are chosen from candidate loiters every this many metres along the route
CANDIDATE_M = 500.0
#: rally points placed at most (ArduPilot keeps more; a pilot reads a short list)
MAX_RALLY = 10
#: a failsafe RTL must keep this share of the mission's clearance (``--failsafe-clearance``
#: gives another): it is flown off the planned route, from wherever the failsafe strikes, and
#: the route's own clearance is for normal flight; a turn beside a route flown at exactly the
#: clearance always passes a little lower over the conservative surface
FAILSAFE_SHARE = 0.5
#: the RTL_ALTITUDE that clears the terrain is given to this many metres, rounded up
FIX_STEP_M = 10.0


@njit(cache=True, nogil=True)
def _samples(flight, step):
    """Points ``(S, 5)`` (x, y, z, course x, course y) every ``step`` along the legs after the
    climb-out, and 8 around each loiter circle, with the distance along the route of each ``(S,)``."""
    pts, kind, radius = flight.pts, flight.kind, flight.radius
    f = pts.shape[0]
    ex, ey, run = fp.climb_out_end(flight) if f >= 2 else (pts[0, 0], pts[0, 1], 0.0)
    n_max = 8 * f + 2
    for j in range(f - 1):
        n_max += int(np.sqrt((pts[j + 1, 0] - pts[j, 0]) ** 2 + (pts[j + 1, 1] - pts[j, 1]) ** 2) / step) + 2
    out = np.zeros((n_max, 5))
    along = np.zeros(n_max)
    n = 0
    s0 = 0.0
    at = np.zeros(f)  # each point's distance along the route
    for j in range(f - 1):
        at[j] = s0
        if kind[j + 1] == fp.RTL or kind[j + 1] == fp.LANDING:
            break  # the planned RTL (or landing) is judged as a leg already
        ax, ay, az = pts[j, 0], pts[j, 1], pts[j, 3]
        bx, by, bz = pts[j + 1, 0], pts[j + 1, 1], pts[j + 1, 2]
        d = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
        if d <= 0.0:
            continue
        ux, uy = (bx - ax) / d, (by - ay) / d
        start = 0.0
        if j == 0 and radius[0] <= 0.0:
            start = min(run, d)  # along the climb-out the aircraft is still climbing out
        m = int(np.ceil((d - start) / step))
        for q in range(m + 1):
            t = min(start + q * step, d)
            out[n, 0], out[n, 1] = ax + ux * t, ay + uy * t
            # (the first leg climbs or sinks from where the climb-out ends, as the flown path does)
            out[n, 2] = az + (bz - az) * ((t - start) / (d - start) if d > start else 1.0)
            out[n, 3], out[n, 4] = ux, uy
            along[n] = s0 + t
            n += 1
        s0 += d
        at[j + 1] = s0
    for j in range(1, f):
        if radius[j] <= 0.0 or kind[j] == fp.RTL:
            continue
        r = max(radius[j], flight.turn_r[j])
        z = min(pts[j, 2], pts[j, 3])
        for q in range(8):
            a = 2.0 * np.pi * q / 8.0
            out[n, 0], out[n, 1], out[n, 2] = pts[j, 0] + r * np.cos(a), pts[j, 1] + r * np.sin(a), z
            out[n, 3], out[n, 4] = np.sin(a), -np.cos(a)  # clockwise, as ArduPlane loiters unless told
            along[n] = at[j]
            n += 1
    return out[:n], along[:n]


@njit(cache=True, nogil=True)
def _rtl_line(leg, ground, zones, sx, sy, sz, dx, dy, target, air_vec, eas, clearance):
    """The straight line from ``s`` to the destination ``d`` at RTL's altitude profile."""
    m, k, grid = ground.dual, ground.known, ground.grid
    run = np.sqrt((dx - sx) ** 2 + (dy - sy) ** 2)
    if run <= 0.0:
        return
    ux, uy = (dx - sx) / run, (dy - sy) / run
    if target > sz:  # climbs at once at the design climb, then holds the altitude
        g = air.climb_gradient(air_vec, eas, target, ux, uy)
        reach = (target - sz) / g if g > 0.0 else 1e300
        if reach < run:
            cx, cy = sx + ux * reach, sy + uy * reach
            fp._walk(leg, m, k, grid, sx, sy, sz, cx, cy, target, clearance, -1e301, 0.0)
            fp._walk(leg, m, k, grid, cx, cy, target, dx, dy, target, clearance, -1e301, 0.0)
        else:
            fp._walk(leg, m, k, grid, sx, sy, sz, dx, dy, sz + g * run, clearance, -1e301, 0.0)
    else:  # glides down in proportion to the distance, reaching the altitude there (ArduPlane's glide
        # slope; where it cannot sink that fast it stays higher: the line is the lowest it flies)
        fp._walk(leg, m, k, grid, sx, sy, sz, dx, dy, target, clearance, -1e301, 0.0)
    leg[fp.ZONE] += fp._zone_length(sx, sy, dx, dy, run, zones)


@njit(cache=True, nogil=True)
def _towards(z, target, climb_g, sink_g, run):
    """The altitude ``run`` metres on from ``z``: climbing to ``target`` at ``climb_g``, or sinking
    to it no faster than ``sink_g`` (where the destination lies inside the turn circle)."""
    if target > z:
        return min(z + climb_g * run, target)
    return max(z - sink_g * run, target)


#: a destination within this angle of dead astern may be turned to either way: both are judged
EITHER_WAY_RAD = np.radians(10.0)


@njit(cache=True, nogil=True)
def _turn_then_line(leg, ground, zones, p, dest, side, r, climb_g, sink_g, air_vec, eas, clearance):
    """One way of turning for the destination: the arc of radius ``r`` from ``p`` on ``side`` (1:
    left, anticlockwise) until the course points at the destination, then the straight line there
    (the shortest path of a turn and a line; the whole circle where the destination lies inside
    it), climbing or sinking towards the destination's altitude all the way."""
    m, k, grid = ground.dual, ground.known, ground.grid
    px, py, pz, ux, uy = p[0], p[1], p[2], p[3], p[4]
    target = dest[2]
    cx, cy = px - side * uy * r, py + side * ux * r
    if not (fp._on_grid(grid, m.shape, cx - r, cy - r) and fp._on_grid(grid, m.shape, cx + r, cy + r)):
        leg[fp.OFF_DEM] = 1.0
        return
    a0 = np.arctan2(py - cy, px - cx)
    dx, dy = dest[0] - cx, dest[1] - cy
    d = np.sqrt(dx * dx + dy * dy)
    if d <= r:  # the destination is inside the circle: it circles, and is judged on the whole circle
        fp._arc(leg, m, k, grid, zones, cx, cy, r, a0, side * 2.0 * np.pi, pz,
                _towards(pz, target, climb_g, sink_g, 2.0 * np.pi * r), clearance)  # fmt: skip
        _rtl_line(leg, ground, zones, px, py, pz, dest[0], dest[1], target, air_vec, eas, clearance)
        return
    # the tangent point: where the course along the circle (anticlockwise for side 1) points at it
    beta, alpha = np.arctan2(dy, dx), np.arccos(r / d)
    a_t = beta - side * alpha
    sweep = (side * (a_t - a0)) % (2.0 * np.pi)
    run = sweep * r
    if target > pz:
        z_t = _towards(pz, target, climb_g, sink_g, run)
    else:  # the glide in proportion to the whole way, the turn and the line (its lowest)
        z_t = pz - (pz - target) * run / (run + np.sqrt(d * d - r * r))
    fp._arc(leg, m, k, grid, zones, cx, cy, r, a0, side * sweep, pz, z_t, clearance)
    _rtl_line(leg, ground, zones, cx + r * np.cos(a_t), cy + r * np.sin(a_t), z_t, dest[0], dest[1], target,
              air_vec, eas, clearance)  # fmt: skip


@njit(cache=True, nogil=True)
def rtl_from(leg, ground, zones, p, dest, air_vec, eas, clearance):
    """Judge RTL from ``p`` (x, y, z, course x, course y) to ``dest`` (x, y, altitude) into
    ``leg`` (:data:`~mavplan.flightpath.LEG_FIELDS`): the turn at the turn radius towards the
    side the destination lies on (both sides where it lies within :data:`EITHER_WAY_RAD` of dead
    astern), then the straight line to it (:func:`_turn_then_line`)."""
    px, py, pz, ux, uy = p[0], p[1], p[2], p[3], p[4]
    target = dest[2]
    r = air.turn_radius(air_vec, eas, max(pz, target))
    climb_g = air.climb_gradient(air_vec, eas, max(pz, target), 0.0, 0.0)
    sink_g = air.sink_gradient(air_vec, eas, pz, 0.0, 0.0)
    tx, ty = dest[0] - px, dest[1] - py
    cross, dot = ux * ty - uy * tx, ux * tx + uy * ty
    bearing = np.arctan2(cross, dot)  # of the destination, from the course: + on the left
    if abs(bearing) > np.pi - EITHER_WAY_RAD:
        for side in (-1.0, 1.0):
            _turn_then_line(leg, ground, zones, p, dest, side, r, climb_g, sink_g, air_vec, eas, clearance)
    else:
        side = 1.0 if bearing > 0 else -1.0
        _turn_then_line(leg, ground, zones, p, dest, side, r, climb_g, sink_g, air_vec, eas, clearance)


@njit(cache=True, nogil=True)
def judge_samples(samples, dests, which, ground, zones, air_vec, eas, clearance):
    """RTL from each sample to its destination (``dests[which[i]]``): the rows ``(S, LEG_FIELDS)``."""
    rows = np.zeros((samples.shape[0], fp.N_FIELDS))
    for i in range(samples.shape[0]):
        fp.reset_leg(rows[i])
        rtl_from(rows[i], ground, zones, samples[i], dests[which[i]], air_vec, eas, clearance)
    return rows


@njit(cache=True, nogil=True)
def loiter_row(ground, zones, cx, cy, z, r, clearance):
    """The loiter at a destination: its circle of radius ``r`` at ``z``."""
    row = np.zeros(fp.N_FIELDS)
    fp.reset_leg(row)
    m, k, grid = ground.dual, ground.known, ground.grid
    if not (fp._on_grid(grid, m.shape, cx - r, cy - r) and fp._on_grid(grid, m.shape, cx + r, cy + r)):
        row[fp.OFF_DEM] = 1.0
        return row
    fp._arc(row, m, k, grid, zones, cx, cy, r, 0.0, 2.0 * np.pi, z, z, clearance)
    return row


def _safe(row: np.ndarray) -> bool:
    return bool(fp.clearance_ok(row[fp.SHORTFALL]) and row[fp.ZONE] <= 0.0 and row[fp.OFF_DEM] <= 0.0)


@dataclass(frozen=True)
class Failsafe:
    """The failsafe RTL judged from every sample of the route."""

    #: distance along the route of each sample, and whether RTL from it is safe, its lowest
    #: height above the terrain, and the length it flies inside zones
    along_m: np.ndarray
    safe: np.ndarray
    clearance_m: np.ndarray
    zone_m: np.ndarray
    #: where the samples go: -1 home, else the rally point's index
    dest: np.ndarray
    required_m: float
    #: whether each sample's RTL leaves the area the DEM covers (it is then not safe)
    off_dem: np.ndarray
    #: the lowest RTL_ALTITUDE (in :data:`FIX_STEP_M`) that clears the terrain from the samples going home
    #: whose RTL any altitude up to 3000 m more clears, and how many those are (of how many too
    #: low): None where none is
    rtl_altitude_fix_m: float | None = None
    fixed: tuple[int, int] = (0, 0)
    #: rally points (x, y, z AMSL) it was judged with
    rally_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return bool(self.safe.all())

    def stretches(self) -> list[tuple[float, float]]:
        """The stretches of the route (from, to, metres along it) from which RTL is unsafe."""
        out: list[tuple[float, float]] = []
        for s, ok in zip(self.along_m, self.safe):
            if ok:
                continue
            if out and s - out[-1][1] <= SAMPLE_M + 1.0:
                out[-1] = (out[-1][0], float(s))
            else:
                out.append((float(s), float(s)))
        return out

    def summary(self) -> dict:
        """The verdict as plain data."""
        return {
            "ok": self.ok,
            "line": self.line(),
            "points": int(len(self.safe)),
            "unsafe_points": int((~self.safe).sum()),
            "unsafe_stretches_km": [[a / 1000, b / 1000] for a, b in self.stretches()],
            "required_clearance_m": self.required_m,
            "lowest_m": float(self.clearance_m.min()) if len(self.safe) else None,
            "rtl_altitude_fix_m": self.rtl_altitude_fix_m,
            "rally_points": int(len(self.rally_m)),
        }

    def line(self) -> str:
        """The verdict in one line, as ``plan``, ``check`` and ``upload`` print it."""
        n = len(self.safe)
        to = "home" if not len(self.rally_m) else f"home or {len(self.rally_m)} rally point(s)"
        if self.ok:
            lowest = float(self.clearance_m.min()) if n else math.inf
            return (
                f"failsafe RTL (to {to}) is safe from every point of the route ({n} points, every {SAMPLE_M:g} m; "
                f"lowest {lowest:.0f} m above the terrain)"
            )
        bad = ~self.safe
        parts = []
        stretches = self.stretches()
        where = ", ".join(f"km {a / 1000:.1f}-{b / 1000:.1f}" for a, b in stretches[:4])
        where += f" and {len(stretches) - 4} more" if len(stretches) > 4 else ""
        low = bad & (self.clearance_m < self.required_m)
        if low.any():
            lowest = float(self.clearance_m[low].min())
            parts.append(
                f"passes {lowest:.0f} m above the terrain (needs {self.required_m:g} m)"
                if lowest >= 0
                else f"hits the terrain ({-lowest:.0f} m below its top)"
            )
        if (self.zone_m[bad] > 0).any():
            parts.append(f"flies up to {float(self.zone_m[bad].max()):.0f} m inside danger zones")
        if (self.off_dem & bad).any():
            parts.append(f"from {int((self.off_dem & bad).sum())} of them leaves the area the DEM covers")
        fix = []
        if self.rtl_altitude_fix_m is not None:
            k, m = self.fixed
            fix.append(
                f"RTL_ALTITUDE {self.rtl_altitude_fix_m:.0f} m would clear the terrain"
                + ("" if k == m else f" from {k} of the {m} points too low (from the others, no altitude does)")
            )
        elif low.any():
            fix.append("no RTL_ALTITUDE clears the terrain")
        fix.append("--rally auto places rally points" if not len(self.rally_m) else "the rally points do not cover it")
        return (
            f"a failsafe RTL (to {to}) from {int(bad.sum())} of {n} points of the route ({where}) "
            + " and ".join(parts)
            + "; "
            + "; ".join(fix)
        )


def _destinations(samples: np.ndarray, home_m: np.ndarray, rally_m: np.ndarray, limits: VehicleLimits):
    """Where RTL goes from each sample: -1 home, else the rally point (:func:`mavplan.rally.choose_rally`)."""
    d = np.hypot(samples[:, None, 0] - rally_m[None, :, 0], samples[:, None, 1] - rally_m[None, :, 1])
    home = np.hypot(samples[:, 0] - home_m[0], samples[:, 1] - home_m[1])
    return choose_rally(d, home, limits.rally_limit_km, bool(limits.rally_incl_home))


def _home_dest(flight: FlownPath, limits: VehicleLimits) -> np.ndarray | None:
    """Home at RTL_ALTITUDE (None: RTL_ALTITUDE -1, each sample's own altitude)."""
    if limits.rtl_at_current_altitude:
        return None
    return np.array([flight.home[0], flight.home[1], flight.home[2] + limits.rtl_altitude_m])


def _judge(samples, flight, ground, zones, limits, clearance_m, rally_m) -> tuple[np.ndarray, np.ndarray]:
    """Each sample's RTL row and its destination (-1 home, else the rally point)."""
    which = _destinations(samples, flight.home, rally_m, limits)
    home = _home_dest(flight, limits)
    vec, eas = limits.air_vector(), limits.airspeed_mps
    rows = np.zeros((len(samples), fp.N_FIELDS))
    groups = [(-1, which < 0)] + [(q, which == q) for q in range(len(rally_m))]
    for q, mask in groups:
        if not mask.any():
            continue
        sub = np.ascontiguousarray(samples[mask])
        if q < 0 and home is None:  # RTL_ALTITUDE -1: home at the altitude each sample has
            dests = np.column_stack([np.full(len(sub), flight.home[0]), np.full(len(sub), flight.home[1]), sub[:, 2]])
            idx = np.arange(len(sub))
        else:
            dests = (home if q < 0 else rally_m[q])[None, :].copy()
            idx = np.zeros(len(sub), np.int64)
        rows[mask] = judge_samples(sub, dests, idx, ground, zones, vec, eas, float(clearance_m))
    # the loiter at each destination used
    r_loiter = limits.rtl_radius_m or limits.loiter_radius_m
    for q in sorted(set(which.tolist())):
        if q < 0 and home is None:
            continue
        c = home if q < 0 else rally_m[q]
        row = loiter_row(
            ground, zones, c[0], c[1], c[2], max(r_loiter, limits.turn_radius_at(c[2])), float(clearance_m)
        )
        if not _safe(row):
            mask = which == q
            rows[mask, fp.SHORTFALL] = np.maximum(rows[mask, fp.SHORTFALL], row[fp.SHORTFALL])
            rows[mask, fp.SHORT_CLEARANCE] = np.minimum(rows[mask, fp.SHORT_CLEARANCE], row[fp.SHORT_CLEARANCE])
            rows[mask, fp.MIN_CLEARANCE] = np.minimum(rows[mask, fp.MIN_CLEARANCE], row[fp.MIN_CLEARANCE])
            rows[mask, fp.ZONE] += row[fp.ZONE]
            rows[mask, fp.OFF_DEM] = np.maximum(rows[mask, fp.OFF_DEM], row[fp.OFF_DEM])
    return rows, which


def judge_failsafe(
    flight: FlownPath,
    ground: Ground,
    zones_m: np.ndarray,
    limits: VehicleLimits,
    clearance_m: float,
    rally_m: np.ndarray | None = None,
) -> Failsafe:
    """The failsafe RTL from every sample of ``flight`` (see the module docstring); ``rally_m``:
    rally points ``(R, 3)``, x, y and altitude AMSL in the flown path's frame."""
    zones = np.ascontiguousarray(zones_m, dtype=np.float64).reshape(-1, 3)
    rally = np.zeros((0, 3)) if rally_m is None else np.asarray(rally_m, float).reshape(-1, 3)
    samples, along = _samples(flight, SAMPLE_M)
    rows, which = _judge(samples, flight, ground, zones, limits, clearance_m, rally)
    safe = np.array([_safe(r) for r in rows], bool)
    off = rows[:, fp.OFF_DEM] > 0
    result = Failsafe(along, safe, rows[:, fp.MIN_CLEARANCE], rows[:, fp.ZONE], which, float(clearance_m), off,
                      rally_m=rally)  # fmt: skip
    low_home = (~safe) & (which < 0) & ~(rows[:, fp.SHORT_CLEARANCE] >= clearance_m)
    if low_home.any() and not limits.rtl_at_current_altitude:
        fix, k = _rtl_altitude_fix(samples[low_home], flight, ground, zones, limits, clearance_m)
        result = Failsafe(along, safe, rows[:, fp.MIN_CLEARANCE], rows[:, fp.ZONE], which, float(clearance_m), off,
                          fix, (k, int(low_home.sum())), rally)  # fmt: skip
    return result


def _rtl_altitude_fix(samples, flight, ground, zones, limits, clearance_m) -> tuple[float | None, int]:
    """The lowest RTL_ALTITUDE (in :data:`FIX_STEP_M`) from which the RTL home of those of these samples that
    any altitude up to 3000 m more clears does clear the terrain (RTL's altitude profile rises with
    RTL_ALTITUDE everywhere, so a bisection finds it), and how many those are (None, 0: none)."""
    from dataclasses import replace

    def clearing(alt_m: float, which: np.ndarray) -> np.ndarray:
        lim = replace(limits, rtl_altitude_m=alt_m)
        rows, _ = _judge(np.ascontiguousarray(which), flight, ground, zones, lim, clearance_m, np.zeros((0, 3)))
        return np.array([fp.clearance_ok(r[fp.SHORTFALL]) for r in rows], bool)

    lo, hi = limits.rtl_altitude_m, min(limits.rtl_altitude_m + 3000.0, 32767.0)
    fixable = samples[clearing(hi, samples)]  # (from the others the turn itself is too low)
    if not len(fixable):
        return None, 0
    for step in (100.0, 300.0, 1000.0):  # a bracket first: the altitude that clears is usually near
        if lo + step < hi and clearing(lo + step, fixable).all():
            hi = lo + step
            break
    while hi - lo > FIX_STEP_M:  # then to the RTL_ALTITUDE_STEP a pilot sets
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if clearing(mid, fixable).all() else (mid, hi)
    return float(math.ceil(hi / FIX_STEP_M) * FIX_STEP_M), len(fixable)


def place_rally(
    flight: FlownPath,
    ground: Ground,
    zones_m: np.ndarray,
    limits: VehicleLimits,
    clearance_m: float,
) -> tuple[np.ndarray, Failsafe]:
    """The fewest rally points ``(R, 3)`` (x, y, altitude AMSL) found greedily that make the
    failsafe RTL from every sample safe, and the failsafe judged with them.

    Candidates are loiters on the route every :data:`CANDIDATE_M`, at the route's altitude
    there rounded up to the whole metre above home a rally point carries, whose circle is
    itself clear of the terrain and the zones. Each round adds the candidate that makes the
    most samples safe (ArduPlane sends each sample to its nearest rally point, so a new point
    can also take samples away from a safe one); it stops when all are safe, when no candidate
    helps, or at :data:`MAX_RALLY`. Where it cannot make every sample safe, the failsafe
    returned says where (zones that no straight line to any candidate avoids are one case).
    """
    zones = np.ascontiguousarray(zones_m, dtype=np.float64).reshape(-1, 3)
    samples, along = _samples(flight, SAMPLE_M)
    base = judge_failsafe(flight, ground, zones, limits, clearance_m)
    if base.ok:
        return np.zeros((0, 3)), base
    home_z = flight.home[2]
    r_loiter = limits.rtl_radius_m or limits.loiter_radius_m
    every = max(int(round(CANDIDATE_M / SAMPLE_M)), 1)
    candidates = []
    for i in range(0, len(samples), every):
        x, y, z = samples[i, :3]
        z = home_z + math.ceil(z - home_z)  # whole metres above home
        r = max(r_loiter, limits.turn_radius_at(z))
        if _safe(loiter_row(ground, zones, x, y, z, r, float(clearance_m))):
            candidates.append((x, y, z))
    cand = np.array(candidates, float).reshape(-1, 3)
    vec, eas = limits.air_vector(), limits.airspeed_mps
    memo: dict[tuple[int, int], bool] = {}

    def safe_to(i: int, q: int) -> bool:  # RTL from sample i to candidate q
        key = (i, q)
        if key not in memo:
            row = judge_samples(samples[i : i + 1], cand[q : q + 1], np.zeros(1, np.int64), ground, zones, vec, eas,
                                float(clearance_m))[0]  # fmt: skip
            memo[key] = _safe(row)
        return memo[key]

    chosen: list[int] = []
    safe_now = base.safe.copy()
    home_safe = base.safe.copy()  # RTL home from each sample, as judged without rally points
    for _ in range(MAX_RALLY):
        if safe_now.all():
            break
        best, best_safe = None, safe_now
        for q in range(len(cand)):
            if q in chosen:
                continue
            which = _destinations(samples, flight.home, cand[[*chosen, q]], limits)
            trial = np.array(
                [home_safe[i] if w < 0 else safe_to(i, [*chosen, q][w]) for i, w in enumerate(which)], bool
            )
            if trial.sum() > best_safe.sum():
                best, best_safe = q, trial
        if best is None:
            break
        chosen.append(best)
        safe_now = best_safe
    rally = cand[chosen] if chosen else np.zeros((0, 3))
    result = judge_failsafe(flight, ground, zones, limits, clearance_m, rally)
    return rally, result
