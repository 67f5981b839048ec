"""The aircraft's limits, from ArduPlane parameters: turn radius, climb and sink gradients.

Defaults are ArduPlane's: AIRSPEED_CRUISE 22 m/s, ROLL_LIMIT_DEG 45, TECS_CLMB_MAX and
TECS_SINK_MAX 5 m/s, WP_RADIUS 90 m, WP_LOITER_RAD 60 m, RTL_ALTITUDE 100 m, RTL_AUTOLAND 0, RTL_RADIUS 0. A parameter
file as MAVProxy or Mission Planner saves it (``NAME VALUE`` per line, comma or white
space separated, ``#`` comments) overrides them; older names (TRIM_ARSPD_CM, LIM_ROLL_CD,
ALT_HOLD_RTL) are understood.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path

from .errors import InputError
from .fileio import parse_float, read_text

G_MPS2 = 9.80665


@dataclass(frozen=True)
class VehicleLimits:
    """What a fixed-wing aircraft can fly. ``wind_mps`` is a margin added to the airspeed for turns."""

    airspeed_mps: float = 22.0
    roll_limit_deg: float = 45.0
    climb_max_mps: float = 5.0
    sink_max_mps: float = 5.0
    wp_radius_m: float = 90.0
    loiter_radius_m: float = 60.0
    #: RTL's altitude above home; negative: return at the current altitude (ArduPilot's -1)
    rtl_altitude_m: float = 100.0
    wind_mps: float = 0.0

    #: RTL_AUTOLAND: non-zero lets an RTL divert to a DO_LAND_START sequence (the check refuses that)
    rtl_autoland: float = 0.0
    #: RTL_RADIUS: the loiter radius at home after an RTL; 0: WP_LOITER_RAD
    rtl_radius_m: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            least, most, unit = LIMITS[f.name]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not least <= v <= most:
                raise InputError(f"{NAMES[f.name]} must be a number from {least:g} to {most:g}{unit}, got {v!r}"[:200])
        if self.airspeed_mps <= 0:
            raise InputError("airspeed (--airspeed, AIRSPEED_CRUISE) must be positive")
        if not 0 < self.roll_limit_deg < 90:
            raise InputError(f"roll limit (--roll-limit) must be between 0 and 90 degrees, got {self.roll_limit_deg:g}")
        if self.climb_max_mps >= self.airspeed_mps or self.sink_max_mps >= self.airspeed_mps:
            raise InputError("climb and sink rates (--climb-max, --sink-max) must be below the airspeed")

    @property
    def rtl_at_current_altitude(self) -> bool:
        """ArduPilot's RTL_ALTITUDE -1: return at the altitude the aircraft has."""
        return self.rtl_altitude_m < 0

    @property
    def turn_radius_m(self) -> float:
        """Smallest turn radius: ``v^2 / (g tan(roll))`` at airspeed plus the wind margin."""
        v = self.airspeed_mps + self.wind_mps
        return v * v / (G_MPS2 * math.tan(math.radians(self.roll_limit_deg)))

    @property
    def climb_gradient(self) -> float:
        """Steepest climb, rise over run, at the TECS climb rate and cruise airspeed."""
        return self.climb_max_mps / math.sqrt(self.airspeed_mps**2 - self.climb_max_mps**2)

    @property
    def sink_gradient(self) -> float:
        """Steepest descent, drop over run."""
        return self.sink_max_mps / math.sqrt(self.airspeed_mps**2 - self.sink_max_mps**2)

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
    "rtl_autoland": (0.0, 3.0, ""),
    "rtl_radius_m": (0.0, 32767.0, " m"),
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
    "wind_mps": "wind margin (--wind)",
    "rtl_autoland": "RTL_AUTOLAND",
    "rtl_radius_m": "RTL loiter radius (RTL_RADIUS)",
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
}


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
