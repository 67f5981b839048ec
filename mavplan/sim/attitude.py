"""ArduPlane's attitude loops, written for mavplan from ArduPilot's documentation: roll and pitch
angle controllers over rate controllers, and a yaw damper, turning the navigation's attitude
demands into control-surface commands.

Each of roll and pitch is two loops, as ArduPlane's (Roll, Pitch and Yaw Controller Tuning):

* the angle error over the time constant (``RLL2SRV_TCONST``, ``PTCH2SRV_TCONST``) is a rate
  demand, limited to ``RLL2SRV_RMAX`` / ``PTCH2SRV_RMAX_UP``, ``_DN`` (0: no limit);
* the pitch rate demand adds the turn's pitch rate, ``g/V tan(roll) sin(roll) cos(pitch)`` times
  ``PTCH2SRV_RLL``: in a level, banked turn the nose must pitch up to hold the load factor;
* a rate controller makes the surface: ``FF`` times the rate demand (the deflection a steady
  rate takes) plus ``P``, ``I`` (limited to ``IMAX`` of full throw) and ``D`` (filtered at
  ``FLTD`` Hz) on the rate error.

Gains are in ArduPlane's units: rates in degrees per second in, degrees of a 45-degree servo
throw out, so that 45 is the full surface (1 here). Surfaces lose effect with the dynamic
pressure, as the square of the equivalent airspeed, so the outputs are scaled as ArduPlane's are
with ``s = SCALING_SPEED / EAS`` (limited to 0.5 .. 2): the feed-forward by ``s`` (a steady rate
needs a deflection in inverse proportion to the speed), the P, I and D terms by ``s^2``.

The yaw damper (``YAW2SRV_DAMP``, rudder per rad/s, scaled by ``s^2``) moves the rudder against
the yaw rate that the turn does not explain (a coordinated turn at bank phi yaws at
``g/V sin(phi) cos(pitch)``, times ``YAW2SRV_RLL``); ``YAW2SRV_INT`` integrates the same error, so
that a steady turn is flown without sideslip (ArduPlane's integrates the lateral acceleration,
which the state here does not carry; the effect, coordination, is the same).

The integrators hold still while the aircraft is not flying (``integrate=False``, or below half
``SCALING_SPEED`` of EAS) and while the surface is at its limit in the direction the error
pushes it: they do not wind up on the ground or at a stop.

**The defaults here are this project's tune of the shipped airframe**
(:data:`mavplan.sim.airframe.DEFAULT_AIRCRAFT`), not ArduPlane's defaults; a parameter mapping
overrides any of them by ArduPlane's name.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from ..errors import InputError
from .state import AircraftState, AttitudeDemand, Controls

G_MPS2 = 9.80665
#: ArduPlane's surface output: 45 degrees of servo throw is the full surface
FULL_THROW_DEG = 45.0

#: the gains this project tuned for the shipped UAV (ArduPlane's names and units)
ATTITUDE_DEFAULTS: dict[str, float] = {
    "RLL2SRV_TCONST": 0.45,
    "RLL2SRV_RMAX": 0.0,
    "RLL_RATE_P": 0.12,
    "RLL_RATE_I": 0.10,
    "RLL_RATE_D": 0.004,
    "RLL_RATE_FF": 0.30,
    "RLL_RATE_IMAX": 0.666,
    "RLL_RATE_FLTD": 10.0,
    "PTCH2SRV_TCONST": 0.5,
    "PTCH2SRV_RMAX_UP": 0.0,
    "PTCH2SRV_RMAX_DN": 0.0,
    "PTCH2SRV_RLL": 1.0,
    "PTCH_RATE_P": 0.25,
    "PTCH_RATE_I": 0.20,
    "PTCH_RATE_D": 0.006,
    "PTCH_RATE_FF": 0.40,
    "PTCH_RATE_IMAX": 0.666,
    "PTCH_RATE_FLTD": 10.0,
    "YAW2SRV_DAMP": 0.25,
    "YAW2SRV_INT": 0.5,
    "YAW2SRV_RLL": 1.0,
    "SCALING_SPEED": 22.0,
}


class _RateLoop:
    """One axis's rate controller: FF on the demand, P, I and filtered D on the error."""

    def __init__(self, p: float, i: float, d: float, ff: float, imax: float, fltd_hz: float) -> None:
        self.p, self.i, self.d, self.ff = p, i, d, ff
        self.imax_deg = imax * FULL_THROW_DEG
        self.fltd_hz = fltd_hz
        self.integrator_deg = 0.0
        self._last_err: float | None = None
        self._d_deg = 0.0

    def update(self, demand_dps: float, rate_dps: float, scaler: float, dt_s: float, integrate: bool) -> float:
        """The surface in degrees of the 45-degree throw (positive: the axis's positive moment)."""
        err = (demand_dps - rate_dps) * scaler * scaler
        if self._last_err is not None and dt_s > 0 and self.d > 0:
            raw = (err - self._last_err) / dt_s
            alpha = dt_s / (dt_s + 1.0 / (2 * math.pi * self.fltd_hz)) if self.fltd_hz > 0 else 1.0
            self._d_deg += alpha * (raw * self.d - self._d_deg)
        self._last_err = err
        out_wo_i = self.ff * demand_dps * scaler + self.p * err + self._d_deg
        if integrate and self.i > 0:
            step = self.i * err * dt_s
            total = out_wo_i + self.integrator_deg
            # no winding up against a stop: integrate only when it moves the output off the limit
            if not ((total >= FULL_THROW_DEG and step > 0) or (total <= -FULL_THROW_DEG and step < 0)):
                self.integrator_deg = min(max(self.integrator_deg + step, -self.imax_deg), self.imax_deg)
        return out_wo_i + self.integrator_deg

    def reset(self, integrator_deg: float = 0.0) -> None:
        self.integrator_deg = min(max(integrator_deg, -self.imax_deg), self.imax_deg)
        self._last_err = None
        self._d_deg = 0.0


