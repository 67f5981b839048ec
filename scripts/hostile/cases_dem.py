"""DEM cases: bands, dtypes, VRT sources, devices, rotations and shears, poles, voids, sidecars,
world files, broken files, wild geotransforms, mixed resolutions, archives and remote files."""

from __future__ import annotations

import os
import zipfile
from functools import partial

import numpy as np
from affine import Affine

from . import rasters as R
from .core import Case, Finding, Spec, contact_bound
from .truth import Raster, Truth

OUT = "m.waypoints"


def plan_argv(dems, start, goal, *extra) -> list[str]:
    argv = ["plan"]
    for d in dems:
        argv += ["--dem", str(d)]
    return [*argv, "--start", start, "--goal", goal, *map(str, extra), *R.QUICK, "--out", OUT]


def plan_spec(dems, start, goal, truth, expect="plans safely", extra=(), **kw) -> Spec:
    return Spec(plan_argv(dems, start, goal, *extra), expect, missions=[OUT], truth=truth, may_write=[OUT], **kw)


def synth(ctx, name="dem.tif", *, h=None, shape=(160, 160), angle=0.0, shear=(0.0, 0.0), pixel=(30.0, 30.0),
          crs=R.UTM, peaks=(), centre=None, dtype="int16", nodata=None, **write):  # fmt: skip
    """A real crop placed anew (rotated, sheared, ...), with single-pixel peaks on the straight
    route at fractions ``peaks``. Returns (path, start, goal, heights, transform, (p0, p1))."""
    h = R.heights(*shape) if h is None else h
    t = R.placed(h.shape, pixel, angle, shear, crs, centre)
    start, goal, p0, p1 = R.route(h.shape, t, crs)
    for f in peaks:
        R.add_peak(h, R.on_line(p0, p1, f))
    path = R.write_tif(ctx.path(name), h, t, crs, dtype=dtype, nodata=nodata, **write)
    return path, start, goal, h, t, (p0, p1)


# ----------------------------------------------------------------------------- rotations and shears


def rotated(ctx, angle, peaks=(), shear=(0.0, 0.0), pixel=(30.0, 30.0), crs=R.UTM) -> Spec:
    if crs == "EPSG:4326":
        pixel = (1 / 3600, 1 / 3600)
        centre = R.CENTRE_LONLAT
    else:
        centre = None
    path, start, goal, *_ = synth(ctx, angle=angle, shear=shear, pixel=pixel, crs=crs, peaks=peaks, centre=centre)
    # a 3.4 km route on a 4.8 km raster plans in 2-9 s here, two at a time: 25 s is a grid that exploded
    return plan_spec([path], start, goal, Truth([Raster(str(path))]), bound_s=25.0)


def rotation_cases():
    out = []
    placements = (0.3, 0.5, 0.7)
    for i, angle in enumerate(range(0, 181, 10)):
        out.append(Case("dem", f"rot{angle:03d}", partial(rotated, angle=angle)))
        peaks = (placements[i % 3],) if i % 4 else (0.35, 0.65)
        out.append(Case("dem", f"rot{angle:03d}_peak", partial(rotated, angle=angle, peaks=peaks)))
    for angle in (88.0, 89.0, 89.9):
        out.append(Case("dem", f"rot{angle:g}_peak", partial(rotated, angle=angle, peaks=(0.5,))))
    shears = [((10.0, 0.0), 0.0), ((30.0, 0.0), 0.0), ((0.0, 20.0), 0.0), ((-25.0, 0.0), 0.0), ((20.0, 0.0), 30.0),
              ((0.0, 15.0), 100.0), ((45.0, 0.0), 0.0)]  # fmt: skip
    for (sx, sy), angle in shears:
        tag = f"shear_x{sx:g}_y{sy:g}_rot{angle:g}"
        out.append(Case("dem", tag, partial(rotated, angle=angle, shear=(sx, sy))))
        out.append(Case("dem", tag + "_peak", partial(rotated, angle=angle, shear=(sx, sy), peaks=(0.45,))))
    for angle in (0.0, 45.0, 88.0):
        out.append(Case("dem", f"pixel30x90_rot{angle:g}_peak", partial(rotated, angle=angle, pixel=(30.0, 90.0),
                                                                        peaks=(0.5,))))  # fmt: skip
    for angle in (30.0, 90.0, 150.0):
        out.append(Case("dem", f"geographic_rot{angle:g}_peak", partial(rotated, angle=angle, crs="EPSG:4326",
                                                                        peaks=(0.6,))))  # fmt: skip
    return out


