"""The shipped JSBSim aircraft, its airframe wrapper and the attitude loops (issue 23).

The aircraft's performance is measured against mavplan.vehicle.VehicleLimits' defaults (22 m/s
EAS, 45 degree roll limit, TECS_CLMB_MAX 5 m/s), and the physics against independent references:
the ISA air model of mavplan.air, the stall speed of the lift equation, the radius of a
coordinated turn, a circle fitted in pyproj's local projection.
"""

from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import jsbsim
import numpy as np
import pyproj
import pytest

from mavplan import air
from mavplan.errors import InputError
from mavplan.sim.airframe import DEFAULT_AIRCRAFT, Airframe
from mavplan.sim.attitude import ATTITUDE_DEFAULTS, AttitudeController
from mavplan.sim.state import AttitudeDemand, Controls
from mavplan.vehicle import VehicleLimits

G = 9.80665
LIMITS = VehicleLimits()
LAT, LON = 13.2, 108.0


def _xml_lift_table() -> tuple[np.ndarray, np.ndarray]:
    """The CL(alpha) table of the shipped XML: read from the file, not from the simulation."""
    root = ET.parse(DEFAULT_AIRCRAFT).getroot()
    for fn in root.iter("function"):
        if fn.get("name") == "aero/mavplan/CL-alpha":
            rows = [list(map(float, r.split())) for r in fn.find(".//tableData").text.strip().splitlines()]
            a = np.array(rows)
            return a[:, 0], a[:, 1]
    raise AssertionError("no CL-alpha table in the XML")


ALPHAS, CLS = _xml_lift_table()
ALPHA_CLMAX = float(ALPHAS[np.argmax(CLS)])
CLMAX = float(CLS.max())


class Hold:
    """A test's outer loop (not the autopilot's TECS): altitude on pitch, airspeed on throttle,
    both PI about the trim; or, with ``full_throttle``, airspeed on pitch at full power."""

    def __init__(self, trim, alt_m: float, eas_mps: float, full_throttle: bool = False) -> None:
        self.trim, self.alt, self.eas, self.full = trim, alt_m, eas_mps, full_throttle
        self.i_pitch = self.i_thr = 0.0

    def demand(self, st, roll_rad: float, dt: float) -> AttitudeDemand:
        e_v = self.eas - st.eas_mps
        if self.full:  # too slow: nose down
            pitch = self.trim.pitch_rad + math.radians(-2.0 * e_v) + self.i_pitch
            self.i_pitch += math.radians(-0.5 * e_v) * dt
            return AttitudeDemand(roll_rad, pitch, 1.0)
        e_h = self.alt - st.alt_m
        pitch = self.trim.pitch_rad + math.radians(min(max(0.8 * e_h - 2.0 * st.climb_mps, -10.0), 10.0)) + self.i_pitch
        self.i_pitch += math.radians(0.15 * e_h) * dt
        thr = self.trim.throttle + 0.08 * e_v + self.i_thr
        self.i_thr += 0.04 * e_v * dt
        return AttitudeDemand(roll_rad, pitch, min(max(thr, 0.0), 1.0))


def fly(af: Airframe, ctl: AttitudeController, hold: Hold, roll_of_t, seconds: float):
    """Fly ``seconds``; every step's (state, demand, controls)."""
    st, out = af.state(), []
    for _ in range(round(seconds / af.dt_s)):
        d = hold.demand(st, roll_of_t(st.t_s), af.dt_s)
        c = ctl.update(d, st, af.dt_s)
        st = af.step(c)
        out.append((st, d, c))
    return out


def launch(alt_m=500.0, eas=22.0, heading=0.0, ground_m=0.0, **kw):
    af = Airframe()
    af.start(LAT, LON, alt_m, heading, eas, ground_m=ground_m, **kw)
    ctl = AttitudeController()
    ctl.reset(af.trimmed.controls)
    return af, ctl


@pytest.fixture(scope="module")
def trims():
    af = Airframe()
    return {alt: af.trim(alt, LIMITS.airspeed_mps) for alt in (0.0, 3000.0)}


# -- the aircraft's performance against VehicleLimits ------------------------------------------


