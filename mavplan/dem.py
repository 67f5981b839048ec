"""DEM sources: the raster tiles opened, and their heights as the files mean them, in metres.

A plan or a check opens its tiles once, as a :class:`DemMosaic` (each tile's footprint and
pixel in any CRS on request), and reads them from it; :func:`dem_files` turns ``--dem``
(files, folders, URLs) into the tiles' paths. :func:`open_dem` opens any raster GDAL reads
(GeoTIFF, SRTM ``.hgt``, in-memory ``/vsimem/`` and remote ``/vsicurl/`` paths) and returns a
:class:`DemSource`: its horizontal CRS (``--dem-crs`` only for a tile that has none), its
footprint, its pixel size, and :meth:`DemSource.read_metres`, which gives heights in metres:

* the band's scale and offset are applied, as GDAL's own tools do
  (``height = stored * scale + offset``);
* the vertical unit comes from the band's unit type or, failing that, from the CRS's
  vertical axis; feet and US survey feet are converted, an unknown unit is refused, and a
  tile in a CRS measured in feet that does not say its height unit is refused too;
* ellipsoidal heights (a 3D geographic or projected CRS) and depths are refused: mavplan
  needs heights above the geoid (SRTM's EGM96), which is what ArduPilot calls AMSL;
* heights outside :data:`PLAUSIBLE_M` after conversion (a wrong scale, a spike, ``inf``)
  refuse the tile with one line.

One band is read, chosen on purpose (:func:`choose_band`: the one that says elevation, or
the only one, or ``--dem-band``); complex values are refused. Before GDAL opens anything,
every local file it would read (:func:`source_files`: sidecars, archives, a VRT's sources
parsed from its XML) is stat'ed, so a FIFO or a device cannot block or flood it. Remote reads
are bounded (:data:`NETWORK_DEFAULTS`, :func:`remote_request_bound_s`).
"""

from __future__ import annotations

import errno
import math
import os
import re
import stat
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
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

from .errors import DEMError, InputError, MavplanWarning
from .fileio import MAX_FILE_BYTES, regular_file, shown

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


#: GDAL virtual file systems that read over the network (the others read memory or a local archive)
VSI_NETWORK = tuple(p for p in VSI_ALLOWED if p not in ("/vsimem/", "/vsizip/", "/vsitar/", "/vsigzip/", "/vsi7z/"))

#: mavplan's HTTP settings for remote DEMs; an environment variable of the same name wins.
#: GDAL retries a timed-out request too, after GDAL_HTTP_RETRY_DELAY (its default: 30 s), then
#: 2-2.5 times longer at each retry: with 2 retries a server that accepts and never answers held
#: a plan over 3 minutes. Here a request gives up after 20 s (10 s to connect) and is retried
#: once, 1 s later: 41 s at most (:func:`remote_request_bound_s`).
NETWORK_DEFAULTS = {
    "GDAL_HTTP_TIMEOUT": "20",
    "GDAL_HTTP_CONNECTTIMEOUT": "10",
    "GDAL_HTTP_MAX_RETRY": "1",
    "GDAL_HTTP_RETRY_DELAY": "1",
}
#: GDAL's growth of the retry delay at most (it multiplies it by 2 + a random 0 .. 0.5)
_RETRY_GROWTH = 2.5
#: requests of one window's read that may each time out before it fails (measured with GDAL
#: 3.10: its prefetch of the window, the block's read, and that read again for the block alone)
READ_ATTEMPTS = 3


def is_remote(path: str | Path) -> bool:
    """True for a DEM read over the network (``/vsicurl/``, ``/vsis3/``, or an archive on one)."""
    return any(p in str(path) for p in VSI_NETWORK)


