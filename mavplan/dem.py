"""DEM sources: one raster tile opened, and its heights as the file means them, in metres.

:func:`open_dem` opens any raster GDAL reads (GeoTIFF, SRTM ``.hgt``, in-memory
``/vsimem/`` and remote ``/vsicurl/`` paths) and returns a :class:`DemSource`: its horizontal
CRS (``--dem-crs`` only for a tile that has none), its footprint, its pixel size, and
:meth:`DemSource.read_metres`, which gives heights in metres:

* the band's scale and offset are applied, as GDAL's own tools do
  (``height = stored * scale + offset``);
* the vertical unit comes from the band's unit type or, failing that, from the CRS's
  vertical axis; feet and US survey feet are converted, an unknown unit is refused, and a
  tile in a CRS measured in feet that does not say its height unit is refused too;
* ellipsoidal heights (a 3D geographic or projected CRS) and depths are refused: mavplan
  needs heights above the geoid (SRTM's EGM96), which is what ArduPilot calls AMSL;
* heights outside :data:`PLAUSIBLE_M` after conversion (a wrong scale, a spike, ``inf``)
  refuse the tile with one line.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rasterio
from pyproj import CRS as ProjCRS
from pyproj import Transformer
from pyproj.exceptions import CRSError as ProjCRSError
from pyproj.exceptions import ProjError
from rasterio._err import CPLE_BaseError
from rasterio.crs import CRS
from rasterio.errors import CRSError, RasterioError, RasterioIOError
from rasterio.warp import transform_bounds
from rasterio.windows import Window

from .errors import DEMError, MavplanWarning
from .fileio import regular_file, shown

#: Heights a real terrain can have, metres (Dead Sea shore to above Everest).
PLAUSIBLE_M = (-500.0, 9000.0)
_FOOT = 0.3048
_US_FOOT = 1200.0 / 3937.0
#: vertical unit names (GDAL's unit type, PROJ's axis unit, lower case) -> metres per unit
UNITS_M = {
    "m": 1.0,
    "metre": 1.0,
    "meter": 1.0,
    "metres": 1.0,
    "meters": 1.0,
    "cm": 0.01,
    "centimetre": 0.01,
    "centimeter": 0.01,
    "ft": _FOOT,
    "foot": _FOOT,
    "feet": _FOOT,
    "international foot": _FOOT,
    "ft_intl": _FOOT,
    "us survey foot": _US_FOOT,
    "us survey feet": _US_FOOT,
    "us-ft": _US_FOOT,
    "us_ft": _US_FOOT,
    "ftus": _US_FOOT,
    "ft_us": _US_FOOT,
    "foot_us": _US_FOOT,
    "survey foot": _US_FOOT,
}


@contextmanager
def gdal_errors(what: str) -> Iterator[None]:
    """Turn what GDAL or PROJ raise (a CRS they cannot transform, unreadable data) into one DEMError line."""
    try:
        yield
    except (CPLE_BaseError, RasterioError, ProjError, ProjCRSError) as exc:
        raise DEMError(f"{what}: {str(exc).splitlines()[0][:200]}") from None


def is_vsi(path: str | Path) -> bool:
    """True for a GDAL virtual file system path (``/vsimem/``, ``/vsicurl/``, ``/vsis3/``, ...)."""
    return str(path).startswith("/vsi")


#: GDAL virtual file systems a DEM may come from: memory, the network, archives. Not
#: ``/vsistdin/`` and the like, where a read can block for ever.
VSI_ALLOWED = (
    "/vsimem/", "/vsicurl/", "/vsis3/", "/vsigs/", "/vsiaz/", "/vsiadls/", "/vsioss/", "/vsiswift/",
    "/vsiwebhdfs/", "/vsizip/", "/vsitar/", "/vsigzip/", "/vsi7z/",
)  # fmt: skip


def _network_limits() -> dict[str, str]:
    """GDAL's HTTP timeouts, so that a server that never answers cannot hold a plan for ever.

    The user's own settings (environment variables of the same names) win.
    """
    return {
        "GDAL_HTTP_TIMEOUT": os.environ.get("GDAL_HTTP_TIMEOUT", "30"),
        "GDAL_HTTP_CONNECTTIMEOUT": os.environ.get("GDAL_HTTP_CONNECTTIMEOUT", "10"),
        "GDAL_HTTP_MAX_RETRY": os.environ.get("GDAL_HTTP_MAX_RETRY", "2"),
    }


@dataclass
class DemSource:
    """An open DEM tile; use as a context manager."""

    path: str
    ds: rasterio.DatasetReader
    #: the horizontal CRS (the tile's own, or ``--dem-crs`` for a tile without one)
    crs: CRS
    scale: float
    offset: float
    #: metres per stored unit after scale and offset, and that unit's name
    metres_per_unit: float
    unit: str

    def __enter__(self) -> DemSource:
        return self

    def __exit__(self, *exc) -> None:
        self.ds.close()

    @property
    def name(self) -> str:
        return Path(self.path).name

    def bounds_in(self, crs) -> tuple[float, float, float, float]:
        """The tile's footprint ``(west, south, east, north)`` in ``crs`` (any pixel orientation)."""
        b = self.ds.bounds
        west, east = sorted((b.left, b.right))
        south, north = sorted((b.bottom, b.top))
        with gdal_errors(f"cannot place DEM {self.name} on the mission's frame"):
            return transform_bounds(self.crs, crs, west, south, east, north, densify_pts=21)

    def window_over(self, crs, bounds) -> Window | None:
        """The pixel window under ``bounds`` (given in ``crs``), grown by 2 pixels; None if disjoint."""
        with gdal_errors(f"cannot place DEM {self.name} on the mission's frame"):
            west, south, east, north = transform_bounds(crs, self.crs, *bounds, densify_pts=21)
        inv = ~self.ds.transform
        cols, rows = zip(*(inv * (x, y) for x in (west, east) for y in (south, north)))
        col0, row0 = math.floor(min(cols)) - 2, math.floor(min(rows)) - 2
        col1, row1 = math.ceil(max(cols)) + 2, math.ceil(max(rows)) + 2
        col0, row0, col1, row1 = max(col0, 0), max(row0, 0), min(col1, self.ds.width), min(row1, self.ds.height)
        if col1 <= col0 or row1 <= row0:
            return None
        return Window(col0, row0, col1 - col0, row1 - row0)

    def read_metres(self, window: Window) -> np.ndarray:
        """Heights in metres over ``window`` (NaN where the tile has no data).

        Raises:
            DEMError: unreadable data, or heights outside :data:`PLAUSIBLE_M` after conversion.
        """
        try:
            with rasterio.Env(**_network_limits()):
                raw = self.ds.read(1, window=window, masked=True)
        except (RasterioIOError, OSError) as exc:
            raise DEMError(f"cannot read DEM {self.path}: {str(exc).splitlines()[0]}") from None
        h = raw.astype(np.float64).filled(np.nan)
        with np.errstate(over="ignore", invalid="ignore"):
            h = (h * self.scale + self.offset) * self.metres_per_unit
        _check_plausible(h, self)
        return h


