"""ArduPlane's guidance, written for the simulator: L1 navigation and TECS height and speed control.

Both work in a local horizontal frame of metres, ``n`` north and ``e`` east, on the velocity
over the ground (so they fly in wind as ArduPlane does); angles are radians, bearings clockwise
from north. Positive lateral acceleration and roll turn right.

**L1** (Park, Deyst & How, *A New Nonlinear Guidance Logic for Trajectory Tracking*, 2004; the
parameters as ArduPlane documents them): a reference point on the path at the distance
``L1 = damping * period * V / pi`` ahead; the lateral acceleration towards it
``a = 4 damping^2 V^2 sin(eta) / L1``, ``eta`` the angle from the ground velocity to the line to
that point; and the roll that holds it in a level turn, ``atan(a / g)``, within the roll limit.

* a leg, from A to B: the reference point lies on the line; from further off than L1 the
  aircraft closes the line at 45 degrees, and from behind A (more than L1 away and outside the
  45-degree cone ahead of it) it flies to A first. A small integrator of the cross-track angle
  (NAVL1_XTRACK_I) trims out what the roll loop leaves;
* a loiter: captured by the L1 law aimed at the point where a line from the aircraft meets the
  circle tangentially in the loiter's direction (or, once that is nearer than L1, the circle's
  point L1 ahead), and held by a second-order law on the radial error, ``omega = 2 pi / period``
  (gains ``omega^2`` and ``2 damping omega``) on top of the centripetal acceleration ``V_t^2 / r``:
  L1 alone settles inside a circle wherever ``4 damping^2 != 2``, the hold does not. The capture
  gives way to the hold as soon as it turns less hard, or inside the circle;
* a heading, for the take-off and the flare.

**TECS** (total energy control, Lambregts 1983, as ArduPlane's TECS_* parameters describe it):
throttle controls the rate of the total specific energy ``g h + V^2 / 2``, pitch the balance
between its two parts, weighted by TECS_SPDWEIGHT (0: pitch holds height, 2: pitch holds speed).

* the height demand moves towards the target at most TECS_CLMB_MAX up and TECS_SINK_MAX down,
  then through a first-order lag of TECS_HDEM_TCONST; the climb-rate demand is its rate plus the
  height error over TECS_TIME_CONST, within the same limits. Where full throttle cannot keep up,
  the climb-rate limit is wound down towards what the aircraft climbs (and back up once it does),
  so the demand never runs away from the aircraft and bleeds its speed;
* the speed demand is the airspeed demand (EAS, AIRSPEED_CRUISE or DO_CHANGE_SPEED) as a true
  airspeed, within AIRSPEED_MIN (raised by the load factor in a turn, STALL_PREVENTION) and
  AIRSPEED_MAX, its rate limited to half the energy rate full throttle gives;
* throttle: TRIM_THROTTLE plus the demanded energy rate as a share of TECS_CLMB_MAX (up to
  THR_MAX) or TECS_SINK_MIN (down to THR_MIN), plus TECS_THR_DAMP on the energy rate error, an
  integrator (TECS_INTEG_GAIN) of the energy error, and TECS_RLL2THR for a turn's load factor;
* pitch: the flight-path angle that gives the demanded balance rate (its sensitivity to pitch is
  ``(w_h + w_v) g V``), TECS_PTCH_DAMP on the balance rate error, and an integrator of the balance
  error, which holds the trim angle of attack; within TECS_PITCH_MAX/MIN (PTCH_LIM_MAX/MIN_DEG
  where zero);
* underspeed: below the minimum airspeed at full throttle pitch holds speed alone at the minimum
  until 15 % above it;
* take-off: TKOFF_THR_MAX, pitch holding speed, at least the item's minimum pitch and at most
  PTCH_LIM_MAX_DEG; the height demand rides with the climb (capped at the target), so that height
  control takes over without a demand lagging below the aircraft;
* flare: THR_MIN, pitch holding the sink rate (TECS_LAND_SINK, brought in from the sink rate at
  the flare's start down to TECS_FLARE_HGT; TECS_LAND_DAMP, TECS_LAND_TCONST), between
  LAND_PITCH_DEG and TECS_LAND_PMAX.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from ..air import G_MPS2

HALF_PI = 0.5 * math.pi
#: the steepest angle at which a leg is closed from far off
CAPTURE_SIN = math.sin(math.radians(45.0))
#: the cross-track integrator runs within this angle of the line, and stays within its limit
XTRACK_I_WINDOW_RAD = math.radians(5.0)
XTRACK_I_LIMIT_RAD = 0.1


def wrap_pi(a: float) -> float:
    """An angle in -pi..pi."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class L1Controller:
    """L1 navigation: lateral acceleration and roll for a leg, a loiter circle or a heading.

    After each call: ``lat_accel_mps2``, ``roll_rad``, ``xtrack_m`` (right of the leg, or outside
    the circle, positive), ``l1_m``, ``nav_bearing_rad`` (where it steers) and ``on_circle``
    (a loiter is held, not captured).
    """

    def __init__(self, period_s: float, damping: float, xtrack_i_gain: float, roll_limit_rad: float) -> None:
        self.period_s = period_s
        self.damping = damping
        self.xtrack_i_gain = xtrack_i_gain
        self.roll_limit_rad = roll_limit_rad
        self.k_l1 = 4.0 * damping * damping
        omega = 2.0 * math.pi / period_s
        self.kx = omega * omega
        self.kv = 2.0 * damping * omega
        self.lat_accel_mps2 = 0.0
        self.roll_rad = 0.0
        self.xtrack_m = 0.0
        self.l1_m = 0.0
        self.nav_bearing_rad = 0.0
        self.on_circle = False
        self._xtrack_i = 0.0

    def l1_distance(self, ground_speed_mps: float) -> float:
        """The L1 distance at a ground speed."""
        return max(self.damping * self.period_s * ground_speed_mps / math.pi, 1.0)

    def reset(self) -> None:
        self._xtrack_i = 0.0

    def _roll(self, accel: float, roll_limit_rad: float | None) -> float:
        limit = self.roll_limit_rad if roll_limit_rad is None else roll_limit_rad
        self.lat_accel_mps2 = accel
        self.roll_rad = max(-limit, min(limit, math.atan(accel / G_MPS2)))
        return self.roll_rad

    def waypoint(
        self, pn: float, pe: float, vn: float, ve: float, an: float, ae: float, bn: float, be: float, dt_s: float,
        roll_limit_rad: float | None = None,
    ) -> float:  # fmt: skip
        """Roll demand to fly the leg from A to B (local metres), from P at ground velocity v."""
        gs = math.hypot(vn, ve)
        if gs < 0.5:  # no course to compare against: wings level
            return self._roll(0.0, roll_limit_rad)
        l1 = self.l1_distance(gs)
        self.l1_m = l1
        tn, te = bn - an, be - ae
        leg = math.hypot(tn, te)
        dn, de = pn - an, pe - ae
        if leg < 0.1:  # a leg of no length: straight to B
            wn, we = bn - pn, be - pe
            eta = math.atan2(vn * we - ve * wn, vn * wn + ve * we)
            self.xtrack_m = 0.0
            self.nav_bearing_rad = math.atan2(we, wn)
        else:
            tn, te = tn / leg, te / leg
            xtrack = tn * de - te * dn
            self.xtrack_m = xtrack
            dist_a = math.hypot(dn, de)
            along = tn * dn + te * de
            if dist_a > l1 and along < -CAPTURE_SIN * dist_a:  # behind A: fly to it first
                wn, we = -dn, -de
                eta = math.atan2(vn * we - ve * wn, vn * wn + ve * we)
                self.nav_bearing_rad = math.atan2(we, wn)
                self._xtrack_i = 0.0
            else:
                eta2 = math.atan2(vn * te - ve * tn, vn * tn + ve * te)  # the leg's course from the velocity
                eta1 = -math.asin(max(-CAPTURE_SIN, min(CAPTURE_SIN, xtrack / l1)))  # the L1 point from the leg
                if abs(eta1) < XTRACK_I_WINDOW_RAD and self.xtrack_i_gain > 0.0:
                    self._xtrack_i += eta1 * self.xtrack_i_gain * dt_s
                    self._xtrack_i = max(-XTRACK_I_LIMIT_RAD, min(XTRACK_I_LIMIT_RAD, self._xtrack_i))
                eta = eta1 + eta2 + self._xtrack_i
                self.nav_bearing_rad = math.atan2(te, tn) + eta1
        self.on_circle = False
        eta = max(-HALF_PI, min(HALF_PI, eta))
        return self._roll(self.k_l1 * gs * gs / l1 * math.sin(eta), roll_limit_rad)

    def loiter(
        self, pn: float, pe: float, vn: float, ve: float, cn: float, ce: float, radius_m: float, direction: int,
        roll_limit_rad: float | None = None,
    ) -> float:  # fmt: skip
        """Roll demand to capture and hold the circle about C of ``radius_m``, clockwise for
        ``direction`` +1, counter-clockwise for -1."""
        gs = math.hypot(vn, ve)
        if gs < 0.5:
            return self._roll(0.0, roll_limit_rad)
        l1 = self.l1_distance(gs)
        self.l1_m = l1
        rad = radius_m
        d = 1.0 if direction >= 0 else -1.0
        rn, re = pn - cn, pe - ce
        r = math.hypot(rn, re)
        if r < 0.1:  # on the centre: any way out will do, along the velocity
            un, ue = vn / gs, ve / gs
            r = 0.1
        else:
            un, ue = rn / r, re / r
        err = r - rad
        self.xtrack_m = err
        v_out = vn * un + ve * ue  # radial, outwards
        v_t = d * (ve * un - vn * ue)  # along the circle, in its direction
        # the hold: centripetal acceleration for this radius plus a second-order law on the radial error
        toward_centre = v_t * v_t / max(r, 0.5 * rad) + self.kx * err + self.kv * v_out
        a_hold = d * toward_centre
        use_hold = True
        if r > rad:
            theta = math.atan2(re, rn)  # the aircraft's bearing from the centre
            tangent = math.sqrt(r * r - rad * rad)
            if tangent >= l1:  # aim at the tangent point
                phi = theta + d * math.acos(rad / r)
            else:  # at the circle's point L1 ahead
                c = (r * r + rad * rad - l1 * l1) / (2.0 * r * rad)
                phi = theta + d * math.acos(max(-1.0, min(1.0, c)))
            wn, we = cn + rad * math.cos(phi) - pn, ce + rad * math.sin(phi) - pe
            eta = math.atan2(vn * we - ve * wn, vn * wn + ve * we)
            eta = max(-HALF_PI, min(HALF_PI, eta))
            a_cap = self.k_l1 * gs * gs / l1 * math.sin(eta)
            if d * a_cap < d * a_hold:  # still joining: the capture turns less hard
                use_hold = False
                self.nav_bearing_rad = math.atan2(we, wn)
                accel = a_cap
        if use_hold:
            accel = a_hold
            self.nav_bearing_rad = math.atan2(ue, un) + d * HALF_PI
        self.on_circle = use_hold
        return self._roll(accel, roll_limit_rad)

    def heading(self, heading_dem_rad: float, heading_rad: float, ground_speed_mps: float,
                roll_limit_rad: float | None = None) -> float:  # fmt: skip
        """Roll demand to hold a heading."""
        gs = max(ground_speed_mps, 0.5)
        l1 = self.l1_distance(gs)
        self.l1_m = l1
        self.xtrack_m = 0.0
        self.nav_bearing_rad = heading_dem_rad
        self.on_circle = False
        eta = max(-HALF_PI, min(HALF_PI, wrap_pi(heading_dem_rad - heading_rad)))
        return self._roll(self.k_l1 * gs * gs / l1 * math.sin(eta), roll_limit_rad)