def _network_limits(path: str | Path | None = None) -> dict[str, str]:
    """GDAL's HTTP timeouts and retries (:data:`NETWORK_DEFAULTS`), so that a server that never
    answers cannot hold a plan for ever. The user's own settings (environment variables of the
    same names) win.

    For a remote DEM, GDAL neither lists its folder nor probes for sidecar files
    (``GDAL_DISABLE_READDIR_ON_OPEN=EMPTY_DIR``): each probe of a server that stopped answering
    would be one more timeout, and the DEM is what the one file says (as a COG holds it all).
    Local DEMs keep their sidecars (an ``.aux.xml``'s offset, a world file).
    """
    limits = {k: os.environ.get(k, v) for k, v in NETWORK_DEFAULTS.items()}
    if path is not None and is_remote(path):
        limits["GDAL_DISABLE_READDIR_ON_OPEN"] = os.environ.get("GDAL_DISABLE_READDIR_ON_OPEN", "EMPTY_DIR")
    return limits


def remote_request_bound_s() -> float:
    """The longest one HTTP request of a remote DEM may take under the settings in force,
    retries included: ``(retries + 1) * timeout + delay * (1 + 2.5 + 2.5**2 ...)``; ``inf``
    when a setting turns the timeout off (0).

    Opening a DEM ends at its first failed request, so this bounds a plan on a server that
    accepts and never answers; one that stops answering mid-plan fails the window's read
    within :data:`READ_ATTEMPTS` times this. Either ends the plan with one line.
    """
    limits = _network_limits()

    def number(name: str) -> float:
        try:
            value = float(limits[name])
        except ValueError:
            value = float(NETWORK_DEFAULTS[name])
        return value if math.isfinite(value) and value >= 0 else float(NETWORK_DEFAULTS[name])

    timeout, retries, delay = (number(n) for n in ("GDAL_HTTP_TIMEOUT", "GDAL_HTTP_MAX_RETRY", "GDAL_HTTP_RETRY_DELAY"))
    if timeout == 0:
        return math.inf
    retries = int(retries)
    return (retries + 1) * timeout + delay * sum(_RETRY_GROWTH**k for k in range(retries))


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
    #: the band the heights are read from (1-based; :func:`choose_band`)
    band: int = 1
    #: every local file GDAL reads for it (:func:`source_files`)
    files: tuple[str, ...] = ()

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
            with rasterio.Env(**_network_limits(self.path)):
                raw = self.ds.read(self.band, window=window, masked=True)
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


def open_dem(path: str | Path, dem_crs: str | None = None, *, dem_band: int | None = None) -> DemSource:
    """Open a DEM tile, choose its height band and work out its CRS and vertical conversion.

    Every local file it is made of (:func:`source_files`) is stat'ed before GDAL opens it.
    ``dem_band`` (1-based) chooses the band; by default :func:`choose_band` does.

    Raises:
        DEMError: missing or unreadable file, a source or sidecar that is not a regular file,
            no band or no band to choose, complex values, no CRS (and no ``dem_crs``), no
            georeference, ellipsoidal heights, or a vertical unit that cannot be converted.
    """
    name = str(path)
    if is_vsi(name) and not name.startswith(VSI_ALLOWED):
        raise DEMError(f"DEM {name}: this GDAL virtual file system is not read ({', '.join(VSI_ALLOWED)} are)")
    ds, files = _open_checked(name)
    try:
        src = _describe(ds, name, dem_crs, dem_band)
    except BaseException:
        ds.close()
        raise
    src.files = files
    return src


def _describe(ds, name: str, dem_crs: str | None, dem_band: int | None = None) -> DemSource:
    if ds.count < 1:
        raise DEMError(f"DEM {name} has no raster band")
    band = choose_band(ds, name, dem_band)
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
    i = band - 1  # scale, offset and unit are the chosen band's
    scale = float(ds.scales[i]) if ds.scales and ds.scales[i] is not None else 1.0
    offset = float(ds.offsets[i]) if ds.offsets and ds.offsets[i] is not None else 0.0
    if not (math.isfinite(scale) and math.isfinite(offset)) or scale == 0:
        raise DEMError(f"DEM {name} has a band scale {scale:g} / offset {offset:g} that cannot give heights")
    band_unit = (ds.units[i] or "").strip() if ds.units else ""
    metres, unit = _vertical_unit(band_unit, crs_unit, name)
    return DemSource(name, ds, horizontal, scale, offset, metres, unit, band)