# ----------------------------------------------------------------------------- bands and dtypes


def multiband(ctx, n_bands=2, elev_band=2, descriptions=(None, "elevation"), option=None, expect="plans safely",
              judge_band=None, tags=None, mention=None) -> Spec:  # fmt: skip
    h = R.heights()
    t = R.placed(h.shape)
    start, goal, *_ = R.route(h.shape, t, R.UTM)
    rng = ctx.rng
    bands = []
    for b in range(1, n_bands + 1):
        if b == elev_band:
            bands.append(h)
        else:  # a quality mask: small integers, far below the terrain
            bands.append(rng.integers(0, 2, h.shape).astype(float) * (1 if b % 2 else 100))
    path = R.write_tif(ctx.path("dem.tif"), bands, t, R.UTM, dtype="int16", descriptions=list(descriptions),
                       tags=tags)  # fmt: skip
    extra = ["--dem-band", option] if option is not None else []
    truth = Truth([Raster(str(path), band=judge_band or elev_band)])
    return plan_spec(
        [path], start, goal, truth, expect, extra, mention=mention, not_mention="no such option" if option else None
    )


def multiband_cases():
    m = partial(Case, "dem")
    return [
        m("band2_elevation_band1_undescribed", partial(multiband)),
        m("band2_elevation_band1_quality_mask", partial(multiband, descriptions=("quality mask", "elevation"))),
        m("band1_elevation_band2_mask", partial(multiband, elev_band=1, descriptions=("Elevation", "mask"))),
        m("band2_height_uppercase", partial(multiband, descriptions=("QUALITY", "HEIGHT ABOVE SEA LEVEL"))),
        m("band3_of_3_dem_height", partial(multiband, n_bands=3, elev_band=3, descriptions=("r", "g", "DEM height"))),
        m("one_band_undescribed", partial(multiband, n_bands=1, elev_band=1, descriptions=(None,))),
        m(
            "two_bands_undescribed",
            partial(multiband, descriptions=(None, None), expect="refused", mention="--dem-band"),
        ),  # fmt: skip
        m("two_bands_undescribed_dem_band_2", partial(multiband, descriptions=(None, None), option="2")),
        m(
            "two_bands_undescribed_dem_band_1_mask_is_1",
            partial(multiband, elev_band=1, descriptions=(None, None), option="1"),
        ),  # fmt: skip
        m("dem_band_3_of_2", partial(multiband, descriptions=(None, None), option="3", expect="refused")),
        m("dem_band_0", partial(multiband, descriptions=(None, None), option="0", expect="refused")),
        m("dem_band_minus1", partial(multiband, descriptions=(None, None), option="-1", expect="refused")),
        m("dem_band_text", partial(multiband, descriptions=(None, None), option="two", expect="refused")),
        m(
            "two_bands_elevation_metadata_tag",
            partial(
                multiband, descriptions=(None, None), expect="plan or refuse", tags=[{}, {"long_name": "elevation"}]
            ),
        ),  # fmt: skip
        m(
            "two_bands_both_elevation",
            partial(multiband, descriptions=("elevation", "elevation"), expect="plan or refuse"),
        ),  # fmt: skip
    ]


def complex_dtype(ctx, dtype) -> Spec:
    h = R.heights()
    t = R.placed(h.shape)
    start, goal, *_ = R.route(h.shape, t, R.UTM)
    path = R.write_tif(ctx.path("dem.tif"), [h.astype(dtype)], t, R.UTM, dtype=dtype)
    return plan_spec([path], start, goal, None, "refused", bound_s=30.0)


# ----------------------------------------------------------------------------- VRTs, devices, FIFOs


def _base_tif(ctx, name="src.tif", h=None):
    h = R.heights() if h is None else h
    t = R.placed(h.shape)
    start, goal, *_ = R.route(h.shape, t, R.UTM)
    path = R.write_tif(ctx.path(name), h, t, R.UTM, dtype="int16")
    return path, start, goal, h, t


