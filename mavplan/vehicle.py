"""The aircraft's limits, from ArduPlane parameters: turn radius, climb and sink gradients.

Defaults are ArduPlane's: AIRSPEED_CRUISE 22 m/s, ROLL_LIMIT_DEG 45, TECS_CLMB_MAX and
TECS_SINK_MAX 5 m/s, WP_RADIUS 90 m, WP_LOITER_RAD 60 m, RTL_ALTITUDE 100 m, RTL_AUTOLAND 0, RTL_RADIUS 0,
RALLY_LIMIT_KM 5, RALLY_INCL_HOME 0 (Plane's). A parameter
file as MAVProxy or Mission Planner saves it (``NAME VALUE`` per line, comma or white
space separated, ``#`` comments) overrides them; older names (TRIM_ARSPD_CM, LIM_ROLL_CD,
ALT_HOLD_RTL) are understood.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from . import air
from .errors import InputError
from .fileio import parse_float, read_text

G_MPS2 = air.G_MPS2
#: limits that may be left unset (NaN)
OPTIONAL = frozenset({"wind_from_deg", "temperature_c", "density_altitude_m"})


@dataclass(frozen=True)
class VehicleLimits:
    """What a fixed-wing aircraft can fly, in the air it flies in (:mod:`mavplan.air`).

    ``airspeed_mps`` is an equivalent airspeed (AIRSPEED_CRUISE): turns and gradients follow the
    true airspeed at each altitude (:meth:`tas_at`), the climb rate the density there, and all of
    them the wind over the ground. ``temperature_c`` and ``density_altitude_m`` are the air at
    home, turned into ``isa_dev_k`` once home's altitude is known (:meth:`at_home`).
    """

    airspeed_mps: float = 22.0
    roll_limit_deg: float = 45.0
    climb_max_mps: float = 5.0
    sink_max_mps: float = 5.0
    wp_radius_m: float = 90.0
    loiter_radius_m: float = 60.0
    #: RTL's altitude above home; negative: return at the current altitude (ArduPilot's -1)
    rtl_altitude_m: float = 100.0
    #: a steady wind, m/s, from ``wind_from_deg`` (NaN: from any direction, the worst case)
    wind_mps: float = 0.0
    wind_from_deg: float = math.nan
    #: the design climb: this share of the climb performance (--climb-margin)
    climb_margin: float = 0.8
    #: the climb rate at altitude: TECS_CLMB_MAX * density ratio ** climb_lapse (--climb-lapse)
    climb_lapse: float = 1.0
    #: TECS_HDEM_TCONST: the height demand's time constant, how far behind its line a climb is flown
    #: (measured on the simulated ArduPlane: climbs of 3-20 % settle gradient x this x ground speed below)
    climb_lag_s: float = 3.0
    #: TECS_SINK_MIN: the sink rate at THR_MIN and the cruise airspeed, which sets how fast a descent at
    #: TECS_SINK_MAX flies (:func:`mavplan.air.descent_eas`), so how steep a line the aircraft follows
    sink_min_mps: float = 2.0
    #: the air: ISA, this many kelvin warmer (--isa-deviation); or the temperature at home, or
    #: the density altitude at home, until :meth:`at_home` turns either into the deviation
    isa_dev_k: float = 0.0
    temperature_c: float = math.nan
    density_altitude_m: float = math.nan

    #: RTL_AUTOLAND: non-zero lets an RTL divert to a DO_LAND_START sequence (the check refuses that)
    rtl_autoland: float = 0.0
    #: RTL_RADIUS: the loiter radius at home after an RTL; 0: WP_LOITER_RAD
    rtl_radius_m: float = 0.0
    #: RALLY_LIMIT_KM: RTL goes to the nearest rally point only within this (0: any distance)
    rally_limit_km: float = 5.0
    #: RALLY_INCL_HOME: 1 lets RTL go home when home is nearer than every rally point
    rally_incl_home: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            least, most, unit = LIMITS[f.name]
            if f.name in OPTIONAL and isinstance(v, float) and math.isnan(v):
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not least <= v <= most:
                raise InputError(f"{NAMES[f.name]} must be a number from {least:g} to {most:g}{unit}, got {v!r}"[:200])
        if self.airspeed_mps <= 0:
            raise InputError("airspeed (--airspeed, AIRSPEED_CRUISE) must be positive")
        if not 0 < self.roll_limit_deg < 90:
            raise InputError(f"roll limit (--roll-limit) must be between 0 and 90 degrees, got {self.roll_limit_deg:g}")
        if self.climb_max_mps >= self.airspeed_mps or self.sink_max_mps >= self.airspeed_mps:
            raise InputError("climb and sink rates (--climb-max, --sink-max) must be below the airspeed")
        if self.wind_mps >= 0.8 * self.airspeed_mps:
            raise InputError(
                f"a {self.wind_mps:g} m/s wind (--wind) leaves an aircraft at {self.airspeed_mps:g} m/s too little "
                "speed over the ground into it (at most 80 % of the airspeed)"
            )
        given = [n for n in ("temperature_c", "density_altitude_m") if not math.isnan(getattr(self, n))]
        if len(given) + (self.isa_dev_k != 0.0) > 1:
            raise InputError("give the air one way: --temperature, --isa-deviation or --density-altitude")

    @property
    def rtl_at_current_altitude(self) -> bool:
        """ArduPilot's RTL_ALTITUDE -1: return at the altitude the aircraft has."""
        return self.rtl_altitude_m < 0

    @property
    def air_resolved(self) -> bool:
        """The air is known everywhere: no temperature or density altitude waits for home's altitude."""
        return math.isnan(self.temperature_c) and math.isnan(self.density_altitude_m)

    def at_home(self, home_alt_m: float) -> VehicleLimits:
        """These limits with the air at home (a temperature or a density altitude) as an ISA deviation."""
        if self.air_resolved:
            return self
        t = None if math.isnan(self.temperature_c) else self.temperature_c
        da = None if math.isnan(self.density_altitude_m) else self.density_altitude_m
        dev = air.isa_deviation_k(home_alt_m, t, da)
        return replace(self, temperature_c=math.nan, density_altitude_m=math.nan, isa_dev_k=dev)

    def air_vector(self) -> np.ndarray:
        """The air and the aircraft's rates as :data:`mavplan.air.AIR_FIELDS`, for the compiled geometry."""
        if not self.air_resolved:
            raise ValueError("the air at home is not resolved: call at_home(home_alt_m) first")
        return air.air_vector(self.isa_dev_k, self.wind_mps, self.wind_from_deg, self.roll_limit_deg,
                              self.climb_max_mps, self.sink_max_mps, self.climb_margin, self.climb_lapse,
                              self.climb_lag_s, self.sink_min_mps)  # fmt: skip

    @property
    def wind_any_direction(self) -> bool:
        return math.isnan(self.wind_from_deg)

    def tas_at(self, h_m: float) -> float:
        """True airspeed at ``h_m`` AMSL."""
        return float(air.tas(self.air_vector(), self.airspeed_mps, h_m))

    def turn_radius_at(self, h_m: float) -> float:
        """Smallest turn radius over the ground at ``h_m``: ``(TAS + wind)^2 / (g tan(roll))``."""
        return float(air.turn_radius(self.air_vector(), self.airspeed_mps, h_m))

    def climb_rate_at(self, h_m: float) -> float:
        """The design climb rate at ``h_m`` (the margin of the lapsed TECS_CLMB_MAX)."""
        return float(air.climb_rate(self.air_vector(), h_m))

    def climb_gradient_at(self, h_m: float, course: tuple[float, float] = (0.0, 0.0)) -> float:
        """Steepest design climb over the ground at ``h_m`` along ``course`` (a unit vector east,
        north; zero: the worst course), rise over run."""
        return float(air.climb_gradient(self.air_vector(), self.airspeed_mps, h_m, *course))

    def climb_lag_m_at(self, h_m: float) -> float:
        """How far behind its line a climb at ``h_m`` is flown, metres along the path (:func:`air.climb_lag_m`)."""
        return float(air.climb_lag_m(self.air_vector(), self.airspeed_mps, h_m))

    def line_sink_gradient_at(self, h_m: float, course: tuple[float, float] = (0.0, 0.0)) -> float:
        """Steepest descending line the aircraft follows at ``h_m`` along ``course``, drop over run
        (:func:`mavplan.air.line_sink_gradient`): the limit of a leg's descent."""
        return float(air.line_sink_gradient(self.air_vector(), self.airspeed_mps, h_m, *course))

    def sink_gradient_at(self, h_m: float, course: tuple[float, float] = (0.0, 0.0)) -> float:
        """Steepest descent over the ground at ``h_m`` along ``course``, drop over run."""
        return float(air.sink_gradient(self.air_vector(), self.airspeed_mps, h_m, *course))

    def as_params(self) -> dict[str, float]:
        """These limits as the ArduPilot parameters they stand for (their current names), so that a
        simulated autopilot flies the aircraft the planner planned for: the file's values, then the options."""
        out = {}
        for name, (field_name, scale) in PARAMS.items():
            if name in LEGACY_PARAMS:
                continue
            out[name] = getattr(self, field_name) / scale
        return out

    def updated(self, **changes) -> VehicleLimits:
        """A copy with the given values; ``None`` leaves a value as it is."""
        return replace(self, **{k: v for k, v in changes.items() if v is not None})