#: words of a band's description or metadata that say it holds the terrain's height
ELEVATION_WORDS = frozenset(
    "elevation elevations elev height heights altitude altitudes dem dtm dsm terrain orthometric topography".split()
)
#: words that say a band is about heights without being them (an error, a mask, a geoid model ...)
NOT_ELEVATION_WORDS = frozenset(
    "error errors uncertainty accuracy quality mask flag flags std stddev sigma rmse variance count counts number "
    "num source id weight weights confidence coverage qa alpha canopy slope aspect hillshade shade difference diff "
    "change delta geoid undulation ellipsoid ellipsoidal ndsm ndem agl building buildings tree trees vegetation "
    "chm drainage normalized normalised relative depth".split()
)
#: a height above something other than the sea (above ground, terrain, the nearest drainage) is no terrain
_ABOVE_NOT_SEA = re.compile(r"\babove\s+(?:the\s+)?(?:ground|terrain|surface|nearest|local|bare)\b")
#: band metadata items whose value may name what a band holds (netCDF/HDF attributes, GDAL's items)
_BAND_TEXT_TAGS = frozenset(("description", "long_name", "standard_name", "netcdf_varname", "name", "band_name",
                             "layer_name", "variable", "unittype"))  # fmt: skip
#: bands listed at most in a message
_LISTED_BANDS = 12


def _band_text(ds, band: int) -> str:
    """What a band says it holds: its description and its naming metadata items."""
    parts = [ds.descriptions[band - 1] or ""]
    parts += [str(v) for k, v in ds.tags(band).items() if k.lower() in _BAND_TEXT_TAGS]
    return " ".join(p.strip() for p in parts if p and p.strip())


def says_elevation(text: str) -> bool:
    """True when a band's text names elevation or height (``"elevation"``, ``"DEM"``,
    ``"height_above_mean_sea_level"``) and nothing that is only about it (``"height error"``)."""
    spaced = re.sub(r"([a-z])([A-Z])", r"\1 \2", text)  # camelCase: HeightAboveSeaLevel
    words = set(re.split(r"[^a-z]+", spaced.lower())) | set(re.split(r"[^a-z]+", text.lower()))  # (nDSM whole too)
    if _ABOVE_NOT_SEA.search(" ".join(w for w in re.split(r"[^a-z]+", spaced.lower()) if w)):
        return False
    return bool(words & ELEVATION_WORDS) and not words & NOT_ELEVATION_WORDS


def _band_list(ds, bands) -> str:
    bands = list(bands)
    shown_ = [f"{b} {shown(_band_text(ds, b), 60) if _band_text(ds, b) else '(no description)'} {ds.dtypes[b - 1]}"
              for b in bands[:_LISTED_BANDS]]  # fmt: skip
    more = f", and {len(bands) - _LISTED_BANDS} more" if len(bands) > _LISTED_BANDS else ""
    return ", ".join(shown_) + more