def _check_plausible(h: np.ndarray, src: DemSource) -> None:
    if np.isinf(h).any():
        raise DEMError(f"DEM {src.name} has infinite heights; a DEM must hold finite heights or nodata")
    finite = h[np.isfinite(h)]
    if not finite.size:
        return
    lo, hi = float(finite.min()), float(finite.max())
    if lo < PLAUSIBLE_M[0] or hi > PLAUSIBLE_M[1]:
        how = []
        if (src.scale, src.offset) != (1.0, 0.0):
            how.append(f"scale {src.scale:g} and offset {src.offset:g} applied")
        if src.metres_per_unit != 1.0:
            how.append(f"{src.unit} converted to metres")
        raise DEMError(
            f"DEM {src.name} has heights from {lo:.6g} to {hi:.6g} m{' (' + ', '.join(how) + ')' if how else ''}, "
            f"outside {PLAUSIBLE_M[0]:g} .. {PLAUSIBLE_M[1]:g} m: not a terrain in metres (check its nodata, "
            "scale, offset and units)"
        )


def open_dem(path: str | Path, dem_crs: str | None = None) -> DemSource:
    """Open a DEM tile and work out its CRS and vertical conversion.

    Raises:
        DEMError: missing or unreadable file, no band, no CRS (and no ``dem_crs``), no
            georeference, ellipsoidal heights, or a vertical unit that cannot be converted.
    """
    name = str(path)
    if is_vsi(name) and not name.startswith(VSI_ALLOWED):
        raise DEMError(f"DEM {name}: this GDAL virtual file system is not read ({', '.join(VSI_ALLOWED)} are)")
    if not is_vsi(name):
        regular_file(path, "DEM file", DEMError)
    try:
        with warnings.catch_warnings(), rasterio.Env(**_network_limits()):
            warnings.simplefilter("ignore")  # GDAL's NotGeoreferencedWarning: handled below
            ds = rasterio.open(name)
    except (RasterioIOError, OSError, ValueError) as exc:
        raise DEMError(f"cannot read DEM {name}: {str(exc).splitlines()[0]}") from None
    try:
        return _describe(ds, name, dem_crs)
    except BaseException:
        ds.close()
        raise