#: each limit's range (ArduPilot's parameter ranges, or what a fixed-wing aircraft can be) and unit
LIMITS = {
    "airspeed_mps": (0.0, 150.0, " m/s"),
    "roll_limit_deg": (0.0, 90.0, " degrees"),
    "climb_max_mps": (0.0, 100.0, " m/s"),
    "sink_max_mps": (0.0, 100.0, " m/s"),
    "wp_radius_m": (0.0, 32767.0, " m"),
    "loiter_radius_m": (0.0, 32767.0, " m"),
    "rtl_altitude_m": (-1.0, 32767.0, " m (-1: the current altitude)"),
    "wind_mps": (0.0, 100.0, " m/s"),
    "wind_from_deg": (0.0, 360.0, " degrees"),
    "climb_margin": (0.1, 1.0, ""),
    "climb_lapse": (0.0, 3.0, ""),
    "climb_lag_s": (0.1, 5.0, " s"),
    "sink_min_mps": (0.1, 10.0, " m/s"),
    "isa_dev_k": (-80.0, 60.0, " K"),
    "temperature_c": (-80.0, 60.0, " C"),
    "density_altitude_m": (-2000.0, air.TROPOPAUSE_M, " m"),
    "rtl_autoland": (0.0, 3.0, ""),
    "rtl_radius_m": (0.0, 32767.0, " m"),
    "rally_limit_km": (0.0, 1000.0, " km"),
    "rally_incl_home": (0.0, 1.0, ""),
}
#: how a user names each limit: the option and the ArduPilot parameter
NAMES = {
    "airspeed_mps": "airspeed (--airspeed, AIRSPEED_CRUISE)",
    "roll_limit_deg": "roll limit (--roll-limit, ROLL_LIMIT_DEG)",
    "climb_max_mps": "climb rate (--climb-max, TECS_CLMB_MAX)",
    "sink_max_mps": "sink rate (--sink-max, TECS_SINK_MAX)",
    "wp_radius_m": "waypoint radius (--wp-radius, WP_RADIUS)",
    "loiter_radius_m": "loiter radius (WP_LOITER_RAD)",
    "rtl_altitude_m": "RTL altitude (RTL_ALTITUDE)",
    "wind_mps": "wind speed (--wind)",
    "wind_from_deg": "wind direction (--wind SPEED@FROM_DEG)",
    "climb_margin": "climb margin (--climb-margin, MAVPLAN_CLMB_MARGIN)",
    "climb_lapse": "climb lapse (--climb-lapse, MAVPLAN_CLMB_LAPSE)",
    "climb_lag_s": "height demand's lag (TECS_HDEM_TCONST)",
    "sink_min_mps": "sink rate at THR_MIN (TECS_SINK_MIN)",
    "isa_dev_k": "ISA deviation (--isa-deviation)",
    "temperature_c": "temperature at home (--temperature)",
    "density_altitude_m": "density altitude (--density-altitude)",
    "rtl_autoland": "RTL_AUTOLAND",
    "rtl_radius_m": "RTL loiter radius (RTL_RADIUS)",
    "rally_limit_km": "RALLY_LIMIT_KM",
    "rally_incl_home": "RALLY_INCL_HOME",
}