def choose_band(ds, name: str, dem_band: int | None = None) -> int:
    """The band (1-based) a DEM's heights are read from: ``dem_band`` if given; else the one
    band whose description or metadata says elevation or height (:func:`says_elevation`);
    else the only band. Complex values are refused (their real part is not a height).

    Raises:
        DEMError: ``dem_band`` out of range, several bands and none (or more than one) saying
            elevation (the message lists them and names ``--dem-band N``), or a complex band.
    """
    n = ds.count
    if dem_band is not None:
        if isinstance(dem_band, bool) or not isinstance(dem_band, int) or not 1 <= dem_band <= n:
            raise DEMError(
                f"--dem-band {shown(dem_band)}: DEM {name} has {n} band{'s' * (n != 1)} "
                f"({_band_list(ds, range(1, n + 1))}); give 1 to {n}"
            )
        band = dem_band
    else:
        said = [b for b in range(1, n + 1) if says_elevation(_band_text(ds, b))]
        if len(said) > 1:
            raise DEMError(
                f"DEM {name}: {len(said)} bands say they hold elevation ({_band_list(ds, said)}); "
                "choose one with --dem-band N"
            )
        if not said and n > 1:
            raise DEMError(
                f"DEM {name} has {n} bands and none says it holds elevation ({_band_list(ds, range(1, n + 1))}); "
                "choose one with --dem-band N"
            )
        band = said[0] if said else 1
    dtype = ds.dtypes[band - 1]
    if "complex" in dtype:
        raise DEMError(f"DEM {name}: band {band} holds complex numbers ({dtype}), not heights")
    return band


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


# ----------------------------------------------------------------------------- the files a DEM is made of

#: how deep VRTs may nest (a VRT whose source is a VRT whose source ...)
MAX_VRT_DEPTH = 8
#: XML elements of a VRT that name a file GDAL opens (GDAL matches element names ignoring case):
#: simple, complex, raw (VRTRawRasterBand), overview and mask sources, and a warped VRT's dataset
_VRT_FILE_TAGS = ("sourcefilename", "sourcedataset")
#: what GDAL looks for to take a file as a VRT, whatever its name (in its first 1024 bytes)
_VRT_MARK, _HEADER_BYTES = b"<VRTDataset", 1024
#: archive extensions of GDAL's /vsizip/, /vsitar/ and /vsi7z/ (where the archive's own path ends)
_ARCHIVE_EXTENSIONS = (".zip", ".kmz", ".dwf", ".ods", ".xlsx", ".xlsm", ".tar", ".tgz", ".tar.gz", ".7z", ".lpk",
                       ".lpkx", ".mpk", ".mpkx", ".ppkx")  # fmt: skip
_ARCHIVES = ("/vsizip/", "/vsitar/", "/vsi7z/")


def _sidecars(path: str) -> list[str]:
    """The files beside a raster that GDAL may read with it (those that exist): its PAM
    ``.aux.xml``, ``.aux``, external overviews ``.ovr``/``.rrd``, mask ``.msk``, world files
    (``.tfw``, ``.tifw``, ``.wld``, MapInfo ``.tab``) and ``.prj``/``.hdr``, in either case."""
    folder, base = os.path.split(path)
    stem, ext = os.path.splitext(base)
    e = ext[1:]
    world = [f".{e[0]}{e[-1]}w", f".{e}w"] if len(e) >= 2 else []
    pairs = [(base, s) for s in (".aux.xml", ".aux", ".ovr", ".msk")]
    pairs += [(stem, s) for s in (".aux", ".rrd", ".wld", ".tab", ".prj", ".hdr", *world)]
    names = dict.fromkeys(head + s for head, suffix in pairs for s in (suffix, suffix.upper()))
    paths = (os.path.join(folder, n) for n in names)
    return [p for p in paths if p != path and os.path.exists(p)]


