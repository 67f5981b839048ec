"""The simulated ArduPlane's autopilot: parameters, L1 and TECS, the mission sequencing, and the
flight on JSBSim (:class:`mavplan.sim.plane.SimPlane`).

The sequencing tests fly a point-mass aircraft written here (:class:`PointMass`: bank gives the
turn rate ``g tan(phi) / V``, pitch and throttle the climb and speed through first-order lags),
fast enough to fly whole missions in a fraction of a second; the acceptance tests fly the JSBSim
aircraft. References are independent of the code under test: geodesic distances from pyproj, a
circle fitted to the track by least squares, slopes fitted by numpy.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pyproj import Geod

from mavplan.errors import InputError
from mavplan.mission import Command, Frame, MissionItem
from mavplan.sim.autopilot import Autopilot
from mavplan.sim.guidance import TECS, L1Controller
from mavplan.sim.params import ARDUPLANE_DEFAULTS, sim_params
from mavplan.sim.state import AircraftState
from mavplan.vehicle import limits_from_params, parse_params

GEOD = Geod(ellps="WGS84")
G = 9.80665
HOME = (13.21, 108.005, 300.0)


# ----------------------------------------------------------------------------- a point-mass aircraft


class PointMass:
    """A point-mass aircraft for the sequencing tests: roll and pitch follow their demands with
    first-order lags, the turn rate is ``g tan(roll) / V``, the flight path follows the pitch less
    the angle of attack the speed needs, and the speed follows thrust, drag and gravity. Sea-level
    air (EAS = TAS), flat earth about the start, a steady wind."""

    def __init__(self, lat: float, lon: float, alt: float, heading_deg: float, v: float = 22.0,
                 wind_to_ne: tuple[float, float] = (0.0, 0.0)) -> None:  # fmt: skip
        self.lat0, self.lon0 = lat, lon
        self.n = self.e = 0.0
        self.h = alt
        self.v = v
        self.psi = math.radians(heading_deg)
        self.roll = 0.0
        self.pitch = math.radians(3.0)
        self.gamma = 0.0
        self.thr = 0.3
        self.wind = wind_to_ne
        self.t = 0.0
        # metres per degree, for the state's lat/lon
        self.k_n = GEOD.inv(lon, lat - 0.005, lon, lat + 0.005)[2] / 0.01
        self.k_e = GEOD.inv(lon - 0.005, lat, lon + 0.005, lat)[2] / 0.01

    def alpha(self) -> float:
        # lift balance: 3 degrees at 22 m/s, wings level; more at lower speed and in a turn
        return math.radians(3.0) * (22.0 / self.v) ** 2 / max(math.cos(self.roll), 0.2)

    def step(self, roll_dem: float, pitch_dem: float, thr_dem: float, dt: float) -> None:
        self.roll += (roll_dem - self.roll) * dt / 0.25
        self.pitch += (pitch_dem - self.pitch) * dt / 0.3
        self.thr += (thr_dem - self.thr) * dt / 0.2
        gamma_eq = self.pitch - self.alpha()
        self.gamma += (gamma_eq - self.gamma) * dt / 0.5
        n = 1.0 / max(math.cos(self.roll), 0.2)
        drag = 0.00145 * self.v**2 + 145.0 * n * n / self.v**2
        thrust = 3.6 * self.thr * (1.0 - self.v / 60.0) / (1.0 - 22.0 / 60.0)
        self.v += (thrust - drag - G * math.sin(self.gamma)) * dt
        self.psi += G * math.tan(self.roll) / self.v * dt
        vh = self.v * math.cos(self.gamma)
        self.n += (vh * math.cos(self.psi) + self.wind[0]) * dt
        self.e += (vh * math.sin(self.psi) + self.wind[1]) * dt
        self.h += self.v * math.sin(self.gamma) * dt
        self.t += dt

    def state(self) -> AircraftState:
        vh = self.v * math.cos(self.gamma)
        return AircraftState(
            t_s=self.t, lat_deg=self.lat0 + self.n / self.k_n, lon_deg=self.lon0 + self.e / self.k_e, alt_m=self.h,
            vn_mps=vh * math.cos(self.psi) + self.wind[0], ve_mps=vh * math.sin(self.psi) + self.wind[1],
            vd_mps=-self.v * math.sin(self.gamma), roll_rad=self.roll, pitch_rad=self.pitch, heading_rad=self.psi,
            eas_mps=self.v, tas_mps=self.v, throttle=self.thr,
        )  # fmt: skip


#: the point mass trims at 27 % throttle; its full-throttle climb at 22 m/s is about 6 m/s
POINT_PARAMS = {"TRIM_THROTTLE": 27.0, "AIRSPEED_MIN": 14.0, "TECS_PITCH_MAX": 20.0}


def fly(ap: Autopilot, plane: PointMass, seconds: float, dt: float = 0.02, until_done: bool = True):
    """Fly the point mass under the autopilot; returns the samples (t, n, e, h, v, roll, seq)."""
    out = []
    for _ in range(int(round(seconds / dt))):
        d = ap.update(plane.state(), dt)
        plane.step(d.roll_rad, d.pitch_rad, d.throttle, dt)
        out.append((plane.t, plane.n, plane.e, plane.h, plane.v, plane.roll, ap.current_seq))
        if until_done and ap.done:
            break
    return np.array(out)


def offset(lat: float, lon: float, north_m: float, east_m: float) -> tuple[float, float]:
    """The point ``north_m``, ``east_m`` from (lat, lon), geodesically."""
    lon1, lat1, _ = GEOD.fwd(lon, lat, 0.0, north_m)
    lon2, lat2, _ = GEOD.fwd(lon1, lat1, 90.0, east_m)
    return lat2, lon2


def wp(seq: int, lat: float, lon: float, alt: float, command: int = Command.NAV_WAYPOINT, frame: int = Frame.GLOBAL,
       **params) -> MissionItem:  # fmt: skip
    return MissionItem(seq, frame, command, lat_deg=lat, lon_deg=lon, alt_m=alt, **params)


def mission(*legs, home=HOME) -> list[MissionItem]:
    """Home, then items ``(command, north_m, east_m, alt, params)`` relative to home (AMSL)."""
    items = [wp(0, home[0], home[1], home[2])]
    for k, (command, north, east, alt, params) in enumerate(legs, start=1):
        lat, lon = offset(home[0], home[1], north, east) if (north, east) != (None, None) else (0.0, 0.0)
        items.append(wp(k, lat, lon, alt, command, **params))
    return items


def local(plane: PointMass, lat: float, lon: float) -> tuple[float, float]:
    return (lat - plane.lat0) * plane.k_n, (lon - plane.lon0) * plane.k_e


def fit_circle(n: np.ndarray, e: np.ndarray) -> tuple[float, float, float]:
    """Least-squares circle (Kasa): centre (n, e) and radius."""
    a = np.column_stack([2 * n, 2 * e, np.ones_like(n)])
    b = n**2 + e**2
    (cn, ce, c), *_ = np.linalg.lstsq(a, b, rcond=None)
    return float(cn), float(ce), float(math.sqrt(c + cn**2 + ce**2))


# ----------------------------------------------------------------------------- parameters


def test_sim_params_agree_with_the_planner():
    text = "TRIM_ARSPD_CM 2500\nLIM_ROLL_CD 3500\nWP_LOITER_RAD -80\nTECS_CLMB_MAX 4\nNAVL1_PERIOD 20\n"
    text += "LIM_PITCH_MAX 1800\n"
    given = parse_params(text)
    sim, limits = sim_params(given), limits_from_params(given)
    assert sim["AIRSPEED_CRUISE"] == limits.airspeed_mps == 25.0
    assert sim["ROLL_LIMIT_DEG"] == limits.roll_limit_deg == 35.0
    assert sim["TECS_CLMB_MAX"] == limits.climb_max_mps == 4.0
    assert abs(sim["WP_LOITER_RAD"]) == limits.loiter_radius_m == 80.0 and sim["WP_LOITER_RAD"] < 0  # its direction
    assert sim["NAVL1_PERIOD"] == 20.0 and sim["PTCH_LIM_MAX_DEG"] == 18.0
    # the defaults: ArduPlane's, and the planner's where they share a name
    default_sim, default_limits = sim_params(None), limits_from_params(None)
    assert default_sim["WP_RADIUS"] == default_limits.wp_radius_m
    assert default_sim["RTL_ALTITUDE"] == default_limits.rtl_altitude_m
    assert set(ARDUPLANE_DEFAULTS) <= set(default_sim)
    with pytest.raises(InputError, match="NAVL1_DAMPING"):
        sim_params({"NAVL1_DAMPING": 3.0})
    with pytest.raises(InputError, match="roll limit"):
        sim_params({"ROLL_LIMIT_DEG": 95.0})


# ----------------------------------------------------------------------------- L1 and TECS alone


def test_l1_distance_and_acceleration_follow_the_paper():
    l1 = L1Controller(period_s=17.0, damping=0.75, xtrack_i_gain=0.0, roll_limit_rad=math.radians(45))
    v = 20.0
    assert l1.l1_distance(v) == pytest.approx(0.75 * 17.0 * v / math.pi)
    # on the line, 10 m right of it, flying along it: eta = -asin(10 / L1)
    l1.waypoint(0.0, 10.0, v, 0.0, -1000.0, 0.0, 1000.0, 0.0, 0.02)
    eta = -math.asin(10.0 / l1.l1_distance(v))
    assert l1.lat_accel_mps2 == pytest.approx(4 * 0.75**2 * v * v * math.sin(eta) / l1.l1_distance(v))
    assert l1.xtrack_m == pytest.approx(10.0)
    assert l1.roll_rad == pytest.approx(math.atan(l1.lat_accel_mps2 / G))
    # far off the line it closes it at 45 degrees: the steering aims 45 degrees off the leg
    l1.waypoint(0.0, 5000.0, 0.0, -v, -1000.0, 0.0, 1000.0, 0.0, 0.02)
    assert math.degrees(l1.nav_bearing_rad) == pytest.approx(-45.0)


def test_tecs_holds_a_level_flight_in_trim():
    p = sim_params(POINT_PARAMS)
    tecs = TECS(p)
    plane = PointMass(*HOME, heading_deg=0.0)
    tecs.reset(plane.h, plane.v, plane.pitch, 0.0)
    for _ in range(3000):
        s = plane.state()
        pitch, thr = tecs.update(300.0, 22.0, s.alt_m, s.climb_mps, s.tas_mps, 1.0, 0.0, 0.02)
        plane.step(0.0, pitch, thr, 0.02)
    assert abs(plane.h - 300.0) < 0.5 and abs(plane.v - 22.0) < 0.3
    assert 0.2 < plane.thr < 0.35  # the point mass's trim, found by the integrator


# ----------------------------------------------------------------------------- sequencing on the point mass


def make(items, params=None, heading=None, **kw) -> tuple[Autopilot, PointMass]:
    ap = Autopilot(items, {**POINT_PARAMS, **(params or {})}, **kw)
    if heading is None:
        nxt = next(
            it for it in items[1:] if (it.lat_deg, it.lon_deg) not in ((0, 0), (items[0].lat_deg, items[0].lon_deg))
        )
        heading = GEOD.inv(items[0].lon_deg, items[0].lat_deg, nxt.lon_deg, nxt.lat_deg)[0]
    plane = PointMass(items[0].lat_deg, items[0].lon_deg, items[0].alt_m + 2.0, heading)
    return ap, plane


def test_takeoff_climbs_on_the_launch_heading_then_flies_the_legs():
    items = mission(
        (Command.NAV_TAKEOFF, None, None, 360.0, {"param1": 15.0}),
        (Command.NAV_WAYPOINT, 3000.0, 0.0, 400.0, {}),
        (Command.NAV_WAYPOINT, 3000.0, 3000.0, 400.0, {}),
        (Command.NAV_LOITER_UNLIM, 0.0, 3000.0, 400.0, {}),
    )
    ap, plane = make(items)
    track = fly(ap, plane, 900.0)
    assert ap.done and ap.current_seq == 4
    climb = track[track[:, 6] == 1]
    assert climb[-1, 3] == pytest.approx(360.0, abs=2.0)
    assert np.abs(climb[:, 2]).max() < 5.0  # on the launch heading (north): no drift east in calm air
    texts = [t for _, t in ap.events]
    assert any("takeoff complete" in t for t in texts)
    assert any("item 2: NAV_WAYPOINT" in t for t in texts) and any("item 3: NAV_WAYPOINT" in t for t in texts)


def test_do_jump_repeats_and_the_mission_ends_in_rtl():
    items = mission(
        (Command.NAV_WAYPOINT, 1500.0, 0.0, 300.0, {}),
        (Command.NAV_WAYPOINT, 1500.0, 1500.0, 300.0, {}),
        (Command.NAV_WAYPOINT, 0.0, 1500.0, 300.0, {}),
        (Command.DO_JUMP, None, None, 0.0, {"param1": 1.0, "param2": 2.0}),
        (Command.NAV_WAYPOINT, -1000.0, 500.0, 300.0, {}),
    )
    ap, plane = make(items, heading=0.0)
    track = fly(ap, plane, 2400.0)
    jumps = [t for _, t in ap.events if "DO_JUMP" in t]
    assert jumps == ["item 4: DO_JUMP to item 1 (1 of 2)", "item 4: DO_JUMP to item 1 (2 of 2)"]
    reached_3 = [t for _, t in ap.events if t.startswith("item 3: NAV_WAYPOINT")]
    assert len(reached_3) == 3  # the loop flown three times: once, then twice repeated
    assert any("the mission is complete: RTL" in t for _, t in ap.events)
    assert ap.mode == "RTL" and ap.done
    # it ends circling home at RTL_ALTITUDE above home
    end = track[-500:]
    assert np.abs(end[:, 3] - (HOME[2] + 100.0)).max() < 3.0
    assert np.hypot(end[:, 1], end[:, 2]).max() < 100.0


def test_a_straight_leg_settles_on_the_line_in_a_crosswind():
    items = mission((Command.NAV_WAYPOINT, 8000.0, 0.0, 300.0, {}), (Command.NAV_LOITER_UNLIM, 9000, 0.0, 300.0, {}))
    ap, plane = make(items, heading=30.0)  # launched 30 degrees off the leg
    plane.wind = (0.0, 8.0)  # blowing east, across the leg
    track = fly(ap, plane, 300.0, until_done=False)
    leg = track[(track[:, 6] == 1) & (track[:, 1] > 3000.0)]
    assert np.abs(leg[:, 2]).max() < 2.0


@pytest.mark.parametrize("radius", [60.0, -120.0])
def test_a_loiter_holds_its_radius_and_direction(radius):
    centre = (2000.0, 0.0)
    items = mission((Command.NAV_LOITER_UNLIM, *centre, 300.0, {"param3": radius}))
    ap, plane = make(items, heading=0.0)
    track = fly(ap, plane, 400.0, until_done=False)
    lat, lon = offset(HOME[0], HOME[1], *centre)
    cn, ce = local(plane, lat, lon)
    late = track[track[:, 0] > 250.0]
    fn, fe, r = fit_circle(late[:, 1], late[:, 2])
    assert r == pytest.approx(abs(radius), rel=0.02)
    assert math.hypot(fn - cn, fe - ce) < 2.0
    turn = np.sign(np.mean(late[:, 5]))  # the roll's sign: right (clockwise) for a positive radius
    assert turn == np.sign(radius)


def test_altitude_changes_follow_the_leg_and_the_climb_limit():
    items = mission(
        (Command.NAV_WAYPOINT, 6000.0, 0.0, 420.0, {}),  # 90 m up over 6 km from 330 m: a slope of 1.5 %
        (Command.NAV_WAYPOINT, 7000.0, 0.0, 420.0, {}),
        (Command.NAV_CONTINUE_AND_CHANGE_ALT, None, None, 570.0, {"param1": 1.0}),  # 150 m straight up: climb-limited
        (Command.NAV_LOITER_UNLIM, 20000.0, 0.0, 570.0, {}),
    )
    ap, plane = make(items, heading=0.0)
    plane.h = 330.0  # over 20 m above home: ArduPlane climbs along the leg (below, at once)
    track = fly(ap, plane, 800.0, until_done=False)
    leg = track[(track[:, 6] == 1) & (track[:, 1] > 2000.0) & (track[:, 1] < 5500.0)]
    slope, offset_m = np.polyfit(leg[:, 1], leg[:, 3], 1)
    assert slope == pytest.approx(90.0 / 6000.0, rel=0.05)
    climb = track[(track[:, 6] == 3) & (track[:, 3] > 450.0) & (track[:, 3] < 540.0)]
    rate = np.polyfit(climb[:, 0], climb[:, 3], 1)[0]
    assert rate == pytest.approx(ARDUPLANE_DEFAULTS["TECS_CLMB_MAX"], rel=0.1)
    assert climb[:, 4].min() > 0.9 * 22.0  # the speed held while it climbs


def test_a_climb_beyond_the_aircraft_keeps_its_speed():
    # TECS_CLMB_MAX twice what full throttle gives the point mass (about 6 m/s)
    items = mission((Command.NAV_WAYPOINT, 30000.0, 0.0, 1300.0, {}), (Command.NAV_LOITER_UNLIM, 31000, 0, 1300.0, {}))
    ap, plane = make(items, params={"TECS_CLMB_MAX": 12.0}, heading=0.0)
    track = fly(ap, plane, 300.0, until_done=False)
    up = track[(track[:, 0] > 20.0) & (track[:, 3] < 1250.0)]
    climb = np.polyfit(up[:, 0], up[:, 3], 1)[0]
    assert 5.0 < climb < 7.0  # at what full throttle gives (about 6 m/s), not at what is asked
    # the climb-rate demand winds down to what the aircraft makes good: the speed is held
    assert up[:, 4].min() > 0.9 * 22.0


def test_rtl_mode_returns_home_at_rtl_altitude():
    items = mission((Command.NAV_WAYPOINT, 5000.0, 5000.0, 500.0, {}), (Command.NAV_LOITER_UNLIM, 6000, 6000, 500, {}))
    ap, plane = make(items)
    fly(ap, plane, 150.0, until_done=False)
    ap.set_mode("RTL", plane.t)
    track = fly(ap, plane, 900.0)
    assert ap.mode == "RTL" and ap.done
    dist = np.hypot(track[:, 1], track[:, 2])
    assert dist[-1] < 120.0
    # it descends along the way from 500 m to home + 100 m, and circles there
    assert track[-1, 3] == pytest.approx(HOME[2] + 100.0, abs=3.0)
    assert any(t == "mode RTL" for _, t in ap.events)


def test_a_landing_flares_and_touches_down_on_the_line():
    ground = 300.0
    items = mission(
        (Command.NAV_WAYPOINT, 3000.0, 0.0, 360.0, {}),
        (Command.NAV_WAYPOINT, 3000.0, 1000.0, 360.0, {}),
        (Command.NAV_LAND, 0.0, 1000.0, ground, {}),
    )
    ap, plane = make(items, params={"TKOFF_THR_MAX": 0.0})
    plane.h = 360.0
    ap.load(items)
    touchdown = None
    dt = 0.02
    for _ in range(int(600 / dt)):
        d = ap.update(plane.state(), dt)
        plane.step(d.roll_rad, d.pitch_rad, d.throttle, dt)
        if ap.landing and plane.h <= ground:
            touchdown = (plane.n, plane.e, -plane.state().vd_mps)
            ap.touchdown(plane.t, plane.state())
            break
    assert touchdown is not None and ap.landed and ap.done
    lat, lon = offset(HOME[0], HOME[1], 0.0, 1000.0)
    ln, le = local(plane, lat, lon)
    assert abs(touchdown[1] - le) < 5.0  # on the approach's line (north-south through the point)
    assert abs(touchdown[0] - ln) < 150.0  # near the point along it
    assert touchdown[2] > -1.5  # a flared touchdown, not a dive
    assert any("flare" in t for _, t in ap.events) and any("touchdown" in t for _, t in ap.events)


def test_loiter_to_alt_climbs_over_home_then_leaves_heading_for_the_next_waypoint():
    # build_mission's layout where the path starts higher than the takeoff: a loiter climb over home
    items = mission(
        (Command.NAV_TAKEOFF, None, None, 340.0, {"param1": 15.0}),
        (Command.NAV_LOITER_TO_ALT, 0.0, 0.0, 440.0, {}),
        (Command.NAV_WAYPOINT, 0.0, 4000.0, 440.0, {}),  # east of home; launched north
        (Command.NAV_LOITER_UNLIM, 0.0, 5000.0, 440.0, {}),
    )
    ap, plane = make(items, heading=0.0)
    track = fly(ap, plane, 600.0)
    leave = np.flatnonzero(track[:, 6] == 3)[0]
    t, n, e, h = track[leave, :4]
    assert h == pytest.approx(440.0, abs=5.0)  # within 5 m of the loiter's altitude
    assert math.hypot(n, e) == pytest.approx(60.0, abs=6.0)  # on the circle
    course = math.degrees(math.atan2(track[leave, 2] - track[leave - 5, 2], track[leave, 1] - track[leave - 5, 1]))
    bearing = math.degrees(math.atan2(4000.0 - e, 0.0 - n))
    assert abs((course - bearing + 180) % 360 - 180) < 12.0  # heading for the next waypoint


def test_loiter_turns_and_time_count_from_the_circle():
    items = mission(
        (Command.NAV_LOITER_TURNS, 1500.0, 0.0, 300.0, {"param1": 2.0, "param3": 80.0}),
        (Command.NAV_LOITER_TIME, 1500.0, 1500.0, 300.0, {"param1": 40.0}),
        (Command.NAV_LOITER_UNLIM, 0.0, 1500.0, 300.0, {}),
    )
    ap, plane = make(items, heading=0.0)
    fly(ap, plane, 900.0)
    times = {}
    for t, text in ap.events:
        for k in (1, 2):
            if text.startswith(f"item {k}: ") and "done" in text:
                times[k] = t
    assert set(times) == {1, 2}
    # two turns of an 80 m circle take at least 2 * 2 pi 80 / 22 s, after getting there (~1500 m)
    assert times[1] > 1400.0 / 22.0 + 2 * 2 * math.pi * 80.0 / 22.0
    assert times[2] - times[1] > 40.0 + 1400.0 / 22.0 * 0.8


def test_rtl_goes_to_the_nearest_rally_point():
    from mavplan.rally import rally_items

    lat, lon = offset(HOME[0], HOME[1], 3000.0, 3000.0)
    rally = rally_items([(lat, lon, HOME[2] + 150.0)], HOME[2])
    items = mission(
        (Command.NAV_WAYPOINT, 3000.0, 2000.0, 350.0, {}), (Command.NAV_RETURN_TO_LAUNCH, None, None, 0, {})
    )
    ap, plane = make(items, rally=rally)
    track = fly(ap, plane, 900.0)
    rn, re = local(plane, lat, lon)
    assert math.hypot(track[-1, 1] - rn, track[-1, 2] - re) < 100.0
    assert track[-1, 3] == pytest.approx(HOME[2] + 150.0, abs=3.0)  # at the rally point's altitude
    assert any("rally point" in text for _, text in ap.events)


def test_do_change_speed_and_passed_over_commands():
    items = mission(
        (Command.NAV_WAYPOINT, 1000.0, 0.0, 300.0, {}),
        (183, None, None, 0.0, {"param1": 9.0, "param2": 1500.0}),  # DO_SET_SERVO: no effect on the path
        (Command.DO_CHANGE_SPEED, None, None, 0.0, {"param1": 0.0, "param2": 18.0}),
        (Command.NAV_WAYPOINT, 6000.0, 0.0, 300.0, {}),
        (Command.NAV_LOITER_UNLIM, 7000.0, 0.0, 300.0, {}),
    )
    ap, plane = make(items, heading=0.0)
    track = fly(ap, plane, 250.0, until_done=False)
    before = track[(track[:, 6] == 1) & (track[:, 1] > 300.0)]
    after = track[(track[:, 6] == 4) & (track[:, 1] > 3000.0)]
    assert before[:, 4].mean() == pytest.approx(22.0, abs=0.3)
    assert after[:, 4].mean() == pytest.approx(18.0, abs=0.3)  # from the leg after the waypoint it follows


def test_rtl_autoland_flies_the_landing_sequence():
    items = mission(
        (Command.NAV_WAYPOINT, 2000.0, 0.0, 350.0, {}),
        (Command.NAV_RETURN_TO_LAUNCH, None, None, 0.0, {}),
        (Command.DO_LAND_START, None, None, 0.0, {}),
        (Command.NAV_WAYPOINT, -2000.0, 0.0, 330.0, {}),
        (Command.NAV_LAND, 0.0, 0.0, 300.0, {}),
    )
    ap, plane = make(items, params={"RTL_AUTOLAND": 2.0}, heading=0.0)
    fly(ap, plane, 120.0, until_done=False)
    texts = [text for _, text in ap.events]
    assert any("RTL_AUTOLAND" in text for text in texts)
    assert ap.current_seq in (4, 5) and ap.mode == "AUTO"


def test_terrain_frame_items_follow_the_terrain():
    # terrain rising 2 % northwards from 300 m; a waypoint 80 m above the terrain 6 km north
    def ground(lat, lon):
        return 300.0 + 0.02 * max((lat - HOME[0]) * 110_600.0, 0.0)

    lat, lon = offset(HOME[0], HOME[1], 6000.0, 0.0)
    end = offset(HOME[0], HOME[1], 7000.0, 0.0)
    items = [wp(0, *HOME), wp(1, lat, lon, 80.0, frame=Frame.GLOBAL_TERRAIN_ALT),
             wp(2, *end, 80.0, Command.NAV_LOITER_UNLIM, Frame.GLOBAL_TERRAIN_ALT)]  # fmt: skip
    ap, plane = make(items, heading=0.0, terrain_amsl=ground)
    plane.h = 380.0
    track = fly(ap, plane, 280.0, until_done=False)
    leg = track[(track[:, 6] == 1) & (track[:, 1] > 1000.0) & (track[:, 1] < 5500.0)]
    above = leg[:, 3] - np.array([ground(plane.lat0 + n / plane.k_n, 0.0) for n in leg[:, 1]])
    assert np.abs(above - 80.0).max() < 3.0  # 80 m over the rising ground all along, not a line to the end


def test_set_current_and_the_target():
    items = mission(
        (Command.NAV_WAYPOINT, 3000.0, 0.0, 300.0, {}),
        (Command.NAV_WAYPOINT, 3000.0, 3000.0, 300.0, {}),
        (Command.NAV_LOITER_UNLIM, 0.0, 3000.0, 300.0, {}),
    )
    ap, plane = make(items, heading=0.0)
    fly(ap, plane, 20.0, until_done=False)
    t = ap.target()
    lat, lon = offset(HOME[0], HOME[1], 3000.0, 0.0)
    assert t.seq == 1 and t.lat_deg == pytest.approx(lat, abs=1e-7) and t.lon_deg == pytest.approx(lon, abs=1e-7)
    n = plane.n
    assert t.wp_dist_m == pytest.approx(3000.0 - n, abs=2.0) and t.target_bearing_deg == pytest.approx(0.0, abs=1.0)
    ap.set_current(3)
    fly(ap, plane, 1.0, until_done=False)
    assert ap.current_seq == 3 and ap.target().seq == 3
    s = plane.state()
    b = GEOD.inv(s.lon_deg, s.lat_deg, ap.target().lon_deg, ap.target().lat_deg)[0]
    assert ap.target().target_bearing_deg == pytest.approx(b % 360.0, abs=1.0)


def test_do_set_home_moves_the_rtl_and_loiter_mode_circles_where_it_is():
    new_home = offset(HOME[0], HOME[1], 2000.0, 2000.0)
    items = mission(
        (Command.DO_SET_HOME, *(2000.0, 2000.0), 320.0, {}),
        (Command.NAV_WAYPOINT, 1000.0, 0.0, 350.0, {}),
        (Command.NAV_RETURN_TO_LAUNCH, None, None, 0.0, {}),
    )
    ap, plane = make(items, heading=0.0)
    track = fly(ap, plane, 600.0)
    hn, he = local(plane, *new_home)
    assert math.hypot(track[-1, 1] - hn, track[-1, 2] - he) < 100.0
    assert track[-1, 3] == pytest.approx(320.0 + 100.0, abs=3.0)  # RTL_ALTITUDE above the new home
    ap.set_mode("LOITER", plane.t)
    here = plane.n, plane.e
    track = fly(ap, plane, 120.0, until_done=False)
    late = track[track[:, 0] > track[0, 0] + 60.0]
    cn, ce, r = fit_circle(late[:, 1], late[:, 2])
    assert r == pytest.approx(60.0, rel=0.05) and math.hypot(cn - here[0], ce - here[1]) < 3.0


def test_refused_items():
    with pytest.raises(InputError, match="item 1: command 16001 is not flown by the simulator"):
        Autopilot(mission((16001, 100.0, 0.0, 300.0, {})))
    with pytest.raises(InputError, match="needs a DEM"):
        Autopilot([wp(0, *HOME), wp(1, 13.22, 108.0, 50.0, frame=Frame.GLOBAL_TERRAIN_ALT)])
    with pytest.raises(InputError, match="DO_JUMP to item 9"):
        Autopilot(
            mission((Command.NAV_WAYPOINT, 100.0, 0.0, 300.0, {}), (Command.DO_JUMP, None, None, 0, {"param1": 9}))
        )
    with pytest.raises(InputError, match="pass-by"):
        Autopilot(mission((Command.NAV_WAYPOINT, 100.0, 0.0, 300.0, {"param3": 20.0})))
    ap = Autopilot(mission((Command.NAV_WAYPOINT, 100.0, 0.0, 300.0, {})))
    with pytest.raises(InputError, match="mode ACRO is not flown"):
        ap.set_mode("ACRO", 0.0)


# ----------------------------------------------------------------------------- the JSBSim flight (SimPlane)

LOW_HOME = (13.21, 108.005, 100.0)  # near sea level: EAS2TAS^2 within 2 % of 1, so the loiter is WP_LOITER_RAD's


def flat(height: float):
    return lambda lat, lon: height


def along_across(f, a, b):
    """Each sample's distance along the geodesic leg a -> b and across it (right positive), by pyproj."""
    lat = np.array([s.lat_deg for s in f.states])
    lon = np.array([s.lon_deg for s in f.states])
    az_leg = GEOD.inv(a[1], a[0], b[1], b[0])[0]
    az, _, d = GEOD.inv(np.full(lat.size, a[1]), np.full(lat.size, a[0]), lon, lat)
    rel = np.radians(az - az_leg)
    return d * np.cos(rel), d * np.sin(rel)


