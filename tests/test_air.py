"""The air (:mod:`mavplan.air`, :class:`~mavplan.vehicle.VehicleLimits`) against textbook values.

References: the ICAO standard atmosphere table (Doc 7488: density 1.2250, 1.1117, 1.0066,
0.90925, 0.81935 kg/m^3 at 0, 1000, 2000, 3000, 4000 m; pressure 89 874.6 Pa at 1000 m), the ideal gas law
``rho = p / (R T)`` with R = 287.05287 J/(kg K), a coordinated turn's radius ``v^2 / (g tan(bank))``
and a climb's gradient over the ground, rate over horizontal speed.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from mavplan import air
from mavplan.errors import InputError
from mavplan.vehicle import VehicleLimits

G = 9.80665
RHO0 = 1.2250
#: ICAO standard atmosphere: altitude (m) -> density (kg/m^3)
ICAO_RHO = {0.0: 1.2250, 1000.0: 1.1117, 2000.0: 1.0066, 3000.0: 0.90925, 4000.0: 0.81935}


def sigma_of(lim: VehicleLimits, h_m: float) -> float:
    """The density ratio the limits fly at ``h_m``, from their true airspeed: ``(EAS / TAS)^2``."""
    return (lim.airspeed_mps / lim.tas_at(h_m)) ** 2


@pytest.mark.parametrize(("h", "sigma", "tas"), [(0.0, 1.0, 22.0), (2000.0, 0.8217, 24.27), (4000.0, 0.6689, 26.90)])
def test_isa_density_ratio_and_true_airspeed_match_the_icao_table(h, sigma, tas):
    assert ICAO_RHO[h] / RHO0 == pytest.approx(sigma, rel=1e-3)  # the table's own ratio
    assert air.density_ratio(h, 0.0) == pytest.approx(sigma, rel=5e-3)
    lim = VehicleLimits()
    assert lim.tas_at(h) == pytest.approx(tas, rel=5e-3)
    assert sigma_of(lim, h) == pytest.approx(sigma, rel=5e-3)


def test_at_4200_m_the_turn_is_75_m_and_a_5_mps_climb_18_7_percent():
    """22 m/s EAS is about 27.2 m/s TAS at 4200 m: at 45 degrees of bank a 75 m radius (49 m at sea
    level), and 5 m/s of climb (no margin, no lapse) about 18.7 %, against 23.3 % at sea level."""
    lim = VehicleLimits()
    assert lim.turn_radius_at(4200.0) == pytest.approx(75.0, abs=1.0)
    assert lim.turn_radius_at(0.0) == pytest.approx(22.0**2 / G, rel=1e-6)
    full = VehicleLimits(climb_margin=1.0, climb_lapse=0.0)
    assert full.climb_rate_at(4200.0) == pytest.approx(5.0)
    assert full.climb_gradient_at(4200.0) == pytest.approx(0.187, rel=5e-3)
    assert full.climb_gradient_at(0.0) == pytest.approx(5.0 / math.sqrt(22.0**2 - 5.0**2), rel=1e-9)
    # the default design climb: 80 % of 5 m/s, lapsed with density (ICAO sigma 0.6689 at 4000 m)
    vz = 0.8 * 5.0 * 0.6689
    assert VehicleLimits().climb_rate_at(4000.0) == pytest.approx(vz, rel=5e-3)
    assert VehicleLimits().climb_gradient_at(4000.0) == pytest.approx(vz / math.sqrt(26.90**2 - vz**2), rel=5e-3)


def test_a_temperature_at_home_gives_the_ideal_gas_density():
    """ISA+20 at 1000 m: 301.65 K at the ISA pressure there (89 874.6 Pa): rho = p / (R T)."""
    rho = 89_874.6 / (287.05287 * 301.65)
    expected = rho / RHO0
    assert expected == pytest.approx(0.8473, abs=1e-4)
    warm = VehicleLimits(temperature_c=301.65 - 273.15)
    with pytest.raises(ValueError):  # the air waits for home's altitude
        warm.tas_at(1000.0)
    home = warm.at_home(1000.0)
    assert home.isa_dev_k == pytest.approx(20.0, abs=1e-9)
    assert sigma_of(home, 1000.0) == pytest.approx(expected, rel=5e-3)
    assert sigma_of(VehicleLimits(isa_dev_k=20.0), 1000.0) == pytest.approx(expected, rel=5e-3)
    # ISA's own temperature at home is ISA: 1.1117 kg/m^3 at 1000 m (ICAO)
    isa = VehicleLimits(temperature_c=8.5).at_home(1000.0)
    assert sigma_of(isa, 1000.0) == pytest.approx(ICAO_RHO[1000.0] / RHO0, rel=5e-3)
    # colder air is denser: the aircraft flies slower and climbs steeper
    cold = VehicleLimits(temperature_c=-11.5).at_home(1000.0)
    assert cold.tas_at(1000.0) < VehicleLimits().tas_at(1000.0) < home.tas_at(1000.0)
    assert cold.climb_gradient_at(1000.0) > VehicleLimits().climb_gradient_at(1000.0) > home.climb_gradient_at(1000.0)


@pytest.mark.parametrize(("home_m", "da_m"), [(0.0, 1000.0), (1000.0, 2000.0), (2000.0, 3000.0), (2000.0, 1000.0)])
def test_a_density_altitude_makes_the_air_at_home_as_dense_as_isa_there(home_m, da_m):
    """A density altitude: the air at home as dense as ISA's there (the ICAO table)."""
    lim = VehicleLimits(density_altitude_m=da_m).at_home(home_m)
    assert sigma_of(lim, home_m) == pytest.approx(ICAO_RHO[da_m] / RHO0, rel=5e-3)
    assert lim.tas_at(home_m) == pytest.approx(22.0 / math.sqrt(ICAO_RHO[da_m] / RHO0), rel=5e-3)
    assert (lim.isa_dev_k > 0) == (da_m > home_m)  # a density altitude above home: warmer than ISA
    # a density altitude of home's own altitude is ISA
    assert VehicleLimits(density_altitude_m=home_m).at_home(home_m).isa_dev_k == pytest.approx(0.0, abs=0.05)