class AttitudeController:
    """ArduPlane's roll/pitch controllers and yaw damper (rate loops under angle loops), gains from params.

    ``params`` overrides :data:`ATTITUDE_DEFAULTS` (this airframe's tune) by ArduPlane's names;
    other names in it are ignored, so an autopilot's whole parameter set may be passed.
    """

    def __init__(self, params: Mapping[str, float] | None = None) -> None:
        g = dict(ATTITUDE_DEFAULTS)
        for name, value in (params or {}).items():
            if name in g:
                try:
                    v = float(value)
                except (TypeError, ValueError):
                    raise InputError(f"{name} must be a number, got {value!r}") from None
                if not math.isfinite(v) or v < 0:
                    raise InputError(f"{name} must be a number >= 0, got {value!r}")
                g[name] = v
        for name in ("RLL2SRV_TCONST", "PTCH2SRV_TCONST", "SCALING_SPEED"):
            if g[name] <= 0:
                raise InputError(f"{name} must be positive, got {g[name]:g}")
        self.gains = g
        self._roll = _RateLoop(g["RLL_RATE_P"], g["RLL_RATE_I"], g["RLL_RATE_D"], g["RLL_RATE_FF"],
                               g["RLL_RATE_IMAX"], g["RLL_RATE_FLTD"])  # fmt: skip
        self._pitch = _RateLoop(g["PTCH_RATE_P"], g["PTCH_RATE_I"], g["PTCH_RATE_D"], g["PTCH_RATE_FF"],
                                g["PTCH_RATE_IMAX"], g["PTCH_RATE_FLTD"])  # fmt: skip
        self._yaw_integrator = 0.0

    def reset(self, trim: Controls | None = None) -> None:
        """Clear the integrators; with ``trim`` (e.g. a launch's trimmed controls), preload the
        pitch integrator with the trimmed elevator so that the first steps hold it."""
        self._roll.reset()
        self._pitch.reset(-trim.elevator * FULL_THROW_DEG if trim is not None else 0.0)
        self._yaw_integrator = 0.0

    def scaler(self, eas_mps: float) -> float:
        """ArduPlane's speed scaler: SCALING_SPEED / EAS, limited to 0.5 .. 2."""
        return min(max(self.gains["SCALING_SPEED"] / max(eas_mps, 1e-3), 0.5), 2.0)

    def update(self, demand: AttitudeDemand, state: AircraftState, dt_s: float, *, integrate: bool = True) -> Controls:
        """The surfaces and throttle that fly ``demand`` from ``state``, ``dt_s`` after the last call.

        ``integrate=False`` holds the integrators (on the ground, before the launch)."""
        g = self.gains
        s = self.scaler(state.eas_mps)
        flying = integrate and state.eas_mps >= 0.5 * g["SCALING_SPEED"]
        v = max(state.tas_mps, 0.5 * g["SCALING_SPEED"])
        roll, pitch = state.roll_rad, state.pitch_rad

        # roll: angle error -> body roll rate demand -> aileron
        p_dem = math.degrees(_wrap(demand.roll_rad - roll)) / g["RLL2SRV_TCONST"]
        p_dem = _limit(p_dem, g["RLL2SRV_RMAX"], g["RLL2SRV_RMAX"])
        aileron = self._roll.update(p_dem, math.degrees(state.p_rps), s, dt_s, flying) / FULL_THROW_DEG

        # pitch: angle error -> pitch rate demand, plus the turn's pitch rate -> elevator (nose up +)
        q_dem = math.degrees(demand.pitch_rad - pitch) / g["PTCH2SRV_TCONST"]
        q_dem = _limit(q_dem, g["PTCH2SRV_RMAX_UP"], g["PTCH2SRV_RMAX_DN"])
        bank = min(abs(roll), math.radians(80.0))  # past 80 degrees the turn's pitch rate is meaningless
        q_turn = G_MPS2 / v * math.tan(bank) * math.sin(bank) * math.cos(pitch) * g["PTCH2SRV_RLL"]
        q_dem += math.degrees(q_turn)
        nose_up = self._pitch.update(q_dem, math.degrees(state.q_rps), s, dt_s, flying) / FULL_THROW_DEG

        # yaw damper: the yaw rate the turn does not explain, in rad/s, scaled as the P terms
        r_turn = G_MPS2 / v * math.sin(roll) * math.cos(pitch) * g["YAW2SRV_RLL"]
        r_err = (r_turn - state.r_rps) * s * s
        if flying and g["YAW2SRV_INT"] > 0:
            self._yaw_integrator = min(max(self._yaw_integrator + g["YAW2SRV_INT"] * r_err * dt_s, -0.5), 0.5)
        rudder = g["YAW2SRV_DAMP"] * r_err + self._yaw_integrator

        return Controls(
            aileron=_clip1(aileron),
            elevator=_clip1(-nose_up),  # Controls' elevator is positive nose down
            rudder=_clip1(rudder),
            throttle=min(max(demand.throttle, 0.0), 1.0),
        )


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _limit(rate: float, up: float, down: float) -> float:
    if up > 0 and rate > up:
        return up
    if down > 0 and rate < -down:
        return -down
    return rate


def _clip1(x: float) -> float:
    return min(max(x, -1.0), 1.0)