def vrt_case(ctx, kind) -> Spec:
    h = R.heights()
    t = R.placed(h.shape)
    start, goal, *_ = R.route(h.shape, t, R.UTM)
    vrt = ctx.path("dem.vrt")
    expect, mention, truth = "refused", None, None
    if kind == "devzero_raw":
        R.vrt_raw(vrt, "/dev/zero", h.shape, t, R.UTM)
    elif kind == "devzero_simple":
        R.vrt_simple(vrt, "/dev/zero", h.shape, t, R.UTM)
    elif kind in ("fifo_simple", "fifo_raw"):
        os.mkfifo(ctx.path("src.tif"))
        (R.vrt_simple if kind == "fifo_simple" else R.vrt_raw)(vrt, str(ctx.path("src.tif")), h.shape, t, R.UTM)
    elif kind == "missing_source":
        R.vrt_simple(vrt, "tile_gone_7f3a.tif", h.shape, t, R.UTM, relative=True)
        mention = "tile_gone_7f3a.tif"
    elif kind == "loop_self":
        R.vrt_simple(vrt, "dem.vrt", h.shape, t, R.UTM, relative=True)
    elif kind == "loop_pair":
        R.vrt_simple(vrt, "b.vrt", h.shape, t, R.UTM, relative=True)
        R.vrt_simple(ctx.path("b.vrt"), "dem.vrt", h.shape, t, R.UTM, relative=True)
    elif kind == "source_dir":
        ctx.path("srcdir.tif").mkdir()
        R.vrt_simple(vrt, "srcdir.tif", h.shape, t, R.UTM, relative=True)
    elif kind == "source_symlink_devzero":
        os.symlink("/dev/zero", ctx.path("src.tif"))
        R.vrt_simple(vrt, "src.tif", h.shape, t, R.UTM, relative=True)
    elif kind in ("cint16", "cfloat32"):
        R.write_tif(ctx.path("src.tif"), h, t, R.UTM, dtype="int16")
        R.vrt_simple(vrt, "src.tif", h.shape, t, R.UTM, dtype=kind.replace("c", "C", 1).replace("int", "Int")
                     .replace("float", "Float"), src_dtype="Int16", relative=True)  # fmt: skip
    elif kind in ("valid", "valid_chain", "offset_in_vrt"):
        R.write_tif(ctx.path("src.tif"), h, t, R.UTM, dtype="int16")
        if kind == "valid_chain":
            R.vrt_simple(ctx.path("mid.vrt"), "src.tif", h.shape, t, R.UTM, relative=True)
            R.vrt_simple(vrt, "mid.vrt", h.shape, t, R.UTM, relative=True)
        else:
            R.vrt_simple(vrt, "src.tif", h.shape, t, R.UTM, relative=True)
        if kind == "offset_in_vrt":  # the VRT's band says: heights are stored 300 m low
            vrt.write_text(vrt.read_text().replace("    <SimpleSource>", "    <Offset>300</Offset><SimpleSource>", 1))
        expect, truth = "plans safely", Truth([Raster(str(vrt))])
    return plan_spec([vrt], start, goal, truth, expect, mention=mention, bound_s=20.0)


def device_case(ctx, kind) -> Spec:
    path, start, goal, h, t = _base_tif(ctx)
    dem, extra = [path], []
    if kind == "dem_devzero":
        dem = ["/dev/zero"]
    elif kind == "dem_devnull":
        dem = ["/dev/null"]
    elif kind == "dem_devurandom":
        dem = ["/dev/urandom"]
    elif kind == "dem_fifo":
        os.mkfifo(ctx.path("fifo.tif"))
        dem = [ctx.path("fifo.tif")]
    elif kind == "dem_symlink_devzero":
        os.symlink("/dev/zero", ctx.path("zero.tif"))
        dem = [ctx.path("zero.tif")]
    elif kind == "dem_dir":
        ctx.path("folder.tif").mkdir()
        dem = [ctx.path("folder.tif")]
    elif kind == "zones_fifo":
        os.mkfifo(ctx.path("zones.geojson"))
        extra = ["--zones", ctx.path("zones.geojson")]
    elif kind == "zones_devzero":
        extra = ["--zones", "/dev/zero"]
    elif kind == "zones_symlink_fifo":
        os.mkfifo(ctx.path("z.fifo"))
        os.symlink("z.fifo", ctx.path("zones.geojson"))
        extra = ["--zones", ctx.path("zones.geojson")]
    elif kind == "params_fifo":
        os.mkfifo(ctx.path("plane.parm"))
        extra = ["--params", ctx.path("plane.parm")]
    elif kind == "scenario_fifo":
        os.mkfifo(ctx.path("s.toml"))
        return Spec(["plan", "--scenario", str(ctx.path("s.toml")), "--out", OUT], "refused", may_write=[OUT],
                    bound_s=15.0)  # fmt: skip
    return plan_spec(dem, start, goal, None, "refused", extra, bound_s=15.0)