#: TECS stages
NORMAL, TAKEOFF, APPROACH, FLARE = 0, 1, 2, 3


class TECS:
    """Total energy control of height and airspeed: pitch and throttle demands (see the module).

    Call :meth:`reset` at the launch, then :meth:`update` at the navigation rate. ``params`` is a
    :func:`mavplan.sim.params.sim_params` dict.
    """

    def __init__(self, params: Mapping[str, float]) -> None:
        p = params
        self.tau = p["TECS_TIME_CONST"]
        self.tau_land = p["TECS_LAND_TCONST"]
        self.hdem_tau = p["TECS_HDEM_TCONST"]
        self.climb_max = p["TECS_CLMB_MAX"]
        self.sink_max = p["TECS_SINK_MAX"]
        self.sink_max_approach = p["TECS_APPR_SMAX"] or p["TECS_SINK_MAX"]
        self.sink_min = p["TECS_SINK_MIN"]
        self.thr_damp = p["TECS_THR_DAMP"]
        self.integ = p["TECS_INTEG_GAIN"]
        self.ptch_damp = p["TECS_PTCH_DAMP"]
        self.land_damp = p["TECS_LAND_DAMP"]
        self.spdweight = p["TECS_SPDWEIGHT"]
        self.rll2thr = p["TECS_RLL2THR"]
        self.thr_max = p["THR_MAX"] / 100.0
        self.thr_min = max(p["THR_MIN"], 0.0) / 100.0  # reverse thrust is not modelled
        self.thr_trim = min(max(p["TRIM_THROTTLE"] / 100.0, self.thr_min), self.thr_max)
        self.thr_takeoff = (p["TKOFF_THR_MAX"] or p["THR_MAX"]) / 100.0
        self.pitch_max = math.radians(p["TECS_PITCH_MAX"] or p["PTCH_LIM_MAX_DEG"])
        self.pitch_min = math.radians(p["TECS_PITCH_MIN"] or p["PTCH_LIM_MIN_DEG"])
        self.pitch_lim_max = math.radians(p["PTCH_LIM_MAX_DEG"])
        self.land_pitch_min = math.radians(p["LAND_PITCH_DEG"])
        self.land_pitch_max = math.radians(p["TECS_LAND_PMAX"]) if p["TECS_LAND_PMAX"] else self.pitch_max
        self.land_sink = p["TECS_LAND_SINK"]
        self.flare_hgt = p["TECS_FLARE_HGT"]
        self.eas_min = p["AIRSPEED_MIN"]
        self.eas_max = max(p["AIRSPEED_MAX"], p["AIRSPEED_CRUISE"])  # ArduPlane refuses to arm otherwise
        self.stall_prevention = bool(p["STALL_PREVENTION"])
        self.ste_rate_max = G_MPS2 * self.climb_max
        self.ste_rate_min = -G_MPS2 * self.sink_min
        self.k_thr = (self.thr_max - self.thr_min) / (self.ste_rate_max - self.ste_rate_min)
        # outputs and state
        self.pitch_rad = 0.0
        self.throttle = self.thr_trim
        self.h_dem_m = 0.0
        self.climb_dem_mps = 0.0
        self.tas_dem_mps = 0.0
        self.underspeed = False
        self.reset(0.0, 20.0, 0.0, 0.0)

    def reset(self, h_m: float, tas_mps: float, pitch_rad: float, climb_mps: float) -> None:
        """Start from the aircraft as it is: its height demanded, its speed, its trim angle of attack."""
        v = max(tas_mps, 1.0)
        self._h_lim = h_m
        self.h_dem_m = h_m
        self._v_dem = v
        self._v_prev = v
        self._vdot = 0.0
        self._thr_i = 0.0
        self._pitch_i = pitch_rad - math.asin(max(-1.0, min(1.0, climb_mps / v)))
        self._climb_scale = 1.0
        self._thr_saturated = False
        self.underspeed = False
        self._flare_entry = None  # (height above the ground, climb rate) at the flare's start

    def update(
        self, h_target_m: float, eas_dem_mps: float, h_m: float, climb_mps: float, tas_mps: float,
        eas2tas: float, roll_rad: float, dt_s: float, stage: int = NORMAL, pitch_min_rad: float = -HALF_PI,
        hagl_m: float = 0.0,
    ) -> tuple[float, float]:  # fmt: skip
        """Pitch (rad) and throttle (0-1) demands for the height target (m) and airspeed demand (EAS, m/s).

        ``stage``: NORMAL, TAKEOFF (``pitch_min_rad`` is the item's minimum pitch), APPROACH (a
        landing's) or FLARE (``hagl_m``: the height above the landing point).
        """
        g = G_MPS2
        v = max(tas_mps, 3.0)
        tau = self.tau_land if stage == FLARE else self.tau
        # the speed and its rate (no accelerometer here: the difference, lightly filtered)
        vdot_raw = (v - self._v_prev) / dt_s
        self._v_prev = v
        self._vdot += (vdot_raw - self._vdot) * dt_s / (dt_s + 0.2)
        # the speed demand, within the limits, rate-limited
        cos_roll = max(math.cos(roll_rad), 0.17)
        v_min = self.eas_min * eas2tas
        if self.stall_prevention:
            v_min *= math.sqrt(1.0 / cos_roll)  # the stall speed rises with the square root of the load factor
        v_max = max(self.eas_max * eas2tas, v_min)
        if self.underspeed:
            self.underspeed = v < 1.15 * v_min
        elif v < v_min and self._thr_saturated:
            self.underspeed = True
        v_dem = v_min if self.underspeed else min(max(eas_dem_mps * eas2tas, v_min), v_max)
        up, down = 0.5 * self.ste_rate_max / v, 0.5 * -self.ste_rate_min / v
        step = min(max(v_dem - self._v_dem, -down * dt_s), up * dt_s)
        self._v_dem += step
        vdot_ref = step / dt_s
        self.tas_dem_mps = self._v_dem
        vdot_dem = vdot_ref + (self._v_dem - v) / tau
        # the height demand: rate-limited, then lagged; the climb rate it asks
        sink_lim = self.sink_max_approach if stage == APPROACH else self.sink_max
        climb_lim = self.climb_max * self._climb_scale
        if stage == FLARE:
            if self._flare_entry is None:
                self._flare_entry = (hagl_m, climb_mps)
            h0, c0 = self._flare_entry
            p = 1.0 if h0 <= self.flare_hgt else min(max((h0 - hagl_m) / (h0 - self.flare_hgt), 0.0), 1.0)
            climb_dem = c0 * (1.0 - p) - self.land_sink * p
            self._h_lim = self.h_dem_m = h_m
        elif stage == TAKEOFF:
            # the demand rides with the climb, so that height control takes over from it smoothly (no
            # lagging demand below the aircraft to push the nose down when the climb-out ends)
            self.h_dem_m = h_m
            self._h_lim = min(h_m + max(climb_mps, 0.0) * self.hdem_tau, max(h_target_m, h_m))
            climb_dem = max(climb_mps, 0.0)
        else:
            self._h_lim += min(max(h_target_m - self._h_lim, -sink_lim * dt_s), climb_lim * dt_s)
            a = dt_s / (dt_s + self.hdem_tau)
            self.h_dem_m += (self._h_lim - self.h_dem_m) * a
            climb_ref = (self._h_lim - self.h_dem_m) / self.hdem_tau
            climb_dem = min(max(climb_ref + (self.h_dem_m - h_m) / tau, -sink_lim), self.climb_max)
        self.climb_dem_mps = climb_dem
        # energies and their rates, per unit mass
        spe_err = g * (self.h_dem_m - h_m)
        ske_err = 0.5 * (self._v_dem * self._v_dem - v * v)
        spe_rate_dem, ske_rate_dem = g * climb_dem, v * vdot_dem
        spe_rate, ske_rate = g * climb_mps, v * self._vdot
        # throttle: the total energy
        ste_rate_dem = min(max(spe_rate_dem + ske_rate_dem, self.ste_rate_min), self.ste_rate_max)
        turn = self.rll2thr * (1.0 / (cos_roll * cos_roll) - 1.0)
        if stage == TAKEOFF:
            thr = self.thr_takeoff
        elif stage == FLARE:
            thr = self.thr_min
        elif self.underspeed:
            thr = self.thr_max
        else:
            demand = ste_rate_dem + turn
            if demand >= 0.0:
                ff = self.thr_trim + demand * (self.thr_max - self.thr_trim) / self.ste_rate_max
            else:
                ff = self.thr_trim + demand * (self.thr_trim - self.thr_min) / -self.ste_rate_min
            fb = self.thr_damp * self.k_thr * (ste_rate_dem - spe_rate - ske_rate)
            ste_err = spe_err + ske_err
            raw = ff + fb + self._thr_i
            # the integrator winds only away from a limit it is held at
            if not ((raw >= self.thr_max and ste_err > 0.0) or (raw <= self.thr_min and ste_err < 0.0)):
                self._thr_i += self.integ * self.k_thr * ste_err / tau * dt_s
                self._thr_i = min(max(self._thr_i, self.thr_min - self.thr_max), self.thr_max - self.thr_min)
            thr = ff + fb + self._thr_i
        thr = min(max(thr, self.thr_min), self.thr_max)
        self._thr_saturated = thr >= self.thr_max - 1e-6
        # the climb-rate limit winds down while full throttle cannot climb as asked, back up otherwise
        a = dt_s / (dt_s + self.hdem_tau)
        if self._thr_saturated and stage == NORMAL and climb_dem > climb_mps + 0.1 and self._v_dem > v:
            self._climb_scale *= 1.0 - a
        else:
            self._climb_scale += (1.0 - self._climb_scale) * a
        # pitch: the balance between the two
        if stage in (TAKEOFF,) or self.underspeed:
            w = 2.0
        elif stage == FLARE:
            w = 0.0
        else:
            w = self.spdweight
        wh, wv = min(max(2.0 - w, 0.0), 1.0), min(max(w, 0.0), 1.0)
        if stage == TAKEOFF or self.underspeed:
            ste_rate_given = self.ste_rate_max
        elif stage == FLARE:
            ste_rate_given = self.ste_rate_min
        else:
            ste_rate_given = min(ste_rate_dem, self.ste_rate_max)
        gain = (wh + wv) * g * v
        seb_rate_dem = wh * spe_rate_dem - wv * ske_rate_dem
        seb_rate = wh * spe_rate - wv * ske_rate
        damp = self.land_damp if stage == FLARE else self.ptch_damp
        gamma = (seb_rate_dem + wv * ste_rate_given + damp * (seb_rate_dem - seb_rate)) / gain
        if stage == FLARE:
            lo, hi = max(self.land_pitch_min, self.pitch_min), self.land_pitch_max
            seb_err = g * (climb_dem - climb_mps) * tau  # a rate loop: its error as a height over tau
        elif stage == TAKEOFF:
            lo, hi = min(pitch_min_rad, self.pitch_lim_max), self.pitch_lim_max
            seb_err = wh * spe_err - wv * ske_err
        else:
            lo, hi = self.pitch_min, self.pitch_max
            seb_err = wh * spe_err - wv * ske_err
        raw = gamma + self._pitch_i
        if not ((raw >= hi and seb_err > 0.0) or (raw <= lo and seb_err < 0.0)):
            self._pitch_i += self.integ * seb_err / (gain * tau) * dt_s
        pitch = min(max(gamma + self._pitch_i, lo), hi)
        self.pitch_rad, self.throttle = pitch, thr
        return pitch, thr