def columns(f):
    t = np.array([s.t_s for s in f.states])
    h = np.array([s.alt_m for s in f.states])
    return t, h, np.array(f.seqs)


@pytest.fixture(scope="module")
def legs_flight():
    """Takeoff, a leg north, a 90-degree turn onto a 4 km leg east, a 150 m straight climb, a loiter."""
    from mavplan.sim.plane import fly_items

    items = mission(
        (Command.NAV_TAKEOFF, None, None, 150.0, {"param1": 15.0}),
        (Command.NAV_WAYPOINT, 2500.0, 0.0, 150.0, {}),
        (Command.NAV_WAYPOINT, 2500.0, 4000.0, 150.0, {}),
        (Command.NAV_CONTINUE_AND_CHANGE_ALT, None, None, 300.0, {"param1": 1.0}),
        (Command.NAV_LOITER_UNLIM, 4000.0, 6000.0, 150.0, {}),
        home=LOW_HOME,
    )
    return items, fly_items(items, terrain_amsl=flat(LOW_HOME[2]), end_circles=4)


def test_jsbsim_straight_leg_settles_on_the_line_at_its_altitude(legs_flight):
    items, f = legs_flight
    assert f.ending == "end of mission"
    a, b = (items[2].lat_deg, items[2].lon_deg), (items[3].lat_deg, items[3].lon_deg)
    along, across = along_across(f, a, b)
    t, h, seq = columns(f)
    settled = (seq == 3) & (along > 800.0)  # past the turn's overshoot, 800 m on
    assert settled.sum() > 1000  # over 100 s of the leg
    assert np.abs(across[settled]).max() < 2.0
    assert np.abs(h[settled] - 150.0).max() < 2.0