@pytest.mark.parametrize("alt", [0.0, 3000.0])
def test_level_trim_at_cruise(trims, alt):
    t = trims[alt]
    assert t.converged
    assert 0.05 < t.throttle < 0.95  # strictly inside, with room both ways
    assert -0.9 < t.elevator < 0.9
    assert t.alpha_rad < ALPHA_CLMAX - math.radians(5)  # well below the stall
    # and the trim flies: five seconds hands-off (wings held level) keep height and speed
    af = Airframe()
    af.start(LAT, LON, alt + 0.5, 0.0, LIMITS.airspeed_mps, ground_m=alt - 500.0)
    ctl = AttitudeController()
    ctl.reset(af.trimmed.controls)
    st0 = af.state()
    for _ in range(500):
        st = af.step(ctl.update(AttitudeDemand(0.0, t.pitch_rad, t.throttle), af.state(), af.dt_s))
    assert abs(st.alt_m - st0.alt_m) < 1.0
    assert abs(st.eas_mps - LIMITS.airspeed_mps) < 0.2


def test_tas_at_3000_matches_the_air_model(trims):
    af, _ = launch(alt_m=3000.0)
    assert af.state().tas_mps == pytest.approx(LIMITS.tas_at(3000.0), rel=0.01)
    assert af.state().eas_mps == pytest.approx(LIMITS.airspeed_mps, rel=0.005)


def test_isa_deviation_reaches_jsbsim():
    af = Airframe()
    for dev in (20.0, -15.0):
        st = af.start(LAT, LON, 0.0, 0.0, 22.0, ground_m=-100.0, isa_dev_k=dev)
        # atmosphere/delta-T is in Rankine: the temperature is ISA's plus the deviation in kelvin
        assert af.property("atmosphere/T-R") / 1.8 == pytest.approx(air.T0_K + dev, abs=0.05)
        rho = af.property("atmosphere/rho-slugs_ft3") * 515.378818
        assert rho / 1.225 == pytest.approx(air.density_ratio(0.0, dev), rel=0.002)
        assert st.tas_mps == pytest.approx(VehicleLimits(isa_dev_k=dev).tas_at(0.0), rel=0.002)
        st = af.start(LAT, LON, 3000.0, 0.0, 22.0, ground_m=-100.0, isa_dev_k=dev)
        assert af.property("atmosphere/T-R") / 1.8 == pytest.approx(air.T0_K - 0.0065 * 3000 + dev, abs=0.1)
        # JSBSim holds the sea-level pressure and mavplan.air the pressure altitude: 1.3 % apart at 3 km
        assert st.tas_mps == pytest.approx(VehicleLimits(isa_dev_k=dev).tas_at(3000.0), rel=0.015)


def test_full_throttle_climb_at_sea_level():
    af, ctl = launch(alt_m=30.0, ground_m=0.0)
    hold = Hold(af.trimmed, 0.0, LIMITS.airspeed_mps, full_throttle=True)
    log = fly(af, ctl, hold, lambda t: 0.0, 40.0)
    window = [s for s, _, _ in log if s.t_s >= 28.0]
    climb = (window[-1].alt_m - window[0].alt_m) / (window[-1].t_s - window[0].t_s)
    eas = np.mean([s.eas_mps for s in window])
    print(f"full-throttle climb {climb:.2f} m/s at {eas:.2f} m/s EAS, {window[0].alt_m:.0f}-{window[-1].alt_m:.0f} m")
    assert abs(eas - LIMITS.airspeed_mps) < 0.5  # at the cruise airspeed, as TECS climbs
    assert window[-1].alt_m < 400.0  # still near sea level
    assert climb >= LIMITS.climb_max_mps


def test_stall_speed():
    """The stall speed: the lowest EAS at which a level trim exists below CLmax's alpha (bisection)."""
    af = Airframe()
    af.trim(0.0, 22.0)
    lo, hi = 8.0, 16.0
    while hi - lo > 0.05:
        mid = 0.5 * (lo + hi)
        t = af.trim(0.0, mid)
        if t.converged and t.alpha_rad <= ALPHA_CLMAX:
            hi = mid
        else:
            lo = mid
    vs = hi
    # the lift equation: W = 1/2 rho0 Vs^2 S CLmax (the elevator's download and the thrust shift it a little)
    formula = math.sqrt(2 * af.mass_kg * G / (1.225 * af.wing_area_m2 * CLMAX))
    print(f"stall {vs:.2f} m/s EAS (trim), lift equation {formula:.2f} m/s")
    assert vs <= 15.0
    assert vs == pytest.approx(formula, rel=0.05)