EAST, WEST, NORTH, SOUTH = (1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)


def test_a_west_wind_flattens_the_climb_east_and_is_not_credited_west():
    """``--wind 10@270`` blows from the west: flying east it is a 10 m/s tailwind, west a headwind,
    north and south a crosswind. At 2000 m (ICAO sigma 0.8217, TAS 24.27 m/s) the design climb
    is 0.8 * 5 * 0.8217 m/s over the ground speed: east the tailwind's; west and across the
    still-air one (a headwind or crosswind would steepen it; a wind that drops leaves that)."""
    speed, from_deg = air.parse_wind("10@270")
    assert (speed, from_deg) == (10.0, 270.0)
    lim = VehicleLimits(wind_mps=speed, wind_from_deg=from_deg)
    h, s, v = 2000.0, 0.8217, 24.27
    vz = 0.8 * 5.0 * s
    flat = math.sqrt(v * v - vz * vz)
    east, west = lim.climb_gradient_at(h, EAST), lim.climb_gradient_at(h, WEST)
    assert east < VehicleLimits().climb_gradient_at(h) == west
    assert east == pytest.approx(vz / (flat + 10.0), rel=5e-3)
    assert west == pytest.approx(vz / flat, rel=5e-3)
    for across in (NORTH, SOUTH):
        assert lim.climb_gradient_at(h, across) == pytest.approx(vz / flat, rel=5e-3)
    # a wind from the north, likewise turned
    north = VehicleLimits(wind_mps=10.0, wind_from_deg=0.0)
    assert north.climb_gradient_at(h, SOUTH) == pytest.approx(east, rel=1e-9)
    assert north.climb_gradient_at(h, NORTH) == pytest.approx(west, rel=1e-9)
    # sinks: 5 m/s over the same ground speeds (no margin)
    sink_flat = math.sqrt(v * v - 25.0)
    assert lim.sink_gradient_at(h, EAST) == pytest.approx(5.0 / (sink_flat + 10.0), rel=5e-3)
    assert lim.sink_gradient_at(h, WEST) == pytest.approx(5.0 / sink_flat, rel=5e-3)
    # a turn faces every way: its tightest radius over the ground is downwind's
    assert lim.turn_radius_at(h) == pytest.approx((v + 10.0) ** 2 / G, rel=5e-3)


def test_a_wind_from_any_direction_is_a_tailwind_on_every_course():
    speed, from_deg = air.parse_wind("10")
    assert speed == 10.0 and math.isnan(from_deg)
    lim = VehicleLimits(wind_mps=speed, wind_from_deg=from_deg)
    h, v = 2000.0, 24.27
    vz = 0.8 * 5.0 * 0.8217
    tail = vz / (math.sqrt(v * v - vz * vz) + 10.0)
    courses = [EAST, WEST, NORTH, SOUTH, (0.6, 0.8), (0.0, 0.0)]
    for course in courses:
        assert lim.climb_gradient_at(h, course) == pytest.approx(tail, rel=5e-3)
    assert lim.turn_radius_at(h) == pytest.approx((v + 10.0) ** 2 / G, rel=5e-3)
    # and no course of a known wind is flatter than that
    known = VehicleLimits(wind_mps=10.0, wind_from_deg=123.0)
    for k in range(72):
        a = math.radians(5 * k)
        assert known.climb_gradient_at(h, (math.sin(a), math.cos(a))) >= lim.climb_gradient_at(h) * (1 - 1e-9)


