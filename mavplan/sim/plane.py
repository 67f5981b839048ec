"""The simulated ArduPlane: the JSBSim airframe, ArduPlane's attitude loops and its autopilot, stepped together.

:class:`SimPlane` is sans-IO: the caller advances time (:meth:`SimPlane.advance`). Each airframe
step (100 Hz) runs the attitude loops (:class:`~mavplan.sim.attitude.AttitudeController`); every
``1 / nav_hz`` the autopilot (:class:`~mavplan.sim.autopilot.Autopilot`) navigates; every
``1 / SAMPLE_HZ`` a sample is kept. Same inputs, same seed: the same track, bit for bit.

Before it is armed the aircraft sits at home (:attr:`SimPlane.state`) and no time passes. Armed in
AUTO it is launched: airborne :data:`LAUNCH_HEIGHT_M` over home's ground, wings level and trimmed,
at AIRSPEED_CRUISE (EAS), on the course from home to the first position the mission flies to
(:func:`launch_course_deg`, the course :func:`mavplan.planner.launch_course_deg` gives the climb-out
the check judges): a catapult or hand launch at flying speed, which is what the check's climb-out
from home at the design climb assumes; a slower launch would first trade height for speed.

JSBSim's ground follows ``terrain_amsl`` under the aircraft (10 Hz); ground contact on a
NAV_LAND's approach or flare is a touchdown (:attr:`SimPlane.landed`), anywhere else a crash
(:attr:`SimPlane.crashed`), as is the aircraft below the terrain. Either ends the flight: the
airframe is no longer stepped.

:func:`fly_items` flies a mission from the launch to its end in one call, for a worker process.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pyproj import Geod

from ..errors import InputError
from ..mission import Command, MissionItem
from .airframe import Airframe
from .attitude import AttitudeController
from .autopilot import POSITION_COMMANDS, Autopilot
from .state import AircraftState, AttitudeDemand
from .track import SAMPLE_HZ

GEOD = Geod(ellps="WGS84")
#: the launch: this high over home's ground
LAUNCH_HEIGHT_M = 2.0
#: the launch run: within this distance of home the aircraft flies over home's own ground (a catapult
#: or hand launch, within metres of a ground no 1" DEM pixel resolves: the check leaves the climb-out's
#: first two cells unjudged for the same reason, :data:`mavplan.flightpath.TAKEOFF_RUN_CELLS`)
LAUNCH_RUN_M = 60.0
#: how often the ground under the aircraft is looked up and contact is judged (Hz)
GROUND_HZ = 10.0


def launch_course_deg(items: Sequence[MissionItem]) -> float:
    """The true course (degrees, 0-360) from home to the first position the mission flies to that is
    not home itself (a takeoff or a loiter over home is not), or 0 when there is none."""
    home = items[0]
    for it in items[1:]:
        if it.command not in POSITION_COMMANDS:
            continue
        if (it.lat_deg, it.lon_deg) in ((0.0, 0.0), (home.lat_deg, home.lon_deg)):
            continue
        course, _, dist = GEOD.inv(home.lon_deg, home.lat_deg, it.lon_deg, it.lat_deg)
        if dist > 1.0:
            return float(course) % 360.0
    return 0.0


class SimPlane:
    """Airframe + AttitudeController + Autopilot stepped together: the simulated ArduPlane.

    ``items[0]`` is home; the aircraft launches from it when armed in AUTO. ``wind``: (speed m/s,
    from degrees); ``turbulence``: None, 'light', 'moderate' or 'severe', drawn from ``seed``;
    ``isa_dev_k``: the air's ISA deviation. ``params``: the ArduPilot parameter file's values
    (the autopilot's, and the attitude loops' gains by ArduPlane's names).

    Raises:
        InputError: a mission the autopilot does not fly, an aircraft JSBSim cannot load, a bad
            wind, turbulence or rate.
    """

    def __init__(
        self,
        items: Sequence[MissionItem],
        *,
        params: Mapping[str, float] | None = None,
        aircraft: str | Path | None = None,
        terrain_amsl: Callable[[float, float], float] | None = None,
        wind: tuple[float, float] = (0.0, 0.0),
        turbulence: str | None = None,
        seed: int = 0,
        isa_dev_k: float = 0.0,
        dt_s: float = 1 / 100,
        nav_hz: float = 50.0,
        rally: Sequence[MissionItem] = (),
        end_circles: int = 2,
    ) -> None:
        if not (isinstance(nav_hz, (int, float)) and 1.0 <= nav_hz <= 1.0 / dt_s):
            raise InputError(f"the navigation rate must be from 1 Hz to the airframe's {1 / dt_s:g} Hz, got {nav_hz!r}")
        self.terrain_amsl = terrain_amsl
        self.autopilot = Autopilot(items, params, terrain_amsl, rally=rally, end_circles=end_circles)
        self.airframe = Airframe(aircraft, dt_s=dt_s)
        self.attitude = AttitudeController(params)
        self.airframe.set_wind(float(wind[0]), float(wind[1]))
        self.airframe.set_turbulence(turbulence, seed)
        self.isa_dev_k = float(isa_dev_k)
        self.dt_s = self.airframe.dt_s
        self._nav_every = max(1, round(1.0 / (nav_hz * self.dt_s)))
        self._sample_every = max(1, round(1.0 / (SAMPLE_HZ * self.dt_s)))
        self._ground_every = max(1, round(1.0 / (GROUND_HZ * self.dt_s)))
        self.armed = False
        self.launched = False
        self._in_launch_run = False
        self.landed = False
        self.crashed = False
        self.t_s = 0.0
        self._steps = 0
        self._demand = AttitudeDemand(0.0, 0.0, 0.0)
        self._first_sample = False
        #: the mission item active at each sample of the last :meth:`advance`
        self.sample_seqs: list[int] = []
        self.state = self._parked()

    # ------------------------------------------------------------------ commands

    def _parked(self) -> AircraftState:
        lat, lon, alt = self.autopilot.home
        return AircraftState(self.t_s, lat, lon, max(alt, self._ground(lat, lon, alt)), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def _ground(self, lat: float, lon: float, default: float) -> float:
        if self.terrain_amsl is None:
            return default
        g = float(self.terrain_amsl(lat, lon))
        return g if math.isfinite(g) else default

    def load(self, items: Sequence[MissionItem]) -> None:
        """A new mission (the vehicle side of an upload). In flight the aircraft keeps its home and
        goes on at the same item number, as ArduPlane does; on the ground it starts afresh.

        Raises:
            InputError: a mission the autopilot does not fly (the one flying is kept).
        """
        if self.launched and not (self.landed or self.crashed):
            self.autopilot.load(items, keep_home=True)
        else:
            self.autopilot.load(items)
            self.state = self._parked()

    def arm(self) -> bool:
        """Arm; in AUTO this launches. False once the flight has ended (landed or crashed)."""
        if self.landed or self.crashed:
            return False
        self.armed = True
        if self.autopilot.mode == "AUTO" and not self.launched:
            self._launch()
        return True

    def disarm(self) -> None:
        """Disarm: on the ground it stays there; in the air the motor stops (the autopilot still steers)."""
        self.armed = False

    def set_mode(self, mode: str) -> None:
        """Change mode (:data:`mavplan.sim.autopilot.MODES`); armed and switched to AUTO on the ground, it launches.

        Raises:
            InputError: a mode the simulator does not fly.
        """
        self.autopilot.set_mode(mode, self.t_s)
        if self.armed and self.autopilot.mode == "AUTO" and not self.launched:
            self._launch()

    def _launch(self) -> None:
        lat, lon, home_alt = self.autopilot.home
        items = self.autopilot.items
        ground = self._ground(lat, lon, home_alt)
        heading = launch_course_deg(items)
        eas = self.autopilot.params["AIRSPEED_CRUISE"]
        self.state = self.airframe.start(
            lat, lon, max(home_alt, ground) + LAUNCH_HEIGHT_M, heading, eas, ground_m=ground, isa_dev_k=self.isa_dev_k
        )
        trimmed = self.airframe.trimmed
        self.attitude.reset(trimmed.controls if trimmed is not None else None)
        self._demand = AttitudeDemand(0.0, self.state.pitch_rad, trimmed.throttle if trimmed is not None else 0.5)
        self.launched = True
        self._in_launch_run = True
        self.t_s = 0.0
        self._steps = 0
        self._first_sample = True
        self.autopilot.events.append((0.0, f"launch on {heading:03.0f} deg at {eas:g} m/s"))

    # ------------------------------------------------------------------ time

    def advance(self, seconds: float) -> list[AircraftState]:
        """Fly ``seconds`` (whole airframe steps); the samples at :data:`~mavplan.sim.track.SAMPLE_HZ`
        on the way (``t_s`` from the launch; the launch itself is the first). The mission item
        active at each is :attr:`sample_seqs`. Before the launch, and after a landing or a crash,
        nothing is flown and no sample is given."""
        self.sample_seqs = []
        if not self.launched or self.landed or self.crashed:
            return []
        samples: list[AircraftState] = []
        seqs = self.sample_seqs
        ap = self.autopilot
        if self._first_sample:
            self._first_sample = False
            samples.append(self.state)
            seqs.append(ap.current_seq)
        n = max(0, round(seconds / self.dt_s))
        af, att = self.airframe, self.attitude
        dt = self.dt_s
        nav_dt = dt * self._nav_every
        nav_every, sample_every, ground_every = self._nav_every, self._sample_every, self._ground_every
        state, demand = self.state, self._demand
        steps = self._steps
        for _ in range(n):
            if steps % nav_every == 0:
                demand = ap.update(state, nav_dt)
                if not self.armed:
                    demand = AttitudeDemand(demand.roll_rad, demand.pitch_rad, 0.0)
            state = af.step(att.update(demand, state, dt))
            steps += 1
            if steps % ground_every == 0 and self._contact(state):
                samples.append(state)  # the touchdown or the crash itself is the last sample
                seqs.append(ap.current_seq)
                break
            if steps % sample_every == 0:
                samples.append(state)
                seqs.append(ap.current_seq)
        self.state, self._demand, self._steps = state, demand, steps
        self.t_s = steps * dt
        return samples

    def _contact(self, s: AircraftState) -> bool:
        """Keep JSBSim's ground under the aircraft; True when the flight ends here (touchdown or crash)."""
        home_lat, home_lon, home_alt = self.autopilot.home
        ground = self._ground(s.lat_deg, s.lon_deg, home_alt)
        if self._in_launch_run:
            self._in_launch_run = GEOD.inv(home_lon, home_lat, s.lon_deg, s.lat_deg)[2] < LAUNCH_RUN_M
            if self._in_launch_run:
                ground = min(ground, self._ground(home_lat, home_lon, home_alt))
        self.airframe.set_ground_m(ground)
        touching = self.airframe.on_ground or s.alt_m < ground
        if not touching:
            return False
        ap = self.autopilot
        if ap.flaring:  # a touchdown only out of the flare: meeting the ground on the approach is a crash
            ap.touchdown(s.t_s, s)
            self.landed = True
        else:
            self.crashed = True
            ap.events.append((s.t_s, f"crashed: {s.alt_m - ground:+.1f} m over the ground at {s.lat_deg:.6f},"
                                     f"{s.lon_deg:.6f} (item {ap.current_seq})"))  # fmt: skip
        self.armed = self.armed and not self.crashed
        return True


@dataclass
class Flight:
    """One flight from the launch: the samples, the item active at each, what happened, how it ended."""

    states: list[AircraftState] = field(default_factory=list)
    seqs: list[int] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)
    #: 'end of mission', 'landed', 'crashed', 'timeout' or 'interrupted'
    ending: str = "timeout"


