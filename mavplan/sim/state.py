"""What passes between the simulator's parts: the aircraft's state, the autopilot's demands, the controls.

Every quantity is SI and named with its unit; angles in radians inside, degrees only at the
edges (lat/lon, headings in options and files). Velocities are over the ground in NED
(north, east, down); ``heading_rad`` is true heading, 0 north, clockwise.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class AircraftState:
    """The aircraft at one instant, as the flight-dynamics model (or a vehicle's telemetry) gives it."""

    t_s: float
    lat_deg: float
    lon_deg: float
    #: altitude above mean sea level (EGM96, as the DEM's heights and ArduPilot's AMSL)
    alt_m: float
    vn_mps: float
    ve_mps: float
    vd_mps: float
    roll_rad: float
    pitch_rad: float
    heading_rad: float
    #: body rates
    p_rps: float = 0.0
    q_rps: float = 0.0
    r_rps: float = 0.0
    eas_mps: float = 0.0
    tas_mps: float = 0.0
    throttle: float = 0.0

    @property
    def ground_speed_mps(self) -> float:
        return (self.vn_mps**2 + self.ve_mps**2) ** 0.5

    @property
    def climb_mps(self) -> float:
        return -self.vd_mps


@dataclass(frozen=True)
class AttitudeDemand:
    """What the navigation and energy controllers ask of the attitude loops (ArduPlane's
    nav_roll_cd, nav_pitch_cd and throttle)."""

    roll_rad: float
    pitch_rad: float
    #: 0..1
    throttle: float


@dataclass(frozen=True)
class Controls:
    """Control-surface and throttle commands, normalised as JSBSim's ``fcs/*-cmd-norm``."""

    #: -1..1, positive rolls right
    aileron: float
    #: -1..1, positive pitches the nose DOWN (JSBSim's convention: stick forward)
    elevator: float
    #: -1..1, positive yaws right
    rudder: float
    #: 0..1
    throttle: float