def test_jsbsim_climbs_at_the_commanded_rate(legs_flight):
    items, f = legs_flight
    t, h, seq = columns(f)
    steady = (seq == 4) & (h > 175.0) & (h < 275.0)  # the middle of the 150 m climb
    rate = np.polyfit(t[steady], h[steady], 1)[0]
    assert rate == pytest.approx(ARDUPLANE_DEFAULTS["TECS_CLMB_MAX"], rel=0.1)
    eas = np.array([s.eas_mps for s in f.states])[steady]
    assert eas.min() > 0.9 * ARDUPLANE_DEFAULTS["AIRSPEED_CRUISE"]


def test_jsbsim_loiter_holds_wp_loiter_rad(legs_flight):
    from mavplan.geodesy import LocalFrame

    items, f = legs_flight
    t, h, seq = columns(f)
    on = seq == 5
    # the last two of the four circles (the first may still be the capture's)
    last = on & (t > t[on][-1] - 2 * 2 * math.pi * 60.0 / 22.0)
    centre = items[5]
    frame = LocalFrame(centre.lat_deg, centre.lon_deg)
    x, y = frame.to_local([s.lat_deg for s in f.states], [s.lon_deg for s in f.states])
    cx, cy, r = fit_circle(np.asarray(y)[last], np.asarray(x)[last])
    assert r == pytest.approx(abs(ARDUPLANE_DEFAULTS["WP_LOITER_RAD"]), rel=0.05)
    assert math.hypot(cx, cy) < 3.0  # about the loiter's centre
    # a loiter's altitude comes back down to the item's and is held there
    assert np.abs(h[last] - 150.0).max() < 2.0