def default_t_max_s(
    items: Sequence[MissionItem], params: Mapping[str, float] | None = None, end_circles: int = 2
) -> float:
    """A time limit that an ordinary flight of the mission ends well within: three times its
    legs at AIRSPEED_CRUISE, its timed loiters and turns, and the end's circles, plus ten minutes."""
    from .params import sim_params

    p = sim_params(params)
    v = p["AIRSPEED_CRUISE"]
    radius = abs(p["WP_LOITER_RAD"]) or 60.0
    home = items[0]
    last = (home.lat_deg, home.lon_deg)
    length = extra = 0.0
    for it in items[1:]:
        if it.command in POSITION_COMMANDS and (it.lat_deg, it.lon_deg) != (0.0, 0.0):
            length += GEOD.inv(last[1], last[0], it.lon_deg, it.lat_deg)[2]
            last = (it.lat_deg, it.lon_deg)
        if it.command == Command.NAV_LOITER_TIME:
            extra += max(it.param1, 0.0)
        elif it.command == Command.NAV_LOITER_TURNS:
            extra += max(it.param1, 0.0) * 2 * math.pi * max(abs(it.param3), radius) / v
    length += GEOD.inv(last[1], last[0], home.lon_deg, home.lat_deg)[2]  # a way home
    circles = (end_circles + 1) * 2 * math.pi * 2 * radius / v
    return 3.0 * length / v + 2.0 * extra + circles + 600.0