def test_45_degree_turn_radius():
    af, ctl = launch(alt_m=500.0)
    hold = Hold(af.trimmed, 500.0, LIMITS.airspeed_mps)
    bank = math.radians(LIMITS.roll_limit_deg)
    log = fly(af, ctl, hold, lambda t: bank, 45.0)
    window = [s for s, _, _ in log if s.t_s >= 20.0][::10]  # 25 s, nearly two circles, at 10 Hz
    lat0, lon0 = np.mean([s.lat_deg for s in window]), np.mean([s.lon_deg for s in window])
    local = pyproj.Proj(proj="aeqd", lat_0=lat0, lon_0=lon0, datum="WGS84")
    x, y = local([s.lon_deg for s in window], [s.lat_deg for s in window])
    x, y = np.asarray(x), np.asarray(y)
    # Kasa's algebraic circle fit: x^2 + y^2 = 2 a x + 2 b y + c
    a_, b_, c_ = np.linalg.lstsq(np.c_[2 * x, 2 * y, np.ones_like(x)], x**2 + y**2, rcond=None)[0]
    r_fit = math.sqrt(c_ + a_**2 + b_**2)
    tas = np.mean([s.tas_mps for s in window])
    phi = np.mean([s.roll_rad for s in window])
    r_formula = tas**2 / (G * math.tan(phi))
    print(
        f"45 deg turn: fitted R {r_fit:.1f} m, TAS^2/(g tan phi) {r_formula:.1f} m (TAS {tas:.2f}, bank "
        f"{math.degrees(phi):.2f} deg)"
    )
    assert abs(math.degrees(phi) - LIMITS.roll_limit_deg) < 1.0
    assert max(abs(s.alt_m - 500.0) for s in window) < 5.0  # a level turn
    assert r_fit == pytest.approx(r_formula, rel=0.05)


# -- the attitude loops ------------------------------------------------------------------------


def test_roll_step_settles_without_overshoot():
    af, ctl = launch(alt_m=500.0)
    hold = Hold(af.trimmed, 500.0, LIMITS.airspeed_mps)
    target = math.radians(30.0)
    log = fly(af, ctl, hold, lambda t: 0.0 if t < 1.0 else target, 6.0)
    after = [(s.t_s - 1.0, s.roll_rad) for s, _, _ in log if s.t_s >= 1.0]
    overshoot = max(r for _, r in after) - target
    outside = [t for t, r in after if abs(r - target) > 0.1 * target]
    settle = max(outside) if outside else 0.0
    print(f"roll step 0->30 deg: settles (10 %) in {settle:.2f} s, overshoot {math.degrees(overshoot):.2f} deg")
    assert settle <= 2.0
    assert overshoot <= 0.2 * target


def test_pitch_held_in_level_flight():
    af, ctl = launch(alt_m=500.0)
    hold = Hold(af.trimmed, 500.0, LIMITS.airspeed_mps)
    log = fly(af, ctl, hold, lambda t: 0.0, 20.0)
    err = [abs(s.pitch_rad - d.pitch_rad) for s, d, _ in log if s.t_s >= 1.0]
    alt = [abs(s.alt_m - 500.0) for s, _, _ in log]
    assert math.degrees(max(err)) <= 0.5
    assert max(alt) < 2.0
    # a pitch step of 5 degrees is followed, and then held as closely
    t0 = af.t_s
    demand = AttitudeDemand(0.0, af.trimmed.pitch_rad + math.radians(5.0), 0.6)
    errs = []
    for _ in range(600):
        st = af.step(ctl.update(demand, af.state(), af.dt_s))
        if st.t_s - t0 >= 2.0:
            errs.append(abs(st.pitch_rad - demand.pitch_rad))
    assert math.degrees(max(errs)) <= 0.5


def test_gains_scale_with_airspeed_and_params_override():
    ctl = AttitudeController({"RLL_RATE_P": 0.5, "NAVL1_PERIOD": 17})  # others ignored
    assert ctl.gains["RLL_RATE_P"] == 0.5 and ctl.gains["PTCH_RATE_P"] == ATTITUDE_DEFAULTS["PTCH_RATE_P"]
    assert ctl.scaler(11.0) == pytest.approx(2.0) and ctl.scaler(44.0) == pytest.approx(0.5)
    assert ctl.scaler(5.0) == 2.0 and ctl.scaler(100.0) == 0.5
    with pytest.raises(InputError):
        AttitudeController({"RLL2SRV_TCONST": 0})
    # the same roll error makes a quarter of the aileron at twice the speed (P ~ (V0/V)^2)
    from mavplan.sim.state import AircraftState

    def aileron(eas):
        c = AttitudeController({"RLL_RATE_I": 0, "RLL_RATE_D": 0, "RLL_RATE_FF": 0})
        st = AircraftState(0, LAT, LON, 500, 22, 0, 0, 0, 0, 0, eas_mps=eas, tas_mps=eas)
        return c.update(AttitudeDemand(math.radians(2), 0, 0.5), st, 0.01).aileron

    assert aileron(44.0) == pytest.approx(aileron(22.0) / 4, rel=1e-6)