#: ArduPilot parameter -> (field, scale to SI)
PARAMS = {
    "AIRSPEED_CRUISE": ("airspeed_mps", 1.0),
    "TRIM_ARSPD_CM": ("airspeed_mps", 0.01),
    "ROLL_LIMIT_DEG": ("roll_limit_deg", 1.0),
    "LIM_ROLL_CD": ("roll_limit_deg", 0.01),
    "TECS_CLMB_MAX": ("climb_max_mps", 1.0),
    "TECS_SINK_MAX": ("sink_max_mps", 1.0),
    "WP_RADIUS": ("wp_radius_m", 1.0),
    "WP_LOITER_RAD": ("loiter_radius_m", 1.0),
    "RTL_ALTITUDE": ("rtl_altitude_m", 1.0),
    "ALT_HOLD_RTL": ("rtl_altitude_m", 0.01),
    "RTL_AUTOLAND": ("rtl_autoland", 1.0),
    "RTL_RADIUS": ("rtl_radius_m", 1.0),
    "RALLY_LIMIT_KM": ("rally_limit_km", 1.0),
    "RALLY_INCL_HOME": ("rally_incl_home", 1.0),
    "TECS_HDEM_TCONST": ("climb_lag_s", 1.0),
    "TECS_SINK_MIN": ("sink_min_mps", 1.0),
    # not ArduPilot's: the planner's own, in the same file (ArduPilot ignores unknown names)
    "MAVPLAN_CLMB_MARGIN": ("climb_margin", 1.0),
    "MAVPLAN_CLMB_LAPSE": ("climb_lapse", 1.0),
}