def fly_items(
    items: Sequence[MissionItem],
    *,
    params: Mapping[str, float] | None = None,
    aircraft: str | Path | None = None,
    terrain_amsl: Callable[[float, float], float] | None = None,
    wind: tuple[float, float] = (0.0, 0.0),
    turbulence: str | None = None,
    seed: int = 0,
    isa_dev_k: float = 0.0,
    dt_s: float = 1 / 100,
    nav_hz: float = 50.0,
    rally: Sequence[MissionItem] = (),
    end_circles: int = 2,
    t_max_s: float | None = None,
) -> Flight:
    """Fly a mission in one call (a worker's): armed in AUTO at home, until it lands, crashes, holds
    the end's loiter for ``end_circles`` circles, or ``t_max_s`` (None: :func:`default_t_max_s`)."""
    plane = SimPlane(
        items, params=params, aircraft=aircraft, terrain_amsl=terrain_amsl, wind=wind, turbulence=turbulence,
        seed=seed, isa_dev_k=isa_dev_k, dt_s=dt_s, nav_hz=nav_hz, rally=rally, end_circles=end_circles,
    )  # fmt: skip
    limit = default_t_max_s(items, params, end_circles) if t_max_s is None else float(t_max_s)
    plane.set_mode("AUTO")
    plane.arm()
    out = Flight()
    chunk = 1.0  # the end is seen within a second of simulated time
    try:
        while True:
            states = plane.advance(min(chunk, max(limit - plane.t_s, 0.0)))
            out.states.extend(states)
            out.seqs.extend(plane.sample_seqs)
            ap = plane.autopilot
            if plane.crashed:
                out.ending = "crashed"
            elif plane.landed:
                out.ending = "landed"
            elif ap.done:
                out.ending = "end of mission"
            elif plane.t_s < limit - 1e-9:
                continue
            break
    except KeyboardInterrupt as exc:  # Ctrl-C: the flight so far goes with it (``exc.flight``), as ``fly``'s does
        out.ending = "interrupted"
        out.events = list(plane.autopilot.events)
        exc.flight = out
        raise
    out.events = list(plane.autopilot.events)
    return out