def _vsi_local(path: str, role: str) -> str | None:
    """The local file a GDAL virtual path reads: the archive of a ``/vsizip/``, ``/vsitar/``,
    ``/vsi7z/`` path, the file of a ``/vsigzip/`` one; None for memory and the network.

    Raises:
        DEMError: a virtual file system mavplan does not read, or an archive that is not a regular file.
    """
    if not path.startswith(VSI_ALLOWED):
        raise DEMError(f"{role} {path}: this GDAL virtual file system is not read ({', '.join(VSI_ALLOWED)} are)")
    prefix = next((p for p in (*_ARCHIVES, "/vsigzip/") if path.startswith(p)), None)
    if prefix is None:
        return None  # /vsimem/ or the network
    rest = path[len(prefix) :]
    if rest.startswith("{") and "}" in rest:
        inner = rest[1 : rest.index("}")]
    elif prefix == "/vsigzip/":
        inner = rest
    else:  # the archive's path ends at the first archive extension that names a file (as GDAL splits it)
        ends = [m.end() for m in re.finditer("|".join(re.escape(x) for x in _ARCHIVE_EXTENSIONS), rest, re.I)]
        ends = [i for i in ends if i == len(rest) or rest[i] == "/"]
        inner = next((rest[:i] for i in ends if is_vsi(rest[:i]) or os.path.lexists(rest[:i])), None)
        if inner is None:
            return None  # GDAL's own error names it
    if is_vsi(inner):
        return _vsi_local(inner, role)
    full = os.path.abspath(inner)
    regular_file(full, f"{role}'s archive", DEMError)
    return full


def is_vrt(path: str) -> bool:
    """True when GDAL would take ``path`` (a regular file) as a VRT: its header holds ``<VRTDataset``."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # a file turned FIFO since its stat cannot block this
    try:
        return stat.S_ISREG(os.fstat(fd).st_mode) and _VRT_MARK in os.read(fd, _HEADER_BYTES)
    finally:
        os.close(fd)


def _vrt_sources(path: str) -> list[str]:
    """The files a VRT names (absolute, or GDAL virtual paths), parsed before GDAL opens it:
    ``relativeToVRT="1"`` paths start at the VRT's folder, others at the working directory."""
    name = Path(path).name
    try:
        size = os.stat(path).st_size
        if size > MAX_FILE_BYTES:
            raise DEMError(f"VRT {path} is {size / 2**20:.1f} MB; at most {MAX_FILE_BYTES / 2**20:.0f} MB is read")
        with open(path, "rb") as f:
            root = ET.fromstring(f.read(MAX_FILE_BYTES + 1))
    except ET.ParseError as exc:
        raise DEMError(f"VRT {path} is not valid XML ({exc})") from None
    except OSError as exc:
        raise DEMError(f"cannot read VRT {path}: {exc.strerror or exc}") from None
    out = []
    for el in root.iter():
        if not isinstance(el.tag, str) or el.tag.rsplit("}", 1)[-1].lower() not in _VRT_FILE_TAGS:
            continue
        src = (el.text or "").lstrip(" \t\r\n")  # as GDAL's XML parser reads it: a trailing space stays
        if not src:
            raise DEMError(f"VRT {name} has an empty <{el.tag}>")
        if src.lower().startswith("vrt://"):  # GDAL's vrt://path?options connection string
            src = src[6:].split("?", 1)[0]
        relative = next((v for k, v in el.attrib.items() if k.lower() == "relativetovrt"), "0").strip()
        if relative not in ("", "0") and not is_vsi(src) and not os.path.isabs(src):
            src = os.path.join(os.path.dirname(os.path.abspath(path)), src)
        out.append(src if is_vsi(src) else os.path.abspath(src))
    return out