WIND_TEXT = st.one_of(
    st.text(max_size=30),
    st.text(alphabet="0123456789.-+eE@ nainf", max_size=20),
    st.builds(lambda v, d: f"{v}@{d}", st.floats(allow_nan=True), st.floats(allow_nan=True)),
    st.builds(lambda v, d: f"{v}@{d}", st.floats(-1.0, 200.0), st.floats(-1e-12, 1e-12)),
)


@settings(max_examples=500, deadline=None)
@given(WIND_TEXT)
@example("10@-1e-20")  # a direction a hair west of north is 360.0 after ``% 360``
@example("5@")
@example("-0@90")
def test_parse_wind_gives_a_finite_speed_and_a_direction_or_an_input_error(text):
    try:
        speed, from_deg = air.parse_wind(text)
    except InputError as exc:
        assert "--wind" in str(exc)
        return
    assert math.isfinite(speed) and speed >= 0.0, (text, speed)
    assert math.isnan(from_deg) or 0.0 <= from_deg < 360.0, (text, from_deg)


def test_the_limits_refuse_a_wind_the_aircraft_cannot_fly_into():
    VehicleLimits(wind_mps=17.5)  # just under 80 % of 22 m/s
    for wind in (17.6, 22.0, 30.0):
        with pytest.raises(InputError, match=r"wind \(--wind\)"):
            VehicleLimits(wind_mps=wind)
    VehicleLimits(airspeed_mps=30.0, wind_mps=23.9)
    with pytest.raises(InputError, match="--wind"):
        VehicleLimits(airspeed_mps=30.0, wind_mps=24.0)


@pytest.mark.parametrize(
    "air_given",
    [
        dict(temperature_c=30.0, isa_dev_k=5.0),
        dict(temperature_c=30.0, density_altitude_m=2000.0),
        dict(isa_dev_k=5.0, density_altitude_m=2000.0),
        dict(temperature_c=30.0, isa_dev_k=5.0, density_altitude_m=2000.0),
    ],
)
def test_the_limits_refuse_the_air_given_two_ways(air_given):
    with pytest.raises(InputError, match="give the air one way"):
        VehicleLimits(**air_given)
    for name, value in air_given.items():  # each alone is fine
        VehicleLimits(**{name: value})


@pytest.mark.parametrize("margin", [0.0, 0.05, 0.0999, 1.0001, 1.5, -0.8])
def test_the_limits_refuse_a_climb_margin_outside_a_tenth_to_one(margin):
    with pytest.raises(InputError, match=r"climb margin \(--climb-margin"):
        VehicleLimits(climb_margin=margin)


@pytest.mark.parametrize("margin", [0.1, 0.5, 1.0])
def test_a_climb_margin_scales_the_climb_rate(margin):
    assert VehicleLimits(climb_margin=margin).climb_rate_at(0.0) == pytest.approx(5.0 * margin)


@pytest.mark.parametrize(("h", "tas"), [(0.0, 22.0), (2000.0, 24.27)])
def test_the_steepest_line_a_descent_follows_is_sink_max_at_the_speed_it_gathers(h, tas):
    """At THR_MIN the drag takes TECS_SINK_MIN's worth of energy at the cruise airspeed, and as the cube
    of the airspeed faster: a descent at TECS_SINK_MAX 5 m/s with TECS_SINK_MIN 2 gathers
    22 * 2.5^(1/3) = 29.86 m/s, so the steepest line it follows is 5 m/s over that airspeed's horizontal
    part (TAS at h, 5 m/s vertical), shallower than the steepest descent at 22 m/s."""
    lim = VehicleLimits()
    v = tas * 2.5 ** (1.0 / 3.0)
    assert lim.line_sink_gradient_at(h) == pytest.approx(5.0 / math.sqrt(v * v - 25.0), rel=5e-3)
    assert lim.line_sink_gradient_at(h) < 0.78 * lim.sink_gradient_at(h)
    # an aircraft that sinks as fast at THR_MIN at its cruise speed gathers none: the two are one
    draggy = VehicleLimits(sink_min_mps=5.0)
    assert draggy.line_sink_gradient_at(h) == pytest.approx(draggy.sink_gradient_at(h), rel=1e-12)
    # a tailwind over the ground flattens it as it flattens any gradient
    tail = VehicleLimits(wind_mps=10.0)
    assert tail.line_sink_gradient_at(h) == pytest.approx(5.0 / (math.sqrt(v * v - 25.0) + 10.0), rel=5e-3)


def test_tecs_sink_min_is_read_from_a_parameter_file(tmp_path):
    from mavplan.vehicle import limits_from_params, parse_params

    lim = limits_from_params(parse_params("TECS_SINK_MIN 3.3\n", "p.parm"))
    assert lim.sink_min_mps == 3.3 and lim.as_params()["TECS_SINK_MIN"] == 3.3
    with pytest.raises(InputError, match="TECS_SINK_MIN"):
        limits_from_params(parse_params("TECS_SINK_MIN 0\n", "p.parm"))
