"""The air the aircraft flies in: the ISA atmosphere, true airspeed, a steady wind, and what
they make of the aircraft's turns and climbs.

ArduPlane holds *equivalent* airspeeds (AIRSPEED_CRUISE; TECS converts with EAS2TAS), so
the aircraft flies faster through thinner air: ``TAS = EAS / sqrt(sigma)``, with ``sigma``
the density ratio of the ISA troposphere (ICAO Doc 7488) shifted by a temperature
deviation::

    delta = (1 - L h / T0) ** (g0 / (L R))     # pressure ratio at pressure altitude h
    sigma = delta * T0 / (T0 - L h + dT)       # density ratio, dT the ISA deviation

The geometry over the ground follows the true airspeed and the wind:

* **turns**: the smallest radius over the ground is ``(TAS + W)^2 / (g tan(roll))``, the
  downwind part of a turn in a wind of ``W`` (whatever the wind's direction: a turn may face
  any way);
* **climbs**: the design climb rate is ``--climb-margin`` of the climb performance, which
  is TECS_CLMB_MAX at sea level and falls with density as a power-limited climb does,
  ``TECS_CLMB_MAX * sigma ** lapse`` (``--climb-lapse``, default 1: climb rate in
  proportion to density, as the Gagg-Ferrar power lapse ``P/P0 ~ sigma`` gives for the
  available power). The gradient over the ground is that rate over the ground speed along
  the leg: ``sqrt(TAS^2 - vz^2 - crosswind^2) + tailwind``, or ``+ W`` where the wind may
  come from any direction; a headwind or a crosswind, which would steepen it, is not credited
  (the still-air gradient is the steepest taken: a wind that drops or veers leaves that);
* **sinks**: a leg's line may descend no steeper than the aircraft follows it
  (:func:`line_sink_gradient`: TECS_SINK_MAX at the airspeed a descent at THR_MIN gathers, from
  TECS_SINK_MIN); where it sinks at once (NAV_CONTINUE_AND_CHANGE_ALT, the failsafe's circle),
  :func:`sink_gradient`, TECS_SINK_MAX at the cruise airspeed over the same ground speed (with a
  wind, a tailwind's: a headwind would steepen it, which is not modelled).

The numba functions here take the air as one vector (:data:`AIR_FIELDS`, built by
:meth:`mavplan.vehicle.VehicleLimits.air_vector`): the cost's kernel, the geometry's
builders and :class:`~mavplan.vehicle.VehicleLimits`' own methods all compute with them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .errors import InputError
from .fileio import parse_float

G_MPS2 = 9.80665
#: ISA sea level: temperature (K), lapse rate (K/m), and g0 / (L R) for dry air
T0_K = 288.15
LAPSE_K_PER_M = 0.0065
PRESSURE_EXP = G_MPS2 / (LAPSE_K_PER_M * 287.05287)
#: the model holds in the troposphere: above it the air is taken as at the tropopause (its
#: pressure and temperature held), which under-states TAS there; no DEM reaches it
TROPOPAUSE_M = 11_000.0
#: an altitude above any route's, at which a turn radius bounds how far a grid must reach before
#: the altitudes (or home's air) are known: it only sizes the terrain read
SIZING_ALT_M = 6000.0

#: the air vector's layout
AIR_FIELDS = ("isa_dev_k", "wind_mps", "wind_to_x", "wind_to_y", "wind_any", "tan_roll", "climb_mps", "sink_mps",
              "margin", "lapse", "climb_lag_s", "sink_min_mps")  # fmt: skip
ISA_DEV, WIND, WIND_X, WIND_Y, WIND_ANY, TAN_ROLL, CLIMB, SINK, MARGIN, LAPSE, LAG, SINK_MIN = range(len(AIR_FIELDS))


@njit(cache=True, nogil=True)
def pressure_ratio(h_m):
    """ISA pressure over sea level's at (pressure) altitude ``h_m``."""
    return (1.0 - LAPSE_K_PER_M * min(h_m, TROPOPAUSE_M) / T0_K) ** PRESSURE_EXP