def test_integrators_do_not_wind_up():
    from mavplan.sim.state import AircraftState

    ctl = AttitudeController()
    on_ground = AircraftState(0, LAT, LON, 500, 0, 0, 0, 0, 0, 0, eas_mps=2.0, tas_mps=2.0)
    for _ in range(2000):  # 20 s on the ground, demanding a bank it cannot make
        ctl.update(AttitudeDemand(math.radians(40), math.radians(10), 0.0), on_ground, 0.01)
    assert ctl._roll.integrator_deg == 0.0 and ctl._pitch.integrator_deg == 0.0
    flying = AircraftState(0, LAT, LON, 500, 22, 0, 0, 0, 0, 0, eas_mps=22.0, tas_mps=22.0)
    for _ in range(2000):
        c = ctl.update(AttitudeDemand(math.radians(45), 0.0, 0.5), flying, 0.01)
    assert c.aileron == 1.0  # at the stop, where it stays ...
    assert abs(ctl._roll.integrator_deg) < 45.0 * 0.2  # ... without the integrator running on
    held = AttitudeController()
    for _ in range(500):
        held.update(AttitudeDemand(math.radians(45), 0.0, 0.5), flying, 0.01, integrate=False)
    assert held._roll.integrator_deg == 0.0


# -- the airframe wrapper --------------------------------------------------------------------


def test_wind_from_270_drifts_east():
    af = Airframe()
    af.set_wind(10.0, 270.0)
    af.start(LAT, LON, 500.0, 0.0, 22.0, ground_m=0.0)
    assert af.state().eas_mps == pytest.approx(22.0, abs=0.05)  # the airspeed is made good in the wind
    ctl = AttitudeController()
    ctl.reset(af.trimmed.controls)
    log = fly(af, ctl, Hold(af.trimmed, 500.0, 22.0), lambda t: 0.0, 15.0)
    window = [s for s, _, _ in log if s.t_s >= 5.0]
    ve, vn = np.mean([s.ve_mps for s in window]), np.mean([s.vn_mps for s in window])
    heading = np.mean([s.heading_rad for s in window])
    tas = np.mean([s.tas_mps for s in window])
    assert ve - tas * math.sin(heading) == pytest.approx(10.0, abs=0.3)
    assert vn == pytest.approx(tas * math.cos(heading), abs=0.3)


def _turbulent_flight(seed: int, severity: str = "light"):
    af = Airframe()
    af.set_turbulence(severity, seed)
    af.start(LAT, LON, 300.0, 0.0, 22.0, ground_m=0.0)
    ctl = AttitudeController()
    ctl.reset(af.trimmed.controls)
    log = fly(af, ctl, Hold(af.trimmed, 300.0, 22.0), lambda t: 0.0, 15.0)
    return af, [s for s, _, _ in log]


def test_turbulence_reproducible_from_the_seed():
    a1, t1 = _turbulent_flight(7)
    _, t2 = _turbulent_flight(7)
    _, t3 = _turbulent_flight(8)
    assert t1 == t2  # the same seed: the same flight, to the bit
    drift = max(abs(p.alt_m - q.alt_m) + abs(p.roll_rad - q.roll_rad) for p, q in zip(t1, t3))
    assert drift > 0.1  # another seed: another flight
    calm = _turbulent_flight(7, "light")[1]
    assert max(abs(s.roll_rad) for s in calm) > math.radians(0.5)  # it is turbulent
    with pytest.raises(InputError):
        Airframe().set_turbulence("extreme", 1)


