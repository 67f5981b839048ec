"""Conversion between WGS84 latitude/longitude and a local metric frame.

The planner works in a local azimuthal equidistant projection centred on the mission
area: x east, y north, in metres. Within a few tens of kilometres of the centre its
scale error is far below a DEM cell, so lengths measured in it are ground distances.
Latitude and longitude appear only at the edges (input points, zones, mission items).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pyproj import CRS, Transformer

#: WGS84 longitude/latitude on the frame's own ellipsoid: the same numbers as EPSG:4326 (whose
#: datum PROJ would only join to the frame's by a null "ballpark" offset), without the 10 ms
#: database search for that operation each frame costs
_LONLAT = CRS.from_proj4("+proj=longlat +ellps=WGS84 +no_defs")


@dataclass(frozen=True)
class LocalFrame:
    """A local east/north metric frame centred on (``lat0_deg``, ``lon0_deg``)."""

    lat0_deg: float
    lon0_deg: float
    crs: CRS = field(init=False, repr=False, compare=False)
    _fwd: Transformer = field(init=False, repr=False, compare=False)
    _inv: Transformer = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        crs = CRS.from_proj4(
            f"+proj=aeqd +lat_0={self.lat0_deg:.9f} +lon_0={self.lon0_deg:.9f} "
            "+x_0=0 +y_0=0 +ellps=WGS84 +units=m +no_defs"
        )
        object.__setattr__(self, "crs", crs)
        object.__setattr__(self, "_fwd", Transformer.from_crs(_LONLAT, crs, always_xy=True))
        object.__setattr__(self, "_inv", Transformer.from_crs(crs, _LONLAT, always_xy=True))

    def to_local(self, lat_deg, lon_deg):
        """Return ``(x_m, y_m)`` of WGS84 points (scalars or arrays)."""
        x, y = self._fwd.transform(np.asarray(lon_deg, float), np.asarray(lat_deg, float))
        return x, y

    def to_geo(self, x_m, y_m):
        """Return ``(lat_deg, lon_deg)`` of local points (scalars or arrays)."""
        lon, lat = self._inv.transform(np.asarray(x_m, float), np.asarray(y_m, float))
        return lat, lon


#: decimals of a degree a mission carries (MISSION_ITEM_INT's 1e-7 degree, about 1 cm)
DEG_DECIMALS = 7


def ceil_cm(alt_m: float) -> float:
    """An altitude as the mission carries it (centimetres), rounded up: never below the planned one."""
    return math.ceil(round(float(alt_m) * 100.0, 6)) / 100.0


def mission_frame(lat0_deg: float, lon0_deg: float, lat1_deg: float, lon1_deg: float) -> LocalFrame:
    """The local frame of a mission from (lat0, lon0) to (lat1, lon1): centred midway between them.

    The ends are taken as a mission file carries them (:data:`DEG_DECIMALS`), so the planner
    (start to goal) and ``check`` (home to the mission's last position) of the same mission
    build the same frame, and read the DEM onto the same grid: what the plan was judged on
    is what the check judges.
    """
    ends = [round(float(v), DEG_DECIMALS) for v in (lat0_deg, lon0_deg, lat1_deg, lon1_deg)]
    return LocalFrame((ends[0] + ends[2]) / 2, (ends[1] + ends[3]) / 2)