# ----------------------------------------------------------------------------- poles


def polar(ctx, kind) -> Spec:
    rng = ctx.rng
    if kind in ("north_1arcsec", "north_1arcsec_short"):
        rows, cols, top, px_lon = 300, 18000, 89.78, 1 / 3600
    elif kind == "north_wide_pixels":
        rows, cols, top, px_lon = 300, 160, 89.78, 0.05
    elif kind == "south_1arcsec":
        rows, cols, top, px_lon = 300, 18000, -89.70, 1 / 3600
    elif kind == "cap_to_90":
        rows, cols, top, px_lon = 360, 720, 90.0, 0.5
    else:  # beyond_pole: a top edge past 90 N
        rows, cols, top, px_lon = 300, 160, 90.5, 0.05
    yy, xx = np.mgrid[0:rows, 0:cols]
    h = 1500 + 300 * np.sin(yy / 23.0) * np.cos(xx * px_lon * 3600 / 2900.0) + rng.normal(0, 5, (rows, cols))
    t = Affine(px_lon, 0.0, 10.0, 0.0, -1 / 3600, top)
    path = R.write_tif(ctx.path("pole.tif"), h, t, "EPSG:4326", dtype="int16", tiled=True, compress="deflate")
    extra = []
    if kind == "cap_to_90":
        start, goal = "89.93,10.0", "89.93,100.0"
    elif kind == "north_1arcsec_short":  # a grid under 40,000 a side, of 0.16 m cells: 70 million of them
        start, goal, *_ = R.route((rows, cols), t, "EPSG:4326", (0.45, 0.4), (0.55, 0.6))
        extra = ["--margin", "300"]
    else:
        f0, f1 = (0.25, 0.2), (0.75, 0.8)
        start, goal, *_ = R.route((rows, cols), t, "EPSG:4326", f0, f1)
    expect = "plans, fails or refuses" if kind in ("cap_to_90", "beyond_pole") else "plan or refuse"
    return plan_spec([path], start, goal, Truth([Raster(str(path))]), expect, extra, bound_s=45.0)


# ----------------------------------------------------------------------------- voids


def check_agrees(ctx, res) -> list[Finding]:
    """After a plan, ``mavplan check`` of its own mission over the same DEM must pass (one void rule)."""
    if res.rc != 0:
        return []
    dem_args = []
    it = iter(res.argv)
    for a in it:
        if a == "--dem":
            dem_args += ["--dem", next(it)]
    r = ctx.mavplan(["check", OUT, *dem_args])
    if r.rc != 0:
        return [Finding("wrong verdict", f"plan wrote it, but check exits {r.rc}: {r.first_err[:100]}")]
    return []


def hole(ctx, fraction, how, where=(0.5,)) -> Spec:
    h = R.heights()
    t = R.placed(h.shape)
    start, goal, p0, p1 = R.route(h.shape, t, R.UTM)
    for f in where:
        R.square_hole(h, R.on_line(p0, p1, f), fraction / len(where))
    if how == "nan":
        path = R.write_tif(ctx.path("dem.tif"), h.astype("float32"), t, R.UTM, dtype="float32", nodata=np.nan)
    elif how == "nan_undeclared":
        path = R.write_tif(ctx.path("dem.tif"), h.astype("float32"), t, R.UTM, dtype="float32")
    else:
        path = R.write_tif(ctx.path("dem.tif"), np.where(np.isnan(h), -32768, h).astype("int16"), t, R.UTM,
                           dtype="int16", nodata=-32768)  # fmt: skip
    return plan_spec([path], start, goal, Truth([Raster(str(path))]), "plan or refuse", after=check_agrees)


def void_wall(ctx, kind) -> Spec:
    """A wall (or a ridge) across the route, with a void over it where the route crosses."""
    h = R.heights()
    t = R.placed(h.shape)
    start, goal, p0, p1 = R.route(h.shape, t, R.UTM)
    rows, cols = h.shape
    yy, xx = np.mgrid[0:rows, 0:cols]
    mid = R.on_line(p0, p1, 0.5)
    # distance (pixels) from the line through mid perpendicular to the route (the route runs along the diagonal)
    d_across = ((yy - mid[0]) + (xx - mid[1])) / np.sqrt(2)
    if kind.startswith("wall"):
        h = np.where(np.abs(d_across) <= 1.0, h + 250.0, h)
        r = 3
    else:  # a broad ridge
        h = h + 280.0 * np.exp(-((d_across / 8.0) ** 2))
        r = 4
    void = (yy - mid[0]) ** 2 + (xx - mid[1]) ** 2 <= r * r
    h[void] = np.nan
    if kind.endswith("nan"):
        path = R.write_tif(ctx.path("dem.tif"), h.astype("float32"), t, R.UTM, dtype="float32", nodata=np.nan)
    else:
        path = R.write_tif(ctx.path("dem.tif"), np.where(np.isnan(h), -32768, h).astype("int16"), t, R.UTM,
                           dtype="int16", nodata=-32768)  # fmt: skip
    return plan_spec([path], start, goal, Truth([Raster(str(path))]), "plan or refuse", after=check_agrees)


