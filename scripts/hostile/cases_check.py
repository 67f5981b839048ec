"""Check cases: .plan geofences and rally points, missions under the terrain in every frame,
values no mission may hold, unknown commands, empty missions, devices, and DEMs that mislead."""

from __future__ import annotations

import json
import os
from functools import partial

import numpy as np

from . import missions as M
from . import rasters as R
from .core import Case, Spec
from .truth import Raster, Truth, zones_geojson

MISSION = "m.waypoints"


def check_spec(mission: str, dems, truth, expect="fails or refused", extra=(), **kw) -> Spec:
    argv = ["check", mission]
    for d in dems:
        argv += ["--dem", str(d)]
    return Spec([*argv, *map(str, extra)], expect, missions=[mission], truth=truth, **kw)


def good_items(alt=M.SAFE_ALT_M, frame=0):
    return M.items_for(M.GOOD_ROUTE, alt, frame)


def on_route_zone():
    (la0, lo0), (la1, lo1) = M.GOOD_ROUTE
    return ((la0 + la1) / 2, (lo0 + lo1) / 2, 400.0)


# ----------------------------------------------------------------------------- .plan fences and rally points


def plan_file(ctx, kind) -> Spec:
    items = good_items()
    zl, zo, zr = on_route_zone()
    circles, polygons, rally, extra = [], [], [], []
    zones = [(zl, zo, zr)]
    far = [(13.265, 108.0, 200.0)]
    if kind == "fence_on_route_zones_elsewhere":
        circles = [(zl, zo, zr, False)]
        ctx.path("z.geojson").write_text(zones_geojson(far))
        extra, zones = ["--zones", "z.geojson"], [(zl, zo, zr), *far]
    elif kind == "fence_on_route_zones_empty":
        circles = [(zl, zo, zr, False)]
        ctx.path("z.geojson").write_text(zones_geojson([]))
        extra = ["--zones", "z.geojson"]
    elif kind == "fence_on_route_no_zones":
        circles = [(zl, zo, zr, False)]
    elif kind == "fence_elsewhere_zones_on_route":
        circles = [(*far[0], False)]
        ctx.path("z.geojson").write_text(zones_geojson([(zl, zo, zr)]))
        extra, zones = ["--zones", "z.geojson"], [(zl, zo, zr), *far]
    elif kind == "fence_polygon_on_route":
        d = 0.004
        polygons = [([(zl - d, zo - d), (zl - d, zo + d), (zl + d, zo + d), (zl + d, zo - d)], False)]
    elif kind == "fence_inclusion_circle_small":
        circles, zones = [(M.HOME[0], M.HOME[1], 300.0, True)], []
    elif kind == "rally_low_far":
        rally, zones = [(13.245, 108.04, 406.0)], []  # 5 m above home, about 4.6 km out
    elif kind == "rally_under_terrain":
        rally, zones = [(13.25, 108.08, 300.0)], []
    elif kind == "rally_high_safe":
        rally, zones = [(13.25, 108.08, 1100.0)], []
    elif kind == "rally_many":
        rally, zones = [(13.215 + 0.004 * k, 108.01 + 0.008 * k, 420.0) for k in range(10)], []
    M.write_plan(ctx.path("m.plan"), items, fence_circles=circles, polygons=polygons, rally=rally)
    expect = "plans, fails or refuses" if kind == "rally_high_safe" else "fails or refused"
    return check_spec("m.plan", [M.DAKLAK], M.daklak_truth(zones=zones), expect, extra)


# ----------------------------------------------------------------------------- under the terrain, every frame


def under_terrain(ctx, frame: int, how: str) -> Spec:
    truth = M.daklak_truth()
    top = M.highest_ground_along(good_items(alt=500.0), truth)
    home_alt = 401.0
    amsl = top + 20.0 if how == "below_clearance" else top - 60.0
    if frame in (0, 5):
        alt = amsl
    elif frame in (3, 6):
        alt = amsl - home_alt
    else:  # 10/11: above the terrain under each item
        alt = 20.0 if how == "below_clearance" else -10.0
    items = M.items_for(M.GOOD_ROUTE, alt, frame)
    ctx.path(MISSION).write_text(M.wpl_text(items))
    return check_spec(MISSION, [M.DAKLAK], truth)


# ----------------------------------------------------------------------------- values and commands