def test_the_turbulence_is_the_specs_at_the_height_above_the_ground():
    """MIL-F-8785C by hand. Light, 100 m (328.1 ft) up: L_w = h = 100 m, sigma_w = 0.1 x 15 kt = 0.772 m/s,
    L_u = 328.1 / (0.177 + 0.000823 x 328.1)^1.2 ft, sigma_u = sigma_w / (...)^0.4; 3,000 ft up: L = 1,750 ft
    and sigma from Figure 7's 10^-2 curve, 6.9 ft/s at 1,750 ft and 7.4 at 3,750 (7.21 ft/s = 2.198 m/s).
    A long run of the gusts has those sigmas; the same seed at the same height above the ground gives the
    same air over a plateau 1,400 m up as over the sea (JSBSim's own model took it from sea level)."""
    from mavplan.sim.turbulence import Dryden, scales

    k = 0.177 + 0.000823 * (100.0 / 0.3048)
    l_u, l_w, s_u, s_w = scales("light", 100.0)
    assert l_w == pytest.approx(100.0, rel=1e-9) and s_w == pytest.approx(0.1 * 15 * 1852 / 3600, rel=1e-9)
    assert l_u == pytest.approx(100.0 / k**1.2, rel=1e-9) and s_u == pytest.approx(s_w / k**0.4, rel=1e-9)
    l_u, l_w, s_u, s_w = scales("light", 3000 * 0.3048)
    assert l_u == l_w == pytest.approx(1750 * 0.3048) and s_u == s_w == pytest.approx(2.198, rel=1e-3)
    # four seeds of 1,000 s at 100 m and 22 m/s: about 1,800 of w's time constants (2.3 s) and 400 of u's (10 s)
    w = np.vstack([[d.step(100.0, 22.0) for _ in range(100_000)] for d in (Dryden("light", n, 0.01) for n in range(4))])
    l_u, l_w, s_u, s_w = scales("light", 100.0)
    assert w[:, 2].std() == pytest.approx(s_w, rel=0.05)
    assert w[:, 0].std() == pytest.approx(s_u, rel=0.08) and w[:, 1].std() == pytest.approx(s_u, rel=0.08)

    def gusts(alt_m: float, ground_m: float) -> list[float]:
        af = Airframe()
        af.set_turbulence("light", 11)
        af.start(LAT, LON, alt_m, 0.0, 22.0, ground_m=ground_m)
        af.set_ground_m(ground_m)
        out = []
        for _ in range(300):
            af.step(af.trimmed.controls)
            out.append(af.property("atmosphere/gust-down-fps"))
        return out

    high, low = np.array(gusts(1500.0, 1400.0)), np.array(gusts(100.0, 0.0))  # 100 m up both: the same draws
    assert np.abs(high).max() > 0.3 and np.abs(high - low).max() < 0.1 * np.abs(low).max()  # (TAS differs a little)


def test_ground_contact_at_the_terrain_height():
    ground = 1200.0
    af = Airframe()
    af.start(LAT, LON, ground + 15.0, 0.0, 16.0, ground_m=ground)
    ctl = AttitudeController()
    ctl.reset(af.trimmed.controls)
    touched, lowest = None, math.inf
    for _ in range(3000):
        st = af.step(ctl.update(AttitudeDemand(0.0, math.radians(3.0), 0.0), af.state(), af.dt_s))
        lowest = min(lowest, st.alt_m)
        if touched is None and af.on_ground:
            touched = st
    assert touched is not None
    assert ground - 0.05 < touched.alt_m < ground + 0.5  # the skids touch the given terrain
    assert lowest > ground - 0.1
    assert st.ground_speed_mps < 1.0  # and it slides to a stop


def test_step_cost():
    af, ctl = launch(alt_m=500.0)
    c = af.trimmed.controls
    n = 3000
    t = time.perf_counter()
    for _ in range(n):
        af.step(c)
    step_us = (time.perf_counter() - t) / n * 1e6
    st, d = af.state(), AttitudeDemand(0.0, 0.02, 0.3)
    t = time.perf_counter()
    for _ in range(n):
        ctl.update(d, st, af.dt_s)
    ctl_us = (time.perf_counter() - t) / n * 1e6
    print(f"Airframe.step {step_us:.1f} us, AttitudeController.update {ctl_us:.1f} us")
    # the simulator flies 100 steps a second of flight: at >= 100x real time they have 100 us
    assert step_us + ctl_us < 100.0


def test_user_aircraft_and_refusals(tmp_path, capfd):
    c172 = Path(jsbsim.get_default_root_dir()) / "aircraft" / "c172p" / "c172p.xml"
    af = Airframe(c172)
    st = af.start(LAT, LON, 1000.0, 90.0, 50.0, ground_m=0.0)
    assert af.trimmed.converged  # the trim works for a piston aircraft too
    assert st.eas_mps == pytest.approx(50.0, rel=0.02)
    st = af.step(Controls(0.0, 0.0, 0.0, 0.7))
    assert st.alt_m > 900.0
    Airframe()
    out = capfd.readouterr()
    assert out.out == ""  # JSBSim says nothing on stdout (the CLI's JSON goes there)
    junk = tmp_path / "junk" / "junk.xml"
    junk.parent.mkdir()
    junk.write_text("<foo/>")
    ball = Path(jsbsim.get_default_root_dir()) / "aircraft" / "ball" / "ball.xml"
    for bad, why in ((tmp_path / "none.xml", "not a JSBSim aircraft file"), (tmp_path, "not a JSBSim"),
                     (junk, "cannot load"), (ball, "no engine")):  # fmt: skip
        with pytest.raises(InputError, match=why) as e:
            Airframe(bad)
        assert "\n" not in str(e.value)