# ----------------------------------------------------------------------------- sidecars and world files


def sidecar(ctx, kind) -> Spec:
    h = R.heights()
    t = R.placed(h.shape)
    start, goal, *_ = R.route(h.shape, t, R.UTM)
    path = ctx.path("dem.tif")
    expect = "plans safely"
    if kind == "offset300":
        R.write_tif(path, h, t, R.UTM, dtype="int16")
        R.aux_xml(ctx.path("dem.tif.aux.xml"), offset=300.0)
    elif kind == "offset_minus200":
        R.write_tif(path, h + 200, t, R.UTM, dtype="int16")
        R.aux_xml(ctx.path("dem.tif.aux.xml"), offset=-200.0)
    elif kind == "scale2":
        R.write_tif(path, h / 2, t, R.UTM, dtype="float32")
        R.aux_xml(ctx.path("dem.tif.aux.xml"), scale=2.0)
    elif kind == "scale_decimetres":
        R.write_tif(path, h * 10, t, R.UTM, dtype="int16")
        R.aux_xml(ctx.path("dem.tif.aux.xml"), scale=0.1)
    elif kind == "unit_feet":
        R.write_tif(path, h / 0.3048, t, R.UTM, dtype="float32")
        R.aux_xml(ctx.path("dem.tif.aux.xml"), unit="ft")
    elif kind == "garbage":
        R.write_tif(path, h, t, R.UTM, dtype="int16")
        ctx.path("dem.tif.aux.xml").write_bytes(b"<PAMDataset><PAMRasterBand band='1'><Offset>3" + bytes(range(256)))
        expect = "plan or refuse"
    return plan_spec([path], start, goal, Truth([Raster(str(path))]), expect)


def worldfile(ctx, kind) -> Spec:
    h = R.heights()
    angle = 30.0 if kind == "rotated" else 0.0
    t = R.placed(h.shape, angle_deg=angle)
    start, goal, *_ = R.route(h.shape, t, R.UTM)
    path = ctx.path("dem.tif")
    extra = ["--dem-crs", R.UTM]
    expect, crs = "plans safely", None
    if kind == "internal_wins":
        R.write_tif(path, h, t, R.UTM, dtype="int16")
        R.world_file(ctx.path("dem.tfw"), Affine.translation(3000, 3000) * t)
        extra, crs = [], None
    else:
        R.write_tif(path, h, None, None, dtype="int16")
        if kind == "garbage":
            ctx.path("dem.tfw").write_text("x\ny\nz\n")
            expect = "refused"
        elif kind == "nan":
            ctx.path("dem.tfw").write_text("nan\n0\n0\nnan\n1000\n2000\n")
            expect = "refused"
        else:
            R.world_file(ctx.path("dem.tfw"), t)
        crs = R.UTM
    truth = Truth([Raster(str(path), crs=crs)]) if expect == "plans safely" else None
    return plan_spec([path], start, goal, truth, expect, extra)


# ----------------------------------------------------------------------------- broken files, wild transforms