@njit(cache=True, nogil=True)
def density_ratio(h_m, isa_dev_k):
    """Density over ISA sea level's at ``h_m``, ``isa_dev_k`` warmer than ISA."""
    t = T0_K - LAPSE_K_PER_M * min(h_m, TROPOPAUSE_M) + isa_dev_k
    return pressure_ratio(h_m) * T0_K / t


@njit(cache=True, nogil=True)
def tas(air, eas_mps, h_m):
    """True airspeed of equivalent airspeed ``eas_mps`` at ``h_m``."""
    return eas_mps / np.sqrt(density_ratio(h_m, air[ISA_DEV]))


@njit(cache=True, nogil=True)
def turn_radius(air, eas_mps, h_m):
    """Smallest turn radius over the ground at ``h_m``: ``(TAS + W)^2 / (g tan(roll))``."""
    v = tas(air, eas_mps, h_m) + air[WIND]
    return v * v / (G_MPS2 * air[TAN_ROLL])


@njit(cache=True, nogil=True)
def climb_rate(air, h_m):
    """The design climb rate at ``h_m``: the margin of TECS_CLMB_MAX, lapsed with density."""
    return air[MARGIN] * air[CLIMB] * density_ratio(h_m, air[ISA_DEV]) ** air[LAPSE]


@njit(cache=True, nogil=True)
def climb_lag_m(air, eas_mps, h_m):
    """How far behind its line a climb is flown at ``h_m``: TECS_HDEM_TCONST at the fastest ground speed (TAS + W)."""
    return air[LAG] * (tas(air, eas_mps, h_m) + air[WIND])


@njit(cache=True, nogil=True)
def ground_speed(air, v_horizontal, ux, uy):
    """Ground speed along the course ``(ux, uy)`` (unit; zero: unknown) at horizontal airspeed
    ``v_horizontal``: the worst (a tailwind) where the wind's direction is not given or the course
    is unknown; at most 0 where the aircraft cannot make way along it."""
    w = air[WIND]
    if air[WIND_ANY] > 0.0 or (ux == 0.0 and uy == 0.0):
        return v_horizontal + w
    along = air[WIND_X] * ux + air[WIND_Y] * uy
    cross = air[WIND_X] * uy - air[WIND_Y] * ux
    if cross * cross >= v_horizontal * v_horizontal:
        return 0.0
    return np.sqrt(v_horizontal * v_horizontal - cross * cross) + along


@njit(cache=True, nogil=True)
def _gradient(air, eas_mps, h_m, vz, ux, uy):
    v = tas(air, eas_mps, h_m)
    vz = min(vz, 0.99 * v)
    v_h = np.sqrt(v * v - vz * vz)
    gs = ground_speed(air, v_h, ux, uy)
    if gs <= 0.0:
        return 0.0  # it cannot make way along the leg
    # a headwind (or a crosswind) would steepen the gradient over the ground: it is not credited,
    # since a wind that drops or veers leaves the aircraft with the still-air gradient
    return vz / max(gs, v_h)


@njit(cache=True, nogil=True)
def climb_gradient(air, eas_mps, h_m, ux, uy):
    """Steepest design climb over the ground, rise over run, along ``(ux, uy)`` at ``h_m``."""
    return _gradient(air, eas_mps, h_m, climb_rate(air, h_m), ux, uy)


@njit(cache=True, nogil=True)
def sink_gradient(air, eas_mps, h_m, ux, uy):
    """Descent over the ground, drop over run, along ``(ux, uy)`` at ``h_m``: TECS_SINK_MAX at the cruise
    airspeed (the slowest it comes down at: the steepest in still air; with a wind, over the ground speed
    :func:`ground_speed` takes, a tailwind's where the direction is not known)."""
    return _gradient(air, eas_mps, h_m, air[SINK], ux, uy)