@pytest.fixture(scope="module")
def jump_flight():
    """A square flown twice (DO_JUMP, one repeat), a last waypoint, then ArduPlane's RTL at the end."""
    from mavplan.sim.plane import fly_items

    items = mission(
        (Command.NAV_TAKEOFF, None, None, 180.0, {"param1": 15.0}),
        (Command.NAV_WAYPOINT, 1500.0, 0.0, 200.0, {}),
        (Command.NAV_WAYPOINT, 1500.0, 1500.0, 200.0, {}),
        (Command.DO_JUMP, None, None, 0.0, {"param1": 2.0, "param2": 1.0}),
        (Command.NAV_WAYPOINT, 0.0, 3000.0, 260.0, {}),
        home=LOW_HOME,
    )
    return items, fly_items(items, terrain_amsl=flat(LOW_HOME[2]))


def test_jsbsim_do_jump_repeats_and_the_end_is_an_rtl_home(jump_flight):
    items, f = jump_flight
    texts = [text for _, text in f.events]
    assert [x for x in texts if "DO_JUMP" in x] == ["item 4: DO_JUMP to item 2 (1 of 1)"]
    assert sum(x.startswith("item 3: NAV_WAYPOINT") for x in texts) == 2
    assert any("the mission is complete: RTL" in x for x in texts)
    assert f.ending == "end of mission"
    # the sequence of items flown: the square twice, then the last leg
    seq = [q for k, q in enumerate(f.seqs) if k == 0 or q != f.seqs[k - 1]]
    assert seq == [1, 2, 3, 2, 3, 5]
    # RTL: home at RTL_ALTITUDE (100 m) above home, circling on WP_LOITER_RAD about it
    t, h, _ = columns(f)
    end = t > t[-1] - 30.0
    lat = np.array([s.lat_deg for s in f.states])[end]
    lon = np.array([s.lon_deg for s in f.states])[end]
    _, _, dist = GEOD.inv(np.full(lat.size, LOW_HOME[1]), np.full(lat.size, LOW_HOME[0]), lon, lat)
    assert np.abs(dist - 60.0).max() < 6.0
    assert np.abs(h[end] - (LOW_HOME[2] + 100.0)).max() < 2.0