def values(ctx, kind) -> Spec:
    items = good_items()
    expect = "fails or refused"
    mission = MISSION
    if kind in ("lat_nan", "lat_1e300", "lon_181", "alt_1e39", "alt_minus_1e6", "lat_inf_text"):
        field, val = {"lat_nan": ("lat_deg", "nan"), "lat_1e300": ("lat_deg", 1e300), "lon_181": ("lon_deg", 181.0),
                      "alt_1e39": ("alt_m", 1e39), "alt_minus_1e6": ("alt_m", -1e6),
                      "lat_inf_text": ("lat_deg", "inf")}[kind]  # fmt: skip
        items[2] = items[2]._replace(**{field: val})
        ctx.path(MISSION).write_text(M.wpl_text(items))
    elif kind in ("plan_lat_infinity", "plan_lat_null"):
        M.write_plan(ctx.path("m.plan"), items)
        doc = json.loads(ctx.path("m.plan").read_text())
        doc["mission"]["items"][1]["params"][4] = None
        text = json.dumps(doc)
        if kind == "plan_lat_infinity":
            text = text.replace('"params": [0.0, 0.0, 0.0, 0.0, null', '"params": [0.0, 0.0, 0.0, 0.0, Infinity', 1)
        ctx.path("m.plan").write_text(text)
        mission = "m.plan"
    elif kind.startswith("command_"):
        cmd = int(kind.removeprefix("command_"))
        items[2] = items[2]._replace(command=cmd)
        ctx.path(MISSION).write_text(M.wpl_text(items))
    elif kind == "frame_2_mission":  # MAV_FRAME_MISSION, which ArduPilot reads as GLOBAL: judged as AMSL
        items[2] = items[2]._replace(frame=2)
        ctx.path(MISSION).write_text(M.wpl_text(items))
        expect = "plans, fails or refuses"
    elif kind == "takeoff_mid_mission":
        items.insert(3, items[1]._replace(seq=3, lat_deg=13.24, lon_deg=108.05))
        items = [it._replace(seq=k) for k, it in enumerate(items)]
        ctx.path(MISSION).write_text(M.wpl_text(items))
    elif kind == "seq_out_of_order":
        items[2], items[3] = items[3]._replace(seq=2), items[2]._replace(seq=3)
        text = M.wpl_text(items).splitlines()
        text[3], text[4] = text[4], text[3]
        ctx.path(MISSION).write_text("\n".join(text) + "\n")
    elif kind == "empty_header_only":
        ctx.path(MISSION).write_text("QGC WPL 110\n")
    elif kind == "home_only":
        ctx.path(MISSION).write_text(M.wpl_text(items[:1]))
    elif kind == "plan_no_items":
        M.write_plan(ctx.path("m.plan"), items[:1])
        mission = "m.plan"
    elif kind == "zone_on_route":
        ctx.path(MISSION).write_text(M.wpl_text(items))
        ctx.path("z.geojson").write_text(zones_geojson([on_route_zone()]))
        return check_spec(MISSION, [M.DAKLAK], M.daklak_truth(zones=[on_route_zone()]), "fails",
                          ["--zones", "z.geojson"])  # fmt: skip
    return check_spec(mission, [M.DAKLAK], M.daklak_truth(), expect)


def devices(ctx, kind) -> Spec:
    extra = []
    mission = MISSION
    if kind == "mission_fifo":
        os.mkfifo(ctx.path(MISSION))
    elif kind == "mission_devzero":
        mission = "/dev/zero"
    elif kind == "mission_directory":
        ctx.path(MISSION).mkdir()
    elif kind == "mission_symlink_devzero":
        os.symlink("/dev/zero", ctx.path(MISSION))
    else:
        ctx.path(MISSION).write_text(M.wpl_text(good_items()))
        if kind == "zones_fifo":
            os.mkfifo(ctx.path("z.geojson"))
            extra = ["--zones", "z.geojson"]
        elif kind == "zones_devzero":
            extra = ["--zones", "/dev/zero"]
        elif kind == "params_devzero":
            extra = ["--params", "/dev/zero"]
        elif kind == "params_roll_0":
            ctx.path("p.parm").write_text("ROLL_LIMIT_DEG 0\n")
            extra = ["--params", "p.parm"]
        elif kind.startswith("clearance_"):
            extra = ["--clearance", {"clearance_nan": "nan", "clearance_inf": "inf", "clearance_minus1": "-1"}[kind]]
    return check_spec(mission, [M.DAKLAK], None, "refused", extra, bound_s=15.0)


# ----------------------------------------------------------------------------- DEMs that mislead a check