@njit(cache=True, nogil=True)
def descent_eas(air, eas_mps):
    """The airspeed a descent at TECS_SINK_MAX gathers. At THR_MIN the aircraft's drag must take the
    energy it gives up: TECS_SINK_MIN's worth at the cruise airspeed (ArduPilot's meaning of the
    parameter), TECS_SINK_MAX's at the speed where the drag power, growing as the cube of the airspeed
    (parasitic drag; the induced part shrinks as it speeds up), is that much larger. Pitch holds
    the height demand and speed together (TECS_SPDWEIGHT), so the speed gathers until then."""
    return eas_mps * max(1.0, air[SINK] / air[SINK_MIN]) ** (1.0 / 3.0)


@njit(cache=True, nogil=True)
def line_sink_gradient(air, eas_mps, h_m, ux, uy):
    """Steepest descending line the aircraft follows, drop over run, along ``(ux, uy)`` at ``h_m``:
    TECS_SINK_MAX at the airspeed it gathers on it (:func:`descent_eas`). On a steeper line the
    height demand runs ahead of what TECS_SINK_MAX allows at that speed, and the aircraft falls
    behind it, flying higher than the written line (measured on the simulated ArduPlane)."""
    return _gradient(air, descent_eas(air, eas_mps), h_m, air[SINK], ux, uy)


def isa_deviation_k(home_alt_m: float, temperature_c: float | None = None,
                    density_altitude_m: float | None = None) -> float | None:  # fmt: skip
    """The ISA deviation that gives ``temperature_c`` at home, or air as dense at home as ISA's at
    ``density_altitude_m`` (None: neither given)."""
    t_isa = T0_K - LAPSE_K_PER_M * home_alt_m
    if temperature_c is not None:
        return temperature_c + 273.15 - t_isa
    if density_altitude_m is not None:
        sigma = (1.0 - LAPSE_K_PER_M * density_altitude_m / T0_K) ** (PRESSURE_EXP - 1.0)
        return float(pressure_ratio(home_alt_m)) * T0_K / sigma - t_isa
    return None


def parse_wind(text: str) -> tuple[float, float]:
    """``SPEED`` (m/s, from any direction: the worst case) or ``SPEED@FROM_DEG`` (where it blows
    from, degrees clockwise from true north) as ``(speed_mps, from_deg)``; ``from_deg`` is NaN
    for any direction."""
    speed, at, direction = str(text).strip().partition("@")
    v = parse_float(speed)
    d = parse_float(direction) if at else math.nan
    if v is None or d is None or v < 0:
        raise InputError(f"--wind must be SPEED or SPEED@FROM_DEG (m/s, degrees), got {str(text)[:40]!r}")
    if not at:
        return v, math.nan
    d = d % 360.0
    return v, (0.0 if d >= 360.0 else d)  # (a tiny negative angle modulo 360 rounds to 360)


def wind_to(speed_mps: float, from_deg: float) -> tuple[float, float]:
    """The wind's velocity (east, north), m/s, from where it blows from."""
    a = math.radians(from_deg)
    return -speed_mps * math.sin(a), -speed_mps * math.cos(a)


def air_vector(isa_dev_k, wind_mps, wind_from_deg, roll_limit_deg, climb_mps, sink_mps, margin, lapse,
               climb_lag_s=0.0, sink_min_mps=None) -> np.ndarray:  # fmt: skip
    """The air as :data:`AIR_FIELDS` (``wind_from_deg`` NaN: from any direction; ``sink_min_mps`` None: the
    aircraft sinks at ``sink_mps`` at its airspeed, with no speed to gather)."""
    sink_min_mps = sink_mps if sink_min_mps is None else sink_min_mps
    any_dir = not math.isfinite(wind_from_deg)
    wx, wy = (0.0, 0.0) if any_dir else wind_to(wind_mps, wind_from_deg)
    return np.array([isa_dev_k, wind_mps, wx, wy, float(any_dir), math.tan(math.radians(roll_limit_deg)), climb_mps,
                     sink_mps, margin, lapse, climb_lag_s, sink_min_mps], float)  # fmt: skip
