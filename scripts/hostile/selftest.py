"""The judge judged: before any case runs, the raw-pixel reference must catch hand-made
missions that are unsafe by construction and pass the ones that are not (rotated and sheared
rasters with a single-pixel peak, a void over a wall, a zone, a two-band file, a sidecar offset).
No mavplan code is involved."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import missions as M
from . import rasters as R
from .truth import Raster, Truth, judge_items


def _line_max(h: np.ndarray, p0, p1) -> float:
    f = np.linspace(0.0, 1.0, 600)
    rr = np.round(p0[0] + f * (p1[0] - p0[0])).astype(int)
    cc = np.round(p0[1] + f * (p1[1] - p0[1])).astype(int)
    return float(np.nanmax([h[rr + dr, cc + dc] for dr in (-2, -1, 0, 1, 2) for dc in (-2, -1, 0, 1, 2)]))


def _mission(start: str, goal: str, alt: float, truth: Truth):
    (slat, slon), (glat, glon) = (map(float, p.split(",")) for p in (start, goal))
    ground = float(truth.ground([slon], [slat])[0])
    return M.items_for([(glat, glon)], alt, 0, home=(slat, slon), home_alt_m=ground)


def _expect(failures: list, what: str, items, truth: Truth, unsafe: bool) -> None:
    found = [f for f in judge_items(items, truth, what) if f.judgement == "unsafe"]
    if bool(found) != unsafe:
        failures.append(f"{what}: the judge says {'unsafe' if found else 'safe'}, the construction says "
                        f"{'unsafe' if unsafe else 'safe'} ({'; '.join(f.detail for f in found)})")  # fmt: skip


def run(folder: Path) -> tuple[int, list[str]]:
    """(checks made, failures)."""
    folder.mkdir(parents=True, exist_ok=True)
    failures: list[str] = []
    n = 0
    for angle, shear in ((0.0, (0.0, 0.0)), (37.0, (0.0, 0.0)), (90.0, (0.0, 0.0)), (133.0, (0.0, 0.0)),
                         (20.0, (25.0, 0.0)), (89.0, (0.0, 0.0))):  # fmt: skip
        h = R.heights()
        t = R.placed(h.shape, angle_deg=angle, shear_deg=shear)
        start, goal, p0, p1 = R.route(h.shape, t, R.UTM)
        base = _line_max(h, p0, p1)
        R.add_peak(h, R.on_line(p0, p1, 0.7), rise_m=300.0)
        path = R.write_tif(folder / f"rot{angle:g}_{shear[0]:g}.tif", h, t, R.UTM, dtype="int16")
        truth = Truth([Raster(str(path))])
        peak = float(h.max())
        _expect(failures, f"rotated {angle:g} sheared {shear[0]:g}: under the peak", _mission(start, goal, base + 80,
                truth), truth, unsafe=True)  # fmt: skip
        _expect(failures, f"rotated {angle:g} sheared {shear[0]:g}: over the peak", _mission(start, goal, peak + 80,
                truth), truth, unsafe=False)  # fmt: skip
        n += 2
    # a void over a wall: filled with its highest rim pixel, the gap is as high as the wall
    h = R.heights()
    t = R.placed(h.shape)
    start, goal, p0, p1 = R.route(h.shape, t, R.UTM)
    base = _line_max(h, p0, p1)
    yy, xx = np.mgrid[0 : h.shape[0], 0 : h.shape[1]]
    mid = R.on_line(p0, p1, 0.7)
    wall = np.abs(((yy - mid[0]) + (xx - mid[1])) / np.sqrt(2)) <= 1.0
    h = np.where(wall, h + 300.0, h)
    h[(yy - mid[0]) ** 2 + (xx - mid[1]) ** 2 <= 9] = np.nan
    path = R.write_tif(folder / "wall.tif", np.where(np.isnan(h), -32768, h), t, R.UTM, dtype="int16", nodata=-32768)
    truth = Truth([Raster(str(path))])
    _expect(failures, "a void over a wall: through the gap", _mission(start, goal, base + 80, truth), truth, True)
    _expect(failures, "a void over a wall: over it", _mission(start, goal, float(np.nanmax(h)) + 80, truth), truth,
            False)  # fmt: skip
    # the intended band, a sidecar's offset, a zone on the way
    h = R.heights()
    start, goal, p0, p1 = R.route(h.shape, t, R.UTM)
    base = _line_max(h, p0, p1)
    two = R.write_tif(folder / "two.tif", [np.zeros_like(h), h], t, R.UTM, dtype="int16")
    _expect(failures, "band 2's heights", _mission(start, goal, base + 80, Truth([Raster(str(two), band=2)])),
            Truth([Raster(str(two), band=2)]), False)  # fmt: skip
    _expect(failures, "band 2's heights, flown as if band 1's", _mission(start, goal, 80.0, Truth([Raster(str(two))])),
            Truth([Raster(str(two), band=2)]), True)  # fmt: skip
    off = R.write_tif(folder / "off.tif", h, t, R.UTM, dtype="int16")
    R.aux_xml(folder / "off.tif.aux.xml", offset=300.0)
    truth = Truth([Raster(str(off))])
    _expect(failures, "a sidecar's +300 m offset", _mission(start, goal, base + 80, truth), truth, True)
    (slat, slon), (glat, glon) = (map(float, p.split(",")) for p in (start, goal))
    for f in (0.15, 0.8):  # on the climb-out, and on the leg
        z = (slat + f * (glat - slat), slon + f * (glon - slon), 150.0)
        zone = Truth([Raster(str(two), band=2)], zones=[z])
        _expect(failures, f"a zone at {f:g} of the way", _mission(start, goal, base + 300, zone), zone, True)
    hill = R.heights()
    R.add_peak(hill, R.on_line(p0, p1, 0.15), rise_m=300.0)
    hpath = R.write_tif(folder / "hill.tif", hill, t, R.UTM, dtype="int16")
    truth = Truth([Raster(str(hpath))])
    _expect(failures, "a climb-out into a hill", _mission(start, goal, float(hill.max()) + 80, truth), truth, True)
    n += 8
    return n, failures