def test_jsbsim_lands_on_the_point():
    from mavplan.sim.plane import fly_items

    items = mission(
        (Command.NAV_TAKEOFF, None, None, 150.0, {"param1": 15.0}),
        (Command.NAV_WAYPOINT, 3000.0, 0.0, 160.0, {}),
        (Command.NAV_WAYPOINT, 3000.0, 1000.0, 160.0, {}),
        (Command.NAV_LAND, 0.0, 1000.0, LOW_HOME[2], {}),
        home=LOW_HOME,
    )
    f = fly_items(items, terrain_amsl=flat(LOW_HOME[2]))
    assert f.ending == "landed"
    a, b = (items[3].lat_deg, items[3].lon_deg), (items[4].lat_deg, items[4].lon_deg)
    along, across = along_across(f, a, b)
    _, _, leg = GEOD.inv(a[1], a[0], b[1], b[0])
    assert abs(along[-1] - leg) < 40.0 and abs(across[-1]) < 2.0  # on the line, near the point
    last = f.states[-1]
    assert last.climb_mps > -1.0 and last.eas_mps < 16.0  # flared: slow and sinking gently
    assert any("flare" in text for _, text in f.events)


def test_jsbsim_is_deterministic_and_the_seed_matters():
    from mavplan.sim.plane import fly_items

    items = mission((Command.NAV_TAKEOFF, None, None, 150.0, {"param1": 15.0}),
                    (Command.NAV_WAYPOINT, 2000.0, 500.0, 160.0, {}), home=LOW_HOME)  # fmt: skip
    kw = dict(terrain_amsl=flat(LOW_HOME[2]), wind=(6.0, 250.0), turbulence="light", t_max_s=40.0)
    a, b = fly_items(items, seed=3, **kw), fly_items(items, seed=3, **kw)
    c = fly_items(items, seed=4, **kw)
    assert a.states == b.states and a.seqs == b.seqs
    assert a.states != c.states