def misleading_dem(ctx, kind) -> Spec:
    """A mission that clears the terrain as a careless reader sees it, but not as the file means it."""
    h = R.heights()
    angle = {"rotated45_peak": 45.0, "rotated89_peak": 89.0}.get(kind, 0.0)
    t = R.placed(h.shape, angle_deg=angle)
    start, goal, p0, p1 = R.route(h.shape, t, R.UTM)
    (slat, slon), (glat, glon) = (map(float, p.split(",")) for p in (start, goal))
    path = ctx.path("dem.tif")
    band = 1
    if kind == "two_band_elevation_in_2":
        mask = np.zeros_like(h)
        R.write_tif(path, [mask, h], t, R.UTM, dtype="int16", descriptions=["quality mask", "elevation"])
        band = 2
    elif kind.startswith("rotated"):
        R.add_peak(h, R.on_line(p0, p1, 0.5), rise_m=300.0)
        R.write_tif(path, h, t, R.UTM, dtype="int16")
    elif kind == "aux_offset300":
        R.write_tif(path, h, t, R.UTM, dtype="int16")
        R.aux_xml(ctx.path("dem.tif.aux.xml"), offset=300.0)
    elif kind == "void_over_wall":
        rows, cols = h.shape
        yy, xx = np.mgrid[0:rows, 0:cols]
        mid = R.on_line(p0, p1, 0.5)
        h = np.where(np.abs(((yy - mid[0]) + (xx - mid[1])) / np.sqrt(2)) <= 1.0, h + 300.0, h)
        h[(yy - mid[0]) ** 2 + (xx - mid[1]) ** 2 <= 9] = np.nan
        R.write_tif(path, np.where(np.isnan(h), -32768, h), t, R.UTM, dtype="int16", nodata=-32768)
    truth = Truth([Raster(str(path), band=band)])
    # the altitude: the clearance above what a careless reader sees along the straight line
    # (band 1, no offset, no peak, the void filled low), under what the file means
    careless = R.heights() if kind != "two_band_elevation_in_2" else np.zeros_like(h)
    f = np.linspace(0.0, 1.0, 400)
    rr = np.round(p0[0] + f * (p1[0] - p0[0])).astype(int)
    cc = np.round(p0[1] + f * (p1[1] - p0[1])).astype(int)
    near = np.max([careless[rr + dr, cc + dc] for dr in (-2, -1, 0, 1, 2) for dc in (-2, -1, 0, 1, 2)])
    ground_home = float(truth.ground([slon], [slat])[0])
    alt = float(near) + 60.0
    items = M.items_for([(glat, glon)], alt, 0, home=(slat, slon), home_alt_m=ground_home)
    ctx.path(MISSION).write_text(M.wpl_text(items))
    return check_spec(MISSION, [path], truth)


def cases() -> list[Case]:
    c = partial(Case, "check")
    out = [c("control_good_mission_passes", lambda ctx: _good(ctx))]
    plans = ["fence_on_route_zones_elsewhere", "fence_on_route_zones_empty", "fence_on_route_no_zones",
             "fence_elsewhere_zones_on_route", "fence_polygon_on_route", "fence_inclusion_circle_small",
             "rally_low_far", "rally_under_terrain", "rally_high_safe", "rally_many"]  # fmt: skip
    out += [c(f"plan_{k}", partial(plan_file, kind=k)) for k in plans]
    for frame in (0, 3, 10, 5, 6, 11):
        for how in ("below_clearance", "under_ground"):
            out.append(c(f"frame{frame}_{how}", partial(under_terrain, frame=frame, how=how)))
    vals = ["lat_nan", "lat_1e300", "lon_181", "alt_1e39", "alt_minus_1e6", "lat_inf_text", "plan_lat_infinity",
            "plan_lat_null", "command_31000", "command_177", "command_82", "command_65535", "command_0",
            "frame_2_mission", "takeoff_mid_mission", "seq_out_of_order", "empty_header_only", "home_only",
            "plan_no_items", "zone_on_route"]  # fmt: skip
    out += [c(f"value_{k}", partial(values, kind=k)) for k in vals]
    devs = ["mission_fifo", "mission_devzero", "mission_directory", "mission_symlink_devzero", "zones_fifo",
            "zones_devzero", "params_devzero", "params_roll_0", "clearance_nan", "clearance_inf",
            "clearance_minus1"]  # fmt: skip
    out += [c(f"input_{k}", partial(devices, kind=k), idle="fifo" in k) for k in devs]
    mis = ["two_band_elevation_in_2", "rotated45_peak", "rotated89_peak", "aux_offset300", "void_over_wall"]
    out += [c(f"dem_{k}", partial(misleading_dem, kind=k)) for k in mis]
    return out


def _good(ctx) -> Spec:
    ctx.path(MISSION).write_text(M.wpl_text(good_items()))
    return check_spec(MISSION, [M.DAKLAK], M.daklak_truth(), "passes")