def _describe(ds, name: str, dem_crs: str | None) -> DemSource:
    if ds.count < 1:
        raise DEMError(f"DEM {name} has no raster band")
    if ds.transform.is_identity:
        raise DEMError(f"DEM {name} has no georeference (identity transform)")
    t = ds.transform
    if not all(math.isfinite(v) for v in (t.a, t.b, t.c, t.d, t.e, t.f)) or t.determinant == 0:
        raise DEMError(f"DEM {name} has a degenerate georeference (pixel size {t.a:g} x {t.e:g})")
    own = ds.crs
    if own is None and dem_crs is None:
        raise DEMError(f"DEM {name} has no CRS; give it with --dem-crs (e.g. --dem-crs EPSG:4326)")
    if dem_crs is not None:
        try:
            given = CRS.from_wkt(ProjCRS.from_user_input(dem_crs).to_wkt())
        except (ProjCRSError, CRSError, ValueError, TypeError) as exc:
            raise DEMError(f"--dem-crs {shown(dem_crs)} is not a CRS: {str(exc).splitlines()[0][:160]}") from None
        if own is not None and own != given:
            warnings.warn(
                f"{Path(name).name} has its own CRS ({own.to_string()}); --dem-crs {dem_crs} is only "
                "used for tiles without one",
                MavplanWarning,
                stacklevel=4,
            )
    crs = own if own is not None else given
    horizontal, crs_unit = _split_crs(crs, name)
    scale = float(ds.scales[0]) if ds.scales and ds.scales[0] is not None else 1.0
    offset = float(ds.offsets[0]) if ds.offsets and ds.offsets[0] is not None else 0.0
    if not (math.isfinite(scale) and math.isfinite(offset)) or scale == 0:
        raise DEMError(f"DEM {name} has a band scale {scale:g} / offset {offset:g} that cannot give heights")
    band_unit = (ds.units[0] or "").strip() if ds.units else ""
    metres, unit = _vertical_unit(band_unit, crs_unit, name)
    return DemSource(name, ds, horizontal, scale, offset, metres, unit)


def _split_crs(crs: CRS, name: str) -> tuple[CRS, tuple[str, float] | None]:
    """The horizontal part of a CRS, and the vertical unit it declares: ``(name, metres)``, or None.

    A projected CRS in feet without a vertical axis gives ``("<unit> (horizontal)", factor)``:
    its heights are probably in feet too, which only the band's unit can settle.
    """
    try:
        pc = ProjCRS.from_wkt(crs.to_wkt())
    except Exception as exc:  # pyproj raises its own CRSError family
        raise DEMError(f"DEM {name}: cannot interpret its CRS ({str(exc).splitlines()[0]})") from None
    parts = pc.sub_crs_list if pc.is_compound else [pc]
    if not (parts[0].is_geographic or parts[0].is_projected):
        raise DEMError(f"DEM {name}: its CRS ({pc.name}) is not tied to the Earth; give a geographic or projected one")
    ellipsoid = parts[0].ellipsoid
    if ellipsoid is None or not 6.35e6 < ellipsoid.semi_major_metre < 6.40e6:
        body = ellipsoid.name if ellipsoid is not None else "none"
        raise DEMError(f"DEM {name}: its CRS ({pc.name}) is not on the Earth (ellipsoid: {body})")
    if pc.is_geographic and not pc.is_compound and len(pc.axis_info) == 3:
        raise DEMError(
            f"DEM {name} holds ellipsoidal heights ({pc.name}); mavplan needs heights above the geoid "
            "(EGM96, what ArduPilot calls AMSL): convert them first"
        )
    vertical = [ax for part in parts for ax in part.axis_info if ax.direction in ("up", "down")]
    horizontal = CRS.from_wkt(parts[0].to_wkt()) if pc.is_compound else crs
    if vertical:
        ax = vertical[0]
        if "ellipsoid" in ax.name.lower():
            raise DEMError(
                f"DEM {name} holds ellipsoidal heights ({pc.name}); mavplan needs heights above the geoid "
                "(EGM96, what ArduPilot calls AMSL): convert them first"
            )
        if ax.direction == "down":
            raise DEMError(f"DEM {name} holds depths ({ax.name}, positive down), not heights")
        return horizontal, (ax.unit_name, float(ax.unit_conversion_factor))
    linear = [ax for ax in parts[0].axis_info if ax.direction in ("east", "north")]
    if pc.is_projected and linear and abs(linear[0].unit_conversion_factor - 1.0) > 1e-9:
        return horizontal, (f"{linear[0].unit_name} (horizontal)", float(linear[0].unit_conversion_factor))
    return horizontal, None