#: older names of parameters :data:`PARAMS` also knows by their current names
LEGACY_PARAMS = frozenset({"TRIM_ARSPD_CM", "LIM_ROLL_CD", "ALT_HOLD_RTL"})


def read_params(path: str | Path) -> dict[str, float]:
    """An ArduPilot parameter file as ``{NAME: value}``."""
    p = Path(path)
    return parse_params(read_text(p, "parameter file", max_bytes=4 * 2**20), p.name)


def parse_params(text: str, name: str = "parameters") -> dict[str, float]:
    """Parameter file text (``NAME VALUE`` or ``NAME,VALUE`` per line, ``#`` comments) as ``{NAME: value}``."""
    params = {}
    for n, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        if len(parts) < 2:
            raise InputError(f"{name}: line {n} is not 'NAME VALUE'")
        value = parse_float(parts[1])
        if value is None:
            raise InputError(f"{name}: line {n}: {parts[1][:30]!r} is not a finite decimal number")
        params[parts[0].upper()] = value
    return params


def limits_from_params(params: dict[str, float] | None = None, **overrides) -> VehicleLimits:
    """ArduPlane's defaults, then the parameter values, then explicit overrides (``None`` ignored)."""
    values = {}
    for name, value in (params or {}).items():
        if name in PARAMS:
            field, scale = PARAMS[name]
            values[field] = value * scale
    for radius in ("loiter_radius_m", "rtl_radius_m"):  # WP_LOITER_RAD's and RTL_RADIUS's sign: the direction
        if radius in values:
            values[radius] = abs(values[radius])
    return VehicleLimits().updated(**values).updated(**overrides)