def _collect(path: str, role: str, found: dict[str, None], chain: tuple[str, ...] = ()) -> None:
    """Add to ``found`` every local file GDAL reads for ``path``: itself (or its archive), its
    sidecars, and a VRT's sources, followed through nested VRTs. Each is stat'ed first, before
    GDAL opens anything (GDAL blocks for ever on a FIFO, reads ``/dev/zero`` without end).

    Raises:
        DEMError: a file that is missing (named), not a regular file, or a VRT cycle or too deep a nesting.
    """
    if is_vsi(path):
        archive = _vsi_local(path, role)
        if archive is not None:
            if path.rstrip("/}").lower().endswith(".vrt"):  # (GDAL may open its sources while opening it: unseen)
                raise DEMError(f"{role} {shown(path, 120)} is a VRT inside an archive, whose sources mavplan cannot "
                               "check before GDAL opens them: unpack the archive")  # fmt: skip
            found.setdefault(archive)
        return
    full = os.path.abspath(path)
    regular_file(full, role, DEMError)
    found.setdefault(full)
    for side in _sidecars(full):
        regular_file(side, f"sidecar of {Path(full).name}", DEMError)
        found.setdefault(side)
    if not is_vrt(full):
        return
    if len(chain) >= MAX_VRT_DEPTH:
        raise DEMError(f"VRT {chain[0]} nests VRTs more than {MAX_VRT_DEPTH} deep")
    for src in _vrt_sources(full):
        if src in chain or src == full:
            raise DEMError(f"VRT {full} refers back to {src}: a VRT cannot be its own source")
        if src not in found:  # (a file two VRTs share is stat'ed, and followed, once)
            _collect(src, f"source of VRT {Path(full).name}", found, (*chain, full))


def _listed(ds, name: str, found: dict[str, None]) -> None:
    """Add the files GDAL says the open dataset reads (its GetFileList) to ``found``, each
    stat'ed (a VRT inside an archive may name local files our parse could not see)."""
    for f in ds.files:
        if is_vsi(f) or os.path.abspath(f) not in found:
            _collect(f, f"file of DEM {Path(name).name}", found)


@contextmanager
def _printable_errors() -> Iterator[None]:
    """A DEMError naming a file whose name holds a newline or another control character (a VRT
    can name anything) keeps to one line: such characters are shown escaped."""
    try:
        yield
    except DEMError as exc:
        text = str(exc)
        if text.isprintable():
            raise
        raise DEMError("".join(c if c.isprintable() else repr(c)[1:-1] for c in text)) from None


def _open_checked(name: str) -> tuple[rasterio.DatasetReader, tuple[str, ...]]:
    """Open a DEM after every local file it is made of has been stat'ed; returns it and those files."""
    with _printable_errors():
        if not is_vsi(name):
            regular_file(name, "DEM file", DEMError)
        found: dict[str, None] = {}
        _collect(name, "DEM file", found)
        try:
            with warnings.catch_warnings(), rasterio.Env(**_network_limits(name)):
                warnings.simplefilter("ignore")  # GDAL's NotGeoreferencedWarning: handled below
                ds = rasterio.open(name)
        except (RasterioIOError, OSError, ValueError) as exc:
            raise DEMError(f"cannot read DEM {name}: {str(exc).splitlines()[0]}") from None
        try:
            _listed(ds, name, found)
        except BaseException:
            ds.close()
            raise
    return ds, tuple(found)


def source_files(path: str | Path) -> list[str]:
    """Every local file GDAL reads for the DEM ``path``, absolute: the raster, its sidecars
    (``.aux.xml``, world files, ``.ovr``, ``.msk``, ...), a VRT's sources followed recursively,
    and for a ``/vsizip/`` (``/vsitar/``, ``/vsigzip/``) path the archive. A remote DEM
    (``/vsicurl/``, ``/vsis3/``) or one in memory has none.

    Raises:
        DEMError: as :func:`open_dem` for a file that is missing, not a regular file, or unreadable.
    """
    ds, files = _open_checked(str(path))
    ds.close()
    return list(files)


# ----------------------------------------------------------------------------- a pixel in a local frame


@dataclass(frozen=True)
class PixelScale:
    """A tile's pixel measured in a local frame (:func:`pixel_scale`)."""

    #: lengths in metres of the pixel's two edges: its column step (a, d) and its row step (b, e)
    col_m: float
    row_m: float
    #: from the frame's origin to where the pixel was measured (0: the tile's rectangle holds the origin)
    distance_m: float

    @property
    def size_m(self) -> float:
        """The shorter side: the grid cell that resolves the tile."""
        return min(self.col_m, self.row_m)