def _vertical_unit(band_unit: str, crs_unit: tuple[str, float] | None, name: str) -> tuple[float, str]:
    """Metres per height unit, from the band's unit type and the CRS (they must agree)."""
    band = None
    if band_unit:
        key = band_unit.lower().rstrip(".")
        if key not in UNITS_M:
            raise DEMError(
                f"DEM {name}: height unit {shown(band_unit)} is not one mavplan converts (metres, feet, US survey feet)"
            )
        band = UNITS_M[key]
    if crs_unit is None:
        return (band, band_unit) if band is not None else (1.0, "metre")
    crs_name, crs_factor = crs_unit
    if crs_name.endswith("(horizontal)"):
        if band is None:
            raise DEMError(
                f"DEM {name} is in a CRS measured in {crs_name.removesuffix(' (horizontal)')} and does not say "
                "the unit of its heights; set the band's unit (gdal_edit.py -units metre|ft ...)"
            )
        return band, band_unit
    if band is not None and abs(band - crs_factor) > 1e-6 * crs_factor:
        raise DEMError(
            f"DEM {name}: the band's height unit {shown(band_unit)} disagrees with its vertical CRS ({crs_name})"
        )
    return crs_factor, crs_name


# ----------------------------------------------------------------------------- several tiles


def union_bounds(paths: Sequence[str | Path], crs, dem_crs: str | None = None) -> tuple[float, float, float, float]:
    """Bounding box ``(west, south, east, north)`` in ``crs`` of the union of the tiles' footprints."""
    boxes = []
    for p in paths:
        with open_dem(p, dem_crs) as src:
            boxes.append(src.bounds_in(crs))
    b = np.array(boxes)
    return float(b[:, 0].min()), float(b[:, 1].min()), float(b[:, 2].max()), float(b[:, 3].max())


def centre_deg(paths: Sequence[str | Path], dem_crs: str | None = None) -> tuple[float, float]:
    """Latitude and longitude of the centre of the tiles' union (to centre a frame on)."""
    west, south, east, north = union_bounds(paths, "EPSG:4326", dem_crs)
    return (south + north) / 2, (west + east) / 2


def pixel_size_m(path: str | Path, local_crs, dem_crs: str | None = None) -> float:
    """The tile's pixel size in metres at the origin of ``local_crs`` (the smaller of its two sides).

    It depends only on the tile's resolution and the frame, so tiles cut from one raster
    give the same grid as the raster itself.
    """
    with open_dem(path, dem_crs) as src, gdal_errors(f"cannot place DEM {src.name} on the mission's frame"):
        to_local = Transformer.from_crs(src.crs, local_crs, always_xy=True)
        ox, oy = Transformer.from_crs(local_crs, src.crs, always_xy=True).transform(0.0, 0.0)
        a, e = abs(src.ds.transform.a), abs(src.ds.transform.e)
        xs, ys = to_local.transform([ox - a / 2, ox + a / 2, ox, ox], [oy, oy, oy - e / 2, oy + e / 2])
    size = float(min(np.hypot(xs[1] - xs[0], ys[1] - ys[0]), np.hypot(xs[3] - xs[2], ys[3] - ys[2])))
    if not (math.isfinite(size) and size > 0):
        raise DEMError(f"DEM {path}: cannot work out its pixel size near the mission")
    return size


# ----------------------------------------------------------------------------- demo DEM

DEMO_DEM_NAME = "jacksboro_fault_dem.npz"


def demo_dem_path() -> str:
    """matplotlib's sample DEM (Jacksboro fault, Tennessee) as an in-memory GeoTIFF (``/vsimem/``).

    It is a real 3-arc-second USGS DEM that ships inside matplotlib, so a fresh install
    can plan without downloading anything; being in memory, it leaves no file behind.
    """
    import importlib.util

    from rasterio.transform import from_origin

    spec = importlib.util.find_spec("matplotlib")
    if spec is None or not spec.submodule_search_locations:
        raise DEMError("no --dem given and matplotlib's sample DEM is not installed")
    npz = Path(spec.submodule_search_locations[0]) / "mpl-data" / "sample_data" / DEMO_DEM_NAME
    if not npz.exists():
        raise DEMError(f"no --dem given and the sample DEM {npz} is missing")
    with np.load(npz) as d:
        elev = d["elevation"].astype(np.int16)
        # The file's 'ymin' is the northern edge: row 0 is north (the Pine Mountain ridge runs SW-NE).
        west, north = float(d["xmin"]), float(max(d["ymin"], d["ymax"]))
        dx, dy = float(d["dx"]), float(d["dy"])
    out = "/vsimem/mavplan/jacksboro_fault_dem.tif"
    profile = dict(
        driver="GTiff",
        width=elev.shape[1],
        height=elev.shape[0],
        count=1,
        dtype="int16",
        crs="EPSG:4326",
        transform=from_origin(west, north, dx, dy),
    )
    with rasterio.open(out, "w", **profile) as dst:
        dst.write(elev, 1)
    return out
