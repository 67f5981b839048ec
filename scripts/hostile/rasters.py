"""DEMs made at run time: crops of the shared real DEMs placed anew, and their hostile variants."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import rasterio
from affine import Affine
from pyproj import Transformer
from rasterio.windows import Window

ROOT = Path(__file__).resolve().parents[2]
DEMS = Path(os.environ.get("MAVPLAN_DEMS", ROOT.parent / "shared" / "dems"))
UTM = "EPSG:32649"
#: where the synthetic rasters are centred (near Daklak, inside UTM zone 49's extended use)
CENTRE_LONLAT = (108.05, 13.23)
#: plans made by the suite: small swarms, a short time limit (the cases test inputs, not the optimiser)
QUICK = ["--swarm-size", "16", "--iterations", "12", "--time-limit", "4", "--quiet"]


def real_crop(name: str = "daklak.tif", row0: int = 40, col0: int = 120, rows: int = 160, cols: int = 160):
    """A window of a shared DEM: (int16 heights, its transform, its CRS)."""
    with rasterio.open(DEMS / name) as ds:
        win = Window(col0, row0, cols, rows)
        return ds.read(1, window=win), ds.window_transform(win), ds.crs


def heights(rows: int = 160, cols: int = 160, name: str = "daklak.tif") -> np.ndarray:
    """Real terrain (a crop of a shared DEM) as float64 metres."""
    return real_crop(name, rows=rows, cols=cols)[0].astype(np.float64)


def centre_xy(crs: str = UTM) -> tuple[float, float]:
    return Transformer.from_crs("EPSG:4326", crs, always_xy=True).transform(*CENTRE_LONLAT)


def placed(shape, pixel=(30.0, 30.0), angle_deg: float = 0.0, shear_deg=(0.0, 0.0), crs: str = UTM,
           centre=None) -> Affine:  # fmt: skip
    """A transform that puts the raster's centre at ``centre`` (default :data:`CENTRE_LONLAT`),
    rotated counter-clockwise by ``angle_deg`` and sheared, pixels ``pixel`` (x, y) in CRS units."""
    rows, cols = shape
    cx, cy = centre if centre is not None else centre_xy(crs)
    return (
        Affine.translation(cx, cy)
        * Affine.rotation(angle_deg)
        * Affine.shear(*shear_deg)
        * Affine.scale(pixel[0], -pixel[1])
        * Affine.translation(-cols / 2, -rows / 2)
    )


def write_tif(path: Path, bands, transform, crs, *, dtype=None, nodata=None, descriptions=None, tags=None,
              units=None, **creation) -> Path:  # fmt: skip
    """A GeoTIFF of ``bands`` (2-D arrays; one array is one band)."""
    bands = [bands] if isinstance(bands, np.ndarray) and bands.ndim == 2 else list(bands)
    dtype = dtype or bands[0].dtype
    rows, cols = bands[0].shape
    profile = dict(driver="GTiff", width=cols, height=rows, count=len(bands), dtype=dtype)
    if transform is not None:  # (None: no georeference at all, so that a world file is what GDAL reads)
        profile["transform"] = transform
    if crs is not None:
        profile["crs"] = crs
    if nodata is not None:
        profile["nodata"] = nodata
    profile.update(creation)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # NotGeoreferencedWarning for the deliberately bare ones
        with rasterio.open(path, "w", **profile) as dst:
            for i, b in enumerate(bands, start=1):
                dst.write(np.asarray(b).astype(dtype), i)
                if descriptions and descriptions[i - 1] is not None:
                    dst.set_band_description(i, descriptions[i - 1])
                if tags and tags[i - 1]:
                    dst.update_tags(i, **tags[i - 1])
                if units and units[i - 1]:
                    dst.set_band_unit(i, units[i - 1])
    return path


def lonlat_of_pixel(transform: Affine, crs, row: float, col: float) -> tuple[float, float]:
    """(lat, lon) of a fractional pixel position."""
    x, y = transform * (col, row)
    lon, lat = Transformer.from_crs(crs, "EPSG:4326", always_xy=True).transform(x, y)
    return float(lat), float(lon)


def route(shape, transform, crs, f0=(0.25, 0.25), f1=(0.75, 0.75)):
    """Start and goal at fractions (row, col) of the raster, as "LAT,LON" strings, and their pixels."""
    rows, cols = shape
    p0 = (f0[0] * rows, f0[1] * cols)
    p1 = (f1[0] * rows, f1[1] * cols)
    s = lonlat_of_pixel(transform, crs, *p0)
    g = lonlat_of_pixel(transform, crs, *p1)
    return f"{s[0]:.7f},{s[1]:.7f}", f"{g[0]:.7f},{g[1]:.7f}", p0, p1


def on_line(p0, p1, f: float) -> tuple[int, int]:
    """The pixel at fraction ``f`` of the straight line between two pixel positions."""
    return int(p0[0] + f * (p1[0] - p0[0])), int(p0[1] + f * (p1[1] - p0[1]))


def add_peak(h: np.ndarray, rc, rise_m: float = 350.0) -> None:
    """A single-pixel peak ``rise_m`` above the highest pixel around it."""
    r, c = rc
    h[r, c] = h[max(r - 3, 0) : r + 4, max(c - 3, 0) : c + 4].max() + rise_m


def square_hole(h: np.ndarray, centre, fraction: float, value=np.nan) -> tuple[slice, slice]:
    """A square void of ``fraction`` of the raster's pixels centred on ``centre``."""
    side = max(int(round(np.sqrt(fraction * h.size))), 1)
    r0, c0 = int(centre[0] - side // 2), int(centre[1] - side // 2)
    sl = (slice(r0, r0 + side), slice(c0, c0 + side))
    h[sl] = value
    return sl


def vrt_simple(path: Path, source: str, shape, transform, crs: str, dtype: str = "Int16", src_dtype: str | None = None,
               relative: bool = False, band_attrs: str = "") -> Path:  # fmt: skip
    """A VRT of one SimpleSource band (``source`` as written: relative to the VRT if ``relative``)."""
    rows, cols = shape
    gt = ", ".join(repr(float(v)) for v in transform.to_gdal())
    srs = rasterio.crs.CRS.from_user_input(crs).to_wkt()
    path.write_text(
        f'<VRTDataset rasterXSize="{cols}" rasterYSize="{rows}">\n'
        f"  <SRS>{_xml(srs)}</SRS>\n  <GeoTransform>{gt}</GeoTransform>\n"
        f'  <VRTRasterBand dataType="{dtype}" band="1"{band_attrs}>\n'
        f'    <SimpleSource><SourceFilename relativeToVRT="{int(relative)}">{_xml(source)}</SourceFilename>'
        f"<SourceBand>1</SourceBand>"
        f'<SourceProperties RasterXSize="{cols}" RasterYSize="{rows}" DataType="{src_dtype or dtype}"/>'
        f'<SrcRect xOff="0" yOff="0" xSize="{cols}" ySize="{rows}"/>'
        f'<DstRect xOff="0" yOff="0" xSize="{cols}" ySize="{rows}"/></SimpleSource>\n'
        "  </VRTRasterBand>\n</VRTDataset>\n"
    )
    return path


def vrt_raw(path: Path, source: str, shape, transform, crs: str) -> Path:
    """A VRT whose raw band reads ``source`` (a device, a FIFO) as little-endian Int16."""
    rows, cols = shape
    gt = ", ".join(repr(float(v)) for v in transform.to_gdal())
    srs = rasterio.crs.CRS.from_user_input(crs).to_wkt()
    path.write_text(
        f'<VRTDataset rasterXSize="{cols}" rasterYSize="{rows}">\n'
        f"  <SRS>{_xml(srs)}</SRS>\n  <GeoTransform>{gt}</GeoTransform>\n"
        '  <VRTRasterBand dataType="Int16" band="1" subClass="VRTRawRasterBand">\n'
        f'    <SourceFilename relativeToVRT="0">{_xml(source)}</SourceFilename>\n'
        f"    <ImageOffset>0</ImageOffset><PixelOffset>2</PixelOffset><LineOffset>{2 * cols}</LineOffset>"
        "<ByteOrder>LSB</ByteOrder>\n"
        "  </VRTRasterBand>\n</VRTDataset>\n"
    )
    return path


def aux_xml(path: Path, *, scale=None, offset=None, unit=None, extra: str = "") -> Path:
    """A PAM sidecar (``<dem>.aux.xml``) giving band 1 a scale, an offset or a unit."""
    parts = []
    if offset is not None:
        parts.append(f"<Offset>{offset!r}</Offset>")
    if scale is not None:
        parts.append(f"<Scale>{scale!r}</Scale>")
    if unit is not None:
        parts.append(f"<UnitType>{unit}</UnitType>")
    path.write_text(f'<PAMDataset><PAMRasterBand band="1">{"".join(parts)}</PAMRasterBand>{extra}</PAMDataset>\n')
    return path


def world_file(path: Path, t: Affine) -> Path:
    """An ESRI world file for transform ``t`` (its lines: a, d, b, e, and the first pixel's centre)."""
    cx, cy = t * (0.5, 0.5)
    path.write_text("\n".join(repr(float(v)) for v in (t.a, t.d, t.b, t.e, cx, cy)) + "\n")
    return path


def _xml(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")
