"""``--rally auto`` on the shipped scenarios: the failsafe RTL from every point of the route is
safe, by mavplan's word and by an independent test against the raw DEM pixels
(:func:`tests.raw_pixels.raw_failsafe_margins`); and without rally points the Daklak route's RTL
home is not, by both.

The issue's acceptance: "--rally auto on all 3 shipped routes gives rally points from which a
failsafe RTL from every sampled point (every 100 m) is safe. Prove it with the raw-pixel test."
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from mavplan.formats import rally_sidecar, read_rally, read_wpl
from mavplan.scenario import load_scenario
from mavplan.zones import zones_to_geojson

from .conftest import MISSIONS, SCENARIOS, invoke
from .raw_pixels import raw_failsafe_margins

#: the failsafe clearance at the defaults: half the 50 m clearance (mavplan.failsafe.FAILSAFE_SHARE)
FAILSAFE_CLEARANCE_M = 25.0
SAFE = re.compile(r"note: failsafe RTL \(to home or (\d+) rally point\(s\)\) is safe from every point of the route "
                  r"\((\d+) points, every 100 m; lowest (-?\d+) m above the terrain\)")  # fmt: skip


def zones_file(tmp_path, sc):
    path = tmp_path / "zones.geojson"
    path.write_text(json.dumps(zones_to_geojson(sc.zones)))
    return path


@pytest.mark.parametrize("scenario", SCENARIOS, ids=lambda p: p.stem)
def test_rally_auto_makes_the_failsafe_rtl_safe_from_every_point_by_the_raw_pixels(scenario, tmp_path, dems):
    out = tmp_path / "m.waypoints"
    r = invoke("plan", "--scenario", scenario, "--rally", "auto", "--out", out, catch_exceptions=False)
    assert r.exit_code == 0, r.output
    safe = SAFE.search(r.output)
    assert safe, r.output  # the plan says the failsafe is safe from every point
    items = read_wpl(out)
    rally = read_rally(rally_sidecar(out))
    assert len(rally) == int(safe[1]) >= 1
    assert all(it.command == 5100 and it.frame == 3 for it in rally)

    sc = load_scenario(scenario)
    m = raw_failsafe_margins(
        items, rally, sc.dem_paths[0], sc.zones, failsafe_clearance_m=FAILSAFE_CLEARANCE_M, turn="towards"
    )  # ArduPlane's L1 turns towards the destination's side
    # the same points of the route (every 100 m after the climb-out, 8 around each loiter)
    assert abs(len(m.samples) - int(safe[2])) <= 0.01 * int(safe[2]), (len(m.samples), safe[0])
    assert m.off_dem == 0
    assert m.lowest_m >= FAILSAFE_CLEARANCE_M, f"an RTL path passes {m.lowest_m:.1f} m above the raw pixels"
    assert m.zone_margin_m > 0.0, f"an RTL path enters a zone ({-m.zone_margin_m:.0f} m)"
    assert m.unsafe == 0
    print(f"{scenario.stem}: lowest {m.lowest_m:.1f} m, zone margin {m.zone_margin_m:.1f} m, {len(rally)} rally points")

    # mavplan check reads the sidecar beside the mission and finds the same
    checked = invoke("check", out, "--dem", sc.dem_paths[0], "--zones", zones_file(tmp_path, sc),
                     catch_exceptions=False)  # fmt: skip
    assert checked.exit_code == 0, checked.output
    assert f"the failsafe RTL may go to {len(rally)} rally point(s)" in checked.output, checked.output
    assert SAFE.search(checked.output) and "PASS" in checked.output, checked.output


def test_without_rally_points_the_daklak_rtl_home_is_unsafe_and_the_raw_pixels_agree(default_plan, dems):
    """Without --rally the plan warns that RTL home from the Daklak route is unsafe, and the
    reference finds RTL paths under the failsafe clearance or inside a zone."""
    scenario = MISSIONS / "daklak.toml"
    r, out = default_plan(scenario)
    assert r.exit_code == 0, r.output
    warned = re.search(r"warning: a failsafe RTL \(to home\) from (\d+) of (\d+) points of the route", r.output)
    assert warned, r.output
    assert not rally_sidecar(out).exists()
    sc = load_scenario(scenario)
    m = raw_failsafe_margins(
        read_wpl(out), [], sc.dem_paths[0], sc.zones, failsafe_clearance_m=FAILSAFE_CLEARANCE_M, turn="towards"
    )
    assert (m.dest == -1).all()
    assert m.lowest_m < FAILSAFE_CLEARANCE_M or m.zone_margin_m <= 0.0, m[:3]
    assert m.unsafe >= 1
    print(
        f"daklak without rally: {m.unsafe} of {len(m.samples)} unsafe (plan: {warned[1]} of {warned[2]}), "
        f"lowest {m.lowest_m:.1f} m, zone margin {m.zone_margin_m:.1f} m"
    )


def test_rtl_goes_to_the_nearest_rally_point_within_the_limit_as_ap_rally_chooses():
    """ArduPlane's rule (AP_Rally: the nearest rally point; beyond RALLY_LIMIT_KM home; with
    RALLY_INCL_HOME 1 home when it is nearer; Plane's default RALLY_INCL_HOME is 0, so a rally
    point within the limit wins even over a nearer home)."""
    from mavplan.rally import choose_rally

    to_rally = np.array([[6000.0, 3000.0], [100.0, 7000.0], [9000.0, 9000.0], [4999.0, 5001.0]])
    to_home = np.array([50.0, 500.0, 10.0, 6000.0])
    assert choose_rally(to_rally, to_home, 5.0, False).tolist() == [1, 0, -1, 0]
    assert choose_rally(to_rally, to_home, 5.0, True).tolist() == [-1, 0, -1, 0]
    assert choose_rally(to_rally, to_home, 0.0, False).tolist() == [1, 0, 0, 0]  # 0: any distance
    assert choose_rally(np.zeros((4, 0)), to_home, 5.0, False).tolist() == [-1, -1, -1, -1]