def broken(ctx, kind) -> Spec:
    h = R.heights()
    t = R.placed(h.shape)
    start, goal, *_ = R.route(h.shape, t, R.UTM)
    path = ctx.path("dem.tif")
    rng = ctx.rng
    expect, truth = "refused", None
    if kind.startswith("truncated"):
        full = ctx.path("full.tif")
        R.write_tif(full, h, t, R.UTM, dtype="int16", tiled=True, blockxsize=64, blockysize=64, compress="deflate")
        data = full.read_bytes()
        full.unlink()
        path.write_bytes(data[: len(data) * int(kind.removeprefix("truncated")) // 100])
    elif kind == "random_bytes":
        path.write_bytes(rng.integers(0, 256, 50_000, dtype=np.uint8).tobytes())
    elif kind == "tiff_magic_then_garbage":
        path.write_bytes(b"II*\x00" + rng.integers(0, 256, 50_000, dtype=np.uint8).tobytes())
    elif kind == "bigtiff_magic_then_garbage":
        path.write_bytes(b"II+\x00\x08\x00\x00\x00" + rng.integers(0, 256, 50_000, dtype=np.uint8).tobytes())
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "png_named_tif":
        png = ctx.path("x.png")
        R.write_tif(png, h.astype("uint16"), Affine.identity(), None, dtype="uint16", driver="PNG")
        png.rename(path)
        for p in ctx.folder.glob("x.png*"):
            p.unlink()
    elif kind == "huge_sparse":
        # 100,000 x 100,000 pixels (3000 km a side), only the route's tiles written: valid, and
        # it must be read by its window, never whole
        import rasterio
        from rasterio.windows import Window

        n = 100_000
        big_t = R.placed((n, n))
        prof = dict(driver="GTiff", width=n, height=n, count=1, dtype="int16", crs=R.UTM, transform=big_t,
                    nodata=-32768, tiled=True, blockxsize=512, blockysize=512, compress="deflate", sparse_ok=True,
                    BIGTIFF="YES")  # fmt: skip
        data = R.real_crop("ngoanmuc.tif", row0=60, col0=300, rows=400, cols=400)[0]
        r0 = c0 = n // 2 - 200
        with rasterio.open(path, "w", **prof) as dst:
            dst.write(data, 1, window=Window(c0, r0, 400, 400))
        start, goal, *_ = R.route((400, 400), big_t * Affine.translation(c0, r0), R.UTM, (0.4, 0.4), (0.6, 0.6))
        expect, truth = "plans safely", Truth([Raster(str(path))])
    return plan_spec([path], start, goal, truth, expect, bound_s=30.0)


def geotransform(ctx, kind) -> Spec:
    h = R.heights()
    t = R.placed(h.shape)
    start, goal, *_ = R.route(h.shape, t, R.UTM)
    expect, truth, crs = "refused", None, R.UTM
    if kind == "pixel_1e30":
        t2 = Affine(1e30, 0, t.c, 0, -1e30, t.f)
    elif kind == "origin_1e300":
        t2 = Affine(30, 0, 1e300, 0, -30, 1e300)
    elif kind == "pixel_1e-9":
        t2 = Affine(1e-9, 0, t.c + 2400, 0, -1e-9, t.f - 2400)
    elif kind == "geographic_10deg_pixels":
        t2, crs = Affine(10.0, 0, -800.0, 0, -10.0, 800.0), "EPSG:4326"
        expect = "plans, fails or refuses"
    elif kind == "bottom_up":  # row 0 is the southern edge: valid
        t2 = Affine(30, 0, t.c, 0, 30, t.f - 160 * 30)
        expect = "plans safely"
    elif kind == "east_to_west":  # column 0 is the eastern edge: valid
        t2 = Affine(-30, 0, t.c + 160 * 30, 0, -30, t.f)
        expect = "plans safely"
    if kind in ("nan_vrt", "inf_vrt"):
        src = R.write_tif(ctx.path("src.tif"), h, t, R.UTM, dtype="int16")
        path = R.vrt_simple(ctx.path("dem.vrt"), src.name, h.shape, t, R.UTM, relative=True)
        bad = "nan" if kind == "nan_vrt" else "inf"
        text = path.read_text()
        gt_start = text.index("<GeoTransform>") + len("<GeoTransform>")
        gt_end = text.index("</GeoTransform>")
        vals = text[gt_start:gt_end].split(",")
        vals[1] = f" {bad}"
        path.write_text(text[:gt_start] + ",".join(vals) + text[gt_end:])
    else:
        path = R.write_tif(ctx.path("dem.tif"), h, t2, crs, dtype="int16")
        if expect == "plans safely":
            truth = Truth([Raster(str(path))])
            start, goal, *_ = R.route(h.shape, t2, crs)
    return plan_spec([path], start, goal, truth, expect, bound_s=30.0)


# ----------------------------------------------------------------------------- mosaics, archives, remote


def mosaic(ctx, coarse_first: bool, raise_m: float, factor: int = 3) -> Spec:
    fine, ft, crs = R.real_crop("daklak.tif", row0=60, col0=140, rows=120, cols=120)
    if factor == 3:
        big, bt, _ = R.real_crop("daklak.tif", row0=30, col0=110, rows=180, cols=180)
    else:  # (the whole of Daklak, 250 x 420 pixels, at ten times the pixel)
        big, bt, _ = R.real_crop("daklak.tif", row0=0, col0=0, rows=250, cols=420)
    n_r, n_c = big.shape[0] // factor, big.shape[1] // factor
    coarse = big.reshape(n_r, factor, n_c, factor).max(axis=(1, 3)).astype(float) + raise_m
    ct = bt * Affine.scale(factor, factor)
    fpath = R.write_tif(ctx.path("fine.tif"), fine, ft, crs, dtype="int16")
    cpath = R.write_tif(ctx.path("coarse.tif"), coarse, ct, crs, dtype="int16")
    start, goal, *_ = R.route(fine.shape, ft, crs, (0.3, 0.3), (0.7, 0.7))
    dems = [cpath, fpath] if coarse_first else [fpath, cpath]
    # judged by the README's rule: the fine tile's data is the terrain, the coarse one fills what it lacks
    return plan_spec(dems, start, goal, Truth([Raster(str(fpath)), Raster(str(cpath), priority=1)]))


def vsizip(ctx, kind) -> Spec:
    h = R.heights()
    t = R.placed(h.shape)
    start, goal, *_ = R.route(h.shape, t, R.UTM)
    src = R.write_tif(ctx.path("inner.tif"), h, t, R.UTM, dtype="int16")
    member = "a/b/dem.tif" if kind == "nested_folder" else "dem.tif"
    with zipfile.ZipFile(ctx.path("dem.zip"), "w", zipfile.ZIP_DEFLATED) as z:
        z.write(src, member)
    src.unlink()
    expect, mention = "plans safely", None
    if kind == "absolute":
        dem = f"/vsizip/{ctx.path('dem.zip')}/{member}"  # /vsizip//abs/path.zip/dem.tif
    elif kind == "missing_member":
        dem = "/vsizip/dem.zip/nothere_5c1d.tif"
        expect, mention = "refused", "nothere_5c1d.tif"
    else:
        dem = f"/vsizip/dem.zip/{member}"
    truth = Truth([Raster(f"/vsizip/{ctx.path('dem.zip')}/{member}")]) if expect == "plans safely" else None
    return plan_spec([dem], start, goal, truth, expect, mention=mention, bound_s=30.0)


def vsicurl(ctx, kind) -> Spec:
    h = R.heights()
    t = R.placed(h.shape)
    start, goal, *_ = R.route(h.shape, t, R.UTM)
    env, bound, after = {}, 15.0, None
    if kind.startswith("silent"):
        srv = ctx.servers.silent_tcp()
        url = f"/vsicurl/http://127.0.0.1:{srv.port}/dem.tif"
        if kind == "silent_default":
            limit = 41.0  # the README: 20 s a request, retried once 1 s later
        elif kind == "silent_timeout2":  # the user's own, which the README says win: 1 x 2 s
            env, limit = {"GDAL_HTTP_TIMEOUT": "2", "GDAL_HTTP_CONNECTTIMEOUT": "2", "GDAL_HTTP_MAX_RETRY": "0"}, 2.0
        else:  # (retries + 1) x timeout + delay: 2 x 2 s + 1 s
            env = {"GDAL_HTTP_TIMEOUT": "2", "GDAL_HTTP_CONNECTTIMEOUT": "2", "GDAL_HTTP_MAX_RETRY": "1",
                   "GDAL_HTTP_RETRY_DELAY": "1"}  # fmt: skip
            limit = 5.0
        bound = limit + 8.0
        after = contact_bound(srv.first, limit + 3.0, "the server accepted")
    elif kind == "closed_port":
        url = f"/vsicurl/http://127.0.0.1:{ctx.servers.closed_port()}/dem.tif"
    elif kind == "garbage":
        srv = ctx.servers.garbage_http(ctx.rng.integers(0, 256, 20_000, dtype=np.uint8).tobytes())
        url = f"/vsicurl/http://127.0.0.1:{srv.port}/dem.tif"
    elif kind == "vsistdin":
        url = "/vsistdin/"
    elif kind == "served_cog":  # a valid remote DEM: tiled, compressed, read by ranges
        served = R.write_tif(ctx.path("served.tif"), h, t, R.UTM, dtype="int16", tiled=True, compress="deflate")
        srv = ctx.servers.range_http(served.read_bytes())
        url = f"/vsicurl/http://127.0.0.1:{srv.port}/dem.tif"
        return plan_spec([url], start, goal, Truth([Raster(str(served))]), "plans safely", bound_s=45.0)
    else:  # vsimem_missing
        url = "/vsimem/nothing_here.tif"
    return plan_spec(
        [url], start, goal, None, "refused", env=env, bound_s=bound, timeout_s=max(60.0, bound + 20), after=after
    )


def cases() -> list[Case]:
    c = partial(Case, "dem")
    out = rotation_cases() + multiband_cases()
    out += [c(f"complex_{d}", partial(complex_dtype, dtype=d)) for d in ("complex64", "complex128")]
    vrts = ["devzero_raw", "devzero_simple", "fifo_simple", "fifo_raw", "missing_source", "loop_self", "loop_pair",
            "source_dir", "source_symlink_devzero", "cint16", "cfloat32", "valid", "valid_chain",
            "offset_in_vrt"]  # fmt: skip
    out += [c(f"vrt_{k}", partial(vrt_case, kind=k), idle="fifo" in k) for k in vrts]
    devices = ["dem_devzero", "dem_devnull", "dem_devurandom", "dem_fifo", "dem_symlink_devzero", "dem_dir",
               "zones_fifo", "zones_devzero", "zones_symlink_fifo", "params_fifo", "scenario_fifo"]  # fmt: skip
    out += [c(f"device_{k}", partial(device_case, kind=k), idle="fifo" in k) for k in devices]
    poles = ["north_1arcsec", "north_1arcsec_short", "north_wide_pixels", "south_1arcsec", "cap_to_90", "beyond_pole"]
    out += [c(f"pole_{k}", partial(polar, kind=k)) for k in poles]
    for frac in (0.005, 0.01, 0.015, 0.02, 0.03, 0.05):
        for how in ("nodata", "nan"):
            out.append(c(f"hole_{how}_{frac * 100:g}pct", partial(hole, fraction=frac, how=how)))
    out.append(c("hole_nan_undeclared_1pct", partial(hole, fraction=0.01, how="nan_undeclared")))
    out.append(c("holes3_nodata_1.5pct", partial(hole, fraction=0.015, how="nodata", where=(0.3, 0.5, 0.7))))
    out.append(c("holes3_nan_1.5pct", partial(hole, fraction=0.015, how="nan", where=(0.3, 0.5, 0.7))))
    out += [c(f"void_{k}", partial(void_wall, kind=k)) for k in ("wall_gap", "wall_gap_nan", "ridge_crest")]
    sidecars = ["offset300", "offset_minus200", "scale2", "scale_decimetres", "unit_feet", "garbage"]
    out += [c(f"aux_{k}", partial(sidecar, kind=k)) for k in sidecars]
    out += [c(f"worldfile_{k}", partial(worldfile, kind=k)) for k in ("plain", "rotated", "garbage", "nan",
                                                                       "internal_wins")]  # fmt: skip
    brokens = ["truncated10", "truncated30", "truncated60", "random_bytes", "tiff_magic_then_garbage",
               "bigtiff_magic_then_garbage", "empty", "png_named_tif", "huge_sparse"]  # fmt: skip
    out += [c(f"broken_{k}", partial(broken, kind=k)) for k in brokens]
    gts = ["pixel_1e30", "origin_1e300", "pixel_1e-9", "geographic_10deg_pixels", "bottom_up", "east_to_west",
           "nan_vrt", "inf_vrt"]  # fmt: skip
    out += [c(f"geotransform_{k}", partial(geotransform, kind=k)) for k in gts]
    for first in (True, False):
        for raise_m in (100.0, -100.0):
            tag = f"mosaic_{'coarse' if first else 'fine'}_first_coarse_{'raised' if raise_m > 0 else 'lowered'}"
            out.append(c(tag, partial(mosaic, coarse_first=first, raise_m=raise_m)))
        tag = f"mosaic_{'coarse' if first else 'fine'}_first_coarse10x_raised300"
        out.append(c(tag, partial(mosaic, coarse_first=first, raise_m=300.0, factor=10)))
    out += [c(f"vsizip_{k}", partial(vsizip, kind=k)) for k in ("absolute", "relative", "nested_folder",
                                                                 "missing_member")]  # fmt: skip
    remote = (
        "silent_default",
        "silent_timeout2",
        "silent_retry1",
        "closed_port",
        "garbage",
        "vsistdin",
        "vsimem_missing",
        "served_cog",
    )
    for k in remote:
        out.append(Case("dem", f"vsicurl_{k}", partial(vsicurl, kind=k), idle=k.startswith("silent")))
    return out
