"""The parameters the simulated ArduPlane reads, with ArduPlane's defaults (Plane 4.5).

One ``--params`` file drives both the planner (:func:`mavplan.vehicle.limits_from_params`) and
the simulated autopilot (:func:`sim_params`). The limits the planner also reads (AIRSPEED_CRUISE,
ROLL_LIMIT_DEG, TECS_CLMB_MAX, TECS_SINK_MAX, WP_RADIUS, WP_LOITER_RAD, RTL_ALTITUDE, RTL_RADIUS,
RTL_AUTOLAND, RALLY_LIMIT_KM, RALLY_INCL_HOME, TECS_HDEM_TCONST, the climb lag the flown path's model
judges, and TECS_SINK_MIN, which sets the steepest descending line it follows) are taken from
:class:`mavplan.vehicle.VehicleLimits`, so each has one default and one reading of its old name
(TRIM_ARSPD_CM, LIM_ROLL_CD, ALT_HOLD_RTL);
WP_LOITER_RAD and RTL_RADIUS keep their sign here, which ArduPlane reads as the loiter direction
(negative: counter-clockwise), and the planner drops.

Values are in ArduPilot's units (degrees, percent, metres, m/s); the autopilot converts them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from ..errors import InputError
from ..vehicle import PARAMS as VEHICLE_PARAMS
from ..vehicle import VehicleLimits, limits_from_params

#: the planner's limits, by ArduPilot name: the VehicleLimits field each is read from
SHARED = {
    "AIRSPEED_CRUISE": "airspeed_mps",
    "ROLL_LIMIT_DEG": "roll_limit_deg",
    "TECS_CLMB_MAX": "climb_max_mps",
    "TECS_SINK_MAX": "sink_max_mps",
    "WP_RADIUS": "wp_radius_m",
    "WP_LOITER_RAD": "loiter_radius_m",
    "RTL_ALTITUDE": "rtl_altitude_m",
    "RTL_RADIUS": "rtl_radius_m",
    "RTL_AUTOLAND": "rtl_autoland",
    "RALLY_LIMIT_KM": "rally_limit_km",
    "RALLY_INCL_HOME": "rally_incl_home",
    "TECS_HDEM_TCONST": "climb_lag_s",
    "TECS_SINK_MIN": "sink_min_mps",
}

_LIMITS = VehicleLimits()

#: every parameter the simulated autopilot reads, at ArduPlane's default
ARDUPLANE_DEFAULTS: dict[str, float] = {
    **{name: float(getattr(_LIMITS, field)) for name, field in SHARED.items()},
    # L1 navigation (AP_L1_Control)
    "NAVL1_PERIOD": 17.0,  # s
    "NAVL1_DAMPING": 0.75,
    "NAVL1_XTRACK_I": 0.02,
    # TECS (AP_TECS)
    "TECS_TIME_CONST": 5.0,  # s
    "TECS_THR_DAMP": 0.5,
    "TECS_INTEG_GAIN": 0.3,
    "TECS_RLL2THR": 10.0,  # about 10 x the sink rate of a 45 degree turn, m/s
    "TECS_SPDWEIGHT": 1.0,  # 0: pitch holds height, 2: pitch holds speed
    "TECS_PTCH_DAMP": 0.3,
    "TECS_PITCH_MAX": 15.0,  # deg; 0: PTCH_LIM_MAX_DEG
    "TECS_PITCH_MIN": 0.0,  # deg; 0: PTCH_LIM_MIN_DEG
    "TECS_LAND_ARSPD": -1.0,  # m/s; negative: halfway between AIRSPEED_MIN and AIRSPEED_CRUISE
    "TECS_LAND_SINK": 0.25,  # m/s in the flare
    "TECS_LAND_TCONST": 2.0,  # s
    "TECS_LAND_DAMP": 0.5,
    "TECS_LAND_PMAX": 10.0,  # deg in the flare
    "TECS_APPR_SMAX": 0.0,  # m/s on the approach; 0: TECS_SINK_MAX
    "TECS_FLARE_HGT": 1.0,  # m: the flare's sink rate is brought in linearly down to this height
    # attitude and throttle limits
    "PTCH_LIM_MAX_DEG": 20.0,
    "PTCH_LIM_MIN_DEG": -25.0,
    "LEVEL_ROLL_LIMIT": 5.0,  # deg, below TKOFF_LVL_ALT and in the flare
    "THR_MAX": 100.0,  # %
    "THR_MIN": 0.0,  # %
    "TRIM_THROTTLE": 45.0,  # %
    "TKOFF_THR_MAX": 0.0,  # %; 0: THR_MAX
    "TKOFF_LVL_ALT": 10.0,  # m above home
    # airspeed
    "AIRSPEED_MIN": 9.0,  # m/s EAS
    "AIRSPEED_MAX": 22.0,  # m/s EAS
    "STALL_PREVENTION": 1.0,  # the minimum airspeed rises with the load factor in turns
    "MIN_GROUNDSPD": 0.0,  # m/s; the airspeed demand rises to keep at least this over the ground
    # landing (AP_Landing)
    "LAND_FLARE_ALT": 3.0,  # m
    "LAND_FLARE_SEC": 2.0,  # s
    "LAND_PITCH_DEG": 0.0,  # deg, the flare's least pitch
    "LAND_DISARMDELAY": 20.0,  # s after touchdown
    # terrain following (frame-10 items)
    "TERRAIN_LOOKAHEAD": 2000.0,  # m
}

#: older names, as ArduPlane renamed them (4.5): name -> (name, scale)
RENAMED = {
    "LIM_PITCH_MAX": ("PTCH_LIM_MAX_DEG", 0.01),
    "LIM_PITCH_MIN": ("PTCH_LIM_MIN_DEG", 0.01),
    "ARSPD_FBW_MIN": ("AIRSPEED_MIN", 1.0),
    "ARSPD_FBW_MAX": ("AIRSPEED_MAX", 1.0),
    "LAND_PITCH_CD": ("LAND_PITCH_DEG", 0.01),
    "MIN_GNDSPD_CM": ("MIN_GROUNDSPD", 0.01),
}

#: what each parameter may be (ArduPilot's ranges, or what an aircraft can be); the shared ones are
#: checked by VehicleLimits
RANGES = {
    "NAVL1_PERIOD": (1.0, 60.0),
    "NAVL1_DAMPING": (0.6, 1.0),
    "NAVL1_XTRACK_I": (0.0, 0.1),
    "TECS_TIME_CONST": (1.0, 20.0),
    "TECS_THR_DAMP": (0.0, 1.0),
    "TECS_INTEG_GAIN": (0.0, 0.5),
    "TECS_RLL2THR": (0.0, 30.0),
    "TECS_SPDWEIGHT": (0.0, 2.0),
    "TECS_PTCH_DAMP": (0.0, 1.0),
    "TECS_PITCH_MAX": (0.0, 45.0),
    "TECS_PITCH_MIN": (-45.0, 0.0),
    "TECS_LAND_ARSPD": (-1.0, 127.0),
    "TECS_LAND_SINK": (0.0, 2.0),
    "TECS_LAND_TCONST": (1.0, 5.0),
    "TECS_LAND_DAMP": (0.0, 1.0),
    "TECS_LAND_PMAX": (-5.0, 40.0),
    "TECS_APPR_SMAX": (0.0, 20.0),
    "TECS_FLARE_HGT": (0.0, 15.0),
    "PTCH_LIM_MAX_DEG": (0.0, 90.0),
    "PTCH_LIM_MIN_DEG": (-90.0, 0.0),
    "LEVEL_ROLL_LIMIT": (0.0, 45.0),
    "THR_MAX": (0.0, 100.0),
    "THR_MIN": (-100.0, 100.0),
    "TRIM_THROTTLE": (0.0, 100.0),
    "TKOFF_THR_MAX": (0.0, 100.0),
    "TKOFF_LVL_ALT": (0.0, 50.0),
    "AIRSPEED_MIN": (5.0, 100.0),
    "AIRSPEED_MAX": (5.0, 150.0),
    "STALL_PREVENTION": (0.0, 1.0),
    "MIN_GROUNDSPD": (0.0, 100.0),
    "LAND_FLARE_ALT": (0.0, 30.0),
    "LAND_FLARE_SEC": (0.0, 10.0),
    "LAND_PITCH_DEG": (-20.0, 45.0),
    "LAND_DISARMDELAY": (0.0, 127.0),
    "TERRAIN_LOOKAHEAD": (0.0, 10000.0),
}


def sim_params(params: Mapping[str, float] | None) -> dict[str, float]:
    """ArduPlane's defaults (:data:`ARDUPLANE_DEFAULTS`) overlaid by a parameter file's values
    (``{NAME: value}`` as :func:`mavplan.vehicle.read_params` returns it).

    The planner's limits come from :func:`mavplan.vehicle.limits_from_params` of the same values,
    so the two agree; names neither reads are kept as they are (ArduPilot ignores unknown ones).

    Raises:
        InputError: a value out of its range, or limits that do not make an aircraft.
    """
    given = {str(k).upper(): float(v) for k, v in (params or {}).items()}
    limits = limits_from_params(given)  # validates the planner's limits, as the planner does
    out = dict(ARDUPLANE_DEFAULTS)
    for name, value in given.items():
        if name in VEHICLE_PARAMS:
            continue  # through VehicleLimits, below
        target, scale = RENAMED.get(name, (name, 1.0))
        out[target] = value * scale
    for name, field in SHARED.items():
        out[name] = float(getattr(limits, field))
    # the sign of a loiter radius is its direction (ArduPlane); VehicleLimits keeps the magnitude
    for name in ("WP_LOITER_RAD", "RTL_RADIUS"):
        if given.get(name, 0.0) < 0:
            out[name] = -out[name]
    for name, (least, most) in RANGES.items():
        v = out[name]
        if not (math.isfinite(v) and least <= v <= most):
            raise InputError(f"parameter {name} must be from {least:g} to {most:g}, got {v:g}")
    if out["THR_MIN"] >= out["THR_MAX"]:
        raise InputError(f"THR_MIN ({out['THR_MIN']:g}) must be below THR_MAX ({out['THR_MAX']:g})")
    if out["AIRSPEED_MIN"] > out["AIRSPEED_CRUISE"]:
        raise InputError(
            f"AIRSPEED_MIN ({out['AIRSPEED_MIN']:g}) must not be above AIRSPEED_CRUISE ({out['AIRSPEED_CRUISE']:g})"
        )
    return out


def sim_limits(params: Mapping[str, float]) -> VehicleLimits:
    """The planner's :class:`~mavplan.vehicle.VehicleLimits` of a :func:`sim_params` dict."""
    values = {name: params[name] for name in SHARED}
    return limits_from_params(values)