def pixel_scale(src: DemSource, to_local: Transformer, from_local: Transformer) -> PixelScale:
    """The tile's pixel in metres in the local frame of ``to_local`` (source CRS to frame) and
    ``from_local`` (its inverse): the lengths of the pixel's two edge vectors there, whatever the
    geotransform's rotation or shear, at the frame's origin (the mission's place) or, for a tile
    that does not hold it, at the tile's point nearest it.

    It depends only on the tile's resolution, its place and the frame, so tiles cut from one
    raster give the same grid as the raster itself, and the planner and ``check`` (one frame) agree.

    Raises:
        DEMError: the pixel has no finite, positive size there.
    """
    t = src.ds.transform
    with gdal_errors(f"cannot place DEM {src.name} on the mission's frame"):
        ox, oy = from_local.transform(0.0, 0.0)
        col, row = ~t * (ox, oy)
        w, h = src.ds.width, src.ds.height
        inside = 0.0 <= col <= w and 0.0 <= row <= h  # False for NaN too
        if not inside:
            col = min(max(col, 0.0), float(w)) if math.isfinite(col) else w / 2
            row = min(max(row, 0.0), float(h)) if math.isfinite(row) else h / 2
            ox, oy = t * (col, row)
        # half an edge vector either side of the point, in the source CRS (for a north-up tile:
        # the points the grid has always been sized from, so its cell does not change)
        xs, ys = to_local.transform(
            [ox - t.a / 2, ox + t.a / 2, ox - t.b / 2, ox + t.b / 2, ox],
            [oy - t.d / 2, oy + t.d / 2, oy - t.e / 2, oy + t.e / 2, oy],
        )
    col_m = float(np.hypot(xs[1] - xs[0], ys[1] - ys[0]))
    row_m = float(np.hypot(xs[3] - xs[2], ys[3] - ys[2]))
    distance_m = 0.0 if inside else float(np.hypot(xs[4], ys[4]))
    if not all(math.isfinite(v) and v > 0 for v in (col_m, row_m)) or not math.isfinite(distance_m):
        raise DEMError(f"DEM {src.path}: cannot work out its pixel size near the mission")
    return PixelScale(col_m, row_m, distance_m)


# ----------------------------------------------------------------------------- the tiles of one plan

#: what a folder given as ``--dem`` stands for: the rasters in it with these extensions
DEM_SUFFIXES = (".tif", ".tiff", ".vrt", ".hgt", ".dem", ".asc", ".img", ".dt0", ".dt1", ".dt2")


def dem_files(paths: Sequence[str | Path]) -> list[str]:
    """``--dem`` as files: a folder stands for the rasters in it (sorted); URLs pass as they are.

    Raises:
        InputError: a path that is not there, or a folder with no raster in it.
    """
    out: list[str] = []
    for p in paths:
        s = str(p)
        if not is_vsi(s) and Path(s).is_dir():
            found = sorted(os.path.abspath(f) for f in Path(s).iterdir() if f.suffix.lower() in DEM_SUFFIXES
                           and f.is_file())  # fmt: skip
            if not found:
                raise InputError(f"--dem {s}: the folder holds no raster ({', '.join(DEM_SUFFIXES)})")
            out += found
        elif not is_vsi(s) and not Path(s).is_file():
            raise InputError(f"--dem {s}: no such file or folder")
        else:
            out.append(s if is_vsi(s) else os.path.abspath(s))
    return out