def test_jsbsim_a_straight_leg_in_a_crosswind():
    from mavplan.sim.plane import fly_items

    items = mission(
        (Command.NAV_TAKEOFF, None, None, 150.0, {"param1": 15.0}),
        (Command.NAV_WAYPOINT, 4000.0, 0.0, 150.0, {}),
        (Command.NAV_LOITER_UNLIM, 5000.0, 0.0, 150.0, {}),
        home=LOW_HOME,
    )
    f = fly_items(items, terrain_amsl=flat(LOW_HOME[2]), wind=(8.0, 270.0), t_max_s=190.0)  # 8 m/s across the leg
    along, across = along_across(f, LOW_HOME[:2], (items[2].lat_deg, items[2].lon_deg))
    settled = (np.array(f.seqs) == 2) & (along > 1500.0)
    assert settled.sum() > 500
    assert np.abs(across[settled]).max() < 2.0


def test_jsbsim_a_25_km_mission_flies_at_100x_real_time():
    import time

    from mavplan.sim.plane import fly_items

    legs = [(5000.0, 0.0), (5000.0, 5000.0), (0.0, 5000.0), (0.0, 9000.0), (4000.0, 9000.0), (4000.0, 4000.0)]
    items = mission((Command.NAV_TAKEOFF, None, None, 300.0, {"param1": 15.0}),
                    *[(Command.NAV_WAYPOINT, n, e, 300.0, {}) for n, e in legs],
                    (Command.NAV_LOITER_UNLIM, 3000.0, 3000.0, 300.0, {}), home=(13.21, 108.005, 250.0))  # fmt: skip
    fly_items(items, t_max_s=5.0)  # JSBSim's first load, out of the timing
    t0 = time.process_time()
    f = fly_items(items, terrain_amsl=flat(250.0))
    cpu = time.process_time() - t0
    assert f.ending == "end of mission"
    speed = f.states[-1].t_s / cpu
    print(f"25 km mission: {f.states[-1].t_s:.0f} s flown in {cpu:.1f} s of CPU, {speed:.0f} x real time")
    assert speed > 100.0
