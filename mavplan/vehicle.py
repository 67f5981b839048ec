"""The aircraft's limits, from ArduPlane parameters: turn radius, climb and sink gradients.

Defaults are ArduPlane's: AIRSPEED_CRUISE 22 m/s, ROLL_LIMIT_DEG 45, TECS_CLMB_MAX and
TECS_SINK_MAX 5 m/s, WP_RADIUS 90 m, WP_LOITER_RAD 60 m, RTL_ALTITUDE 100 m. A parameter
file as MAVProxy or Mission Planner saves it (``NAME VALUE`` per line, comma or white
space separated, ``#`` comments) overrides them; older names (TRIM_ARSPD_CM, LIM_ROLL_CD,
ALT_HOLD_RTL) are understood.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from .errors import InputError
from .fileio import read_text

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

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "rtl_altitude_m" and isinstance(v, (int, float)) and v < 0:
                continue  # ArduPilot's -1: return at the current altitude
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise InputError(f"{f.name} must be a non-negative number, got {v!r}")
        if self.airspeed_mps <= 0:
            raise InputError("airspeed must be positive")
        if not 0 < self.roll_limit_deg < 90:
            raise InputError(f"roll limit must be between 0 and 90 degrees, got {self.roll_limit_deg:g}")
        if self.climb_max_mps >= self.airspeed_mps or self.sink_max_mps >= self.airspeed_mps:
            raise InputError("climb and sink rates must be below the airspeed")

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

    def as_array(self, takeoff_room_m: float = 0.0) -> np.ndarray:
        """``[turn radius, WP_RADIUS, climb gradient, sink gradient, takeoff room]`` for the kernel."""
        return np.array([self.turn_radius_m, self.wp_radius_m, self.climb_gradient, self.sink_gradient, takeoff_room_m])

    def updated(self, **changes) -> VehicleLimits:
        """A copy with the given values; ``None`` leaves a value as it is."""
        return replace(self, **{k: v for k, v in changes.items() if v is not None})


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
}


def read_params(path: str | Path) -> dict[str, float]:
    """An ArduPilot parameter file as ``{NAME: value}``."""
    p = Path(path)
    text = read_text(p, "parameter file")
    params = {}
    for n, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        if len(parts) < 2:
            raise InputError(f"{p.name}: line {n} is not 'NAME VALUE'")
        try:
            params[parts[0].upper()] = float(parts[1])
        except ValueError:
            raise InputError(f"{p.name}: line {n}: {parts[1]!r} is not a number") from None
    return params


def limits_from_params(params: dict[str, float] | None = None, **overrides) -> VehicleLimits:
    """ArduPlane's defaults, then the parameter values, then explicit overrides (``None`` ignored)."""
    values = {}
    for name, value in (params or {}).items():
        if name in PARAMS:
            field, scale = PARAMS[name]
            values[field] = value * scale
    return VehicleLimits().updated(**values).updated(**overrides)