@dataclass
class DemMosaic:
    """The DEM tiles of one plan or one check, each opened once (:func:`open_dem`: its safety
    checks run then, before GDAL opens it) and read from until the mosaic is closed; use it as
    a context manager.

    It holds open datasets, so it is never pickled: a worker process is sent the paths and opens
    its own mosaic.
    """

    sources: tuple[DemSource, ...]
    _bounds: dict = field(default_factory=dict, init=False, repr=False)
    _transformers: dict = field(default_factory=dict, init=False, repr=False)

    @classmethod
    def open(cls, paths: Sequence[str | Path], dem_crs: str | None = None, *, dem_band: int | None = None) -> DemMosaic:
        """Open every tile of ``paths`` (``dem_crs`` for a tile without a CRS, ``dem_band`` the
        band to read; :func:`open_dem`). A tile that fails closes those opened before it.

        Raises:
            DEMError: no path, or a tile that :func:`open_dem` refuses.
        """
        if not paths:
            raise DEMError("no DEM given")
        _room_for_files(len(paths))
        sources: list[DemSource] = []
        try:
            for p in paths:
                try:
                    sources.append(open_dem(p, dem_crs, dem_band=dem_band))
                except OSError as exc:
                    if exc.errno not in (errno.EMFILE, errno.ENFILE):
                        raise
                    raise DEMError(
                        f"too many files open to hold {len(paths)} DEM tiles at once (at {shown(str(p))}): "
                        "raise the limit (ulimit -n) or join the tiles in one VRT (gdalbuildvrt)"
                    ) from None
        except BaseException:
            for src in sources:
                src.ds.close()
            raise
        return cls(tuple(sources))

    def close(self) -> None:
        for src in self.sources:
            src.ds.close()

    def __enter__(self) -> DemMosaic:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __reduce__(self):
        raise TypeError("a DemMosaic holds open datasets: send a worker the DEM's paths and let it open its own")

    def bounds_in(self, crs) -> list[tuple[float, float, float, float]]:
        """Each tile's footprint ``(west, south, east, north)`` in ``crs`` (:meth:`DemSource.bounds_in`),
        worked out once per CRS."""
        if crs not in self._bounds:
            self._bounds[crs] = [src.bounds_in(crs) for src in self.sources]
        return self._bounds[crs]

    def transformers(self, src: DemSource, crs) -> tuple[Transformer, Transformer]:
        """``src``'s CRS to ``crs`` and back, built once per pair of CRSs (pyproj takes about 20 ms a pair)."""
        key = (src.crs.to_wkt(), crs)
        if key not in self._transformers:
            with gdal_errors(f"cannot place DEM {src.name} on the mission's frame"):
                self._transformers[key] = (
                    Transformer.from_crs(src.crs, crs, always_xy=True),
                    Transformer.from_crs(crs, src.crs, always_xy=True),
                )
        return self._transformers[key]

    def pixel_scales(self, crs) -> list[PixelScale]:
        """Each tile's pixel measured in the local frame ``crs`` at its origin (:func:`pixel_scale`)."""
        return [pixel_scale(src, *self.transformers(src, crs)) for src in self.sources]


def _room_for_files(n_tiles: int) -> None:
    """Raise this process's soft limit on open files towards its hard limit when a mosaic of
    ``n_tiles`` (each held open, with its sidecars) would come near it (a folder of tiles)."""
    try:
        import resource
    except ImportError:  # (not on Windows)
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    want = 2 * n_tiles + 256
    if soft == resource.RLIM_INFINITY or soft >= want:
        return
    try:
        resource.setrlimit(resource.RLIMIT_NOFILE, (want if hard == resource.RLIM_INFINITY else min(want, hard), hard))
    except (ValueError, OSError):
        pass  # what is left is refused in one line when a tile cannot be opened


@contextmanager
def mosaic_of(
    dem: DemMosaic | Sequence[str | Path], dem_crs: str | None = None, *, dem_band: int | None = None
) -> Iterator[DemMosaic]:
    """``dem`` itself when it is an open mosaic (its opener closes it), else its paths opened as one
    (:meth:`DemMosaic.open`) for the ``with`` block."""
    if isinstance(dem, DemMosaic):
        yield dem
        return
    with DemMosaic.open(dem, dem_crs, dem_band=dem_band) as mosaic:
        yield mosaic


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
