"""MIL-F-8785C turbulence (the Dryden spectra) at the height above the ground, as gusts for JSBSim.

JSBSim's own Milspec model takes its height functions at the altitude above sea level
(``FGWinds::Run`` calls ``Turbulence(in.AltitudeASL)``). Over the 1,000-1,500 m plateaus of the
shipped terrain a UAV 100 m above the ground then flies the spec's medium/high-altitude
turbulence (scale 1,750 ft, "light" 2.1 m/s) in place of its low-altitude one (scale = height,
0.77 m/s): measured, 30 s downdrafts of 5-7 m/s that no spec level gives 100 m up. So the
simulator makes the turbulence itself, at the height above the DEM under the aircraft, and hands
it to JSBSim as its gust (``atmosphere/gust-*-fps``): the translational components u, v, w.

The spec (MIL-F-8785C 3.7.2, as MIL-HDBK-1797 restates it), heights in feet:

* below 1,000 ft: ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2``; ``sigma_w = 0.1 W20``
  (the wind at 20 ft: 15, 30, 45 kt for light, moderate, severe),
  ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``; u along the mean wind, w vertical;
* above 2,000 ft: ``L = 1,750 ft``, every sigma from the probability-of-exceedance curves
  (Figure 7: 10^-2, 10^-3 and 10^-5 for light, moderate and severe);
* between, both interpolated in the height.

Each component is the first-order (Gauss-Markov) form of its Dryden spectrum, stepped exactly:
``x' = a x + sigma sqrt(1 - a^2) n``, ``a = exp(-dt / tau)``, with ``tau = L_u / V`` for u and
``L / (2 V)`` for v and w (the spectra's half-power points), ``n`` standard normal draws from the
seed's generator: the same seed gives the same air.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError

FT_M = 0.3048
#: MIL-F-8785C Figure 7: the turbulence intensity (ft/s) above 2,000 ft by altitude (ft), for the
#: probabilities of exceedance the levels name
POE_ALT_FT = (500.0, 1750.0, 3750.0, 7500.0, 15000.0, 25000.0, 35000.0, 45000.0, 55000.0, 65000.0, 75000.0,
              80000.0)  # fmt: skip
POE_SIGMA_FTPS = {
    "light": (6.6, 6.9, 7.4, 6.7, 4.6, 2.7, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0),  # 10^-2
    "moderate": (8.6, 9.6, 10.6, 10.1, 8.0, 6.6, 5.0, 4.2, 2.7, 0.0, 0.0, 0.0),  # 10^-3
    "severe": (15.6, 17.6, 23.0, 23.6, 22.1, 20.0, 16.0, 15.1, 12.1, 7.9, 6.2, 5.1),  # 10^-5
}
#: the wind at 20 ft that sets the low-altitude intensity, knots
W20_KT = {"light": 15.0, "moderate": 30.0, "severe": 45.0}
KT_FTPS = 1852.0 / 3600.0 / FT_M


def scales(level: str, h_agl_m: float) -> tuple[float, float, float, float]:
    """``(L_u, L_w, sigma_u, sigma_w)`` in metres and m/s at ``h_agl_m`` above the ground (u and v share
    theirs); heights under 10 ft are taken at 10 ft, as the spec's functions are."""
    h = max(h_agl_m / FT_M, 10.0)
    low_w = 0.1 * W20_KT[level] * KT_FTPS
    high = float(np.interp(h, POE_ALT_FT, POE_SIGMA_FTPS[level]))
    if h <= 1000.0:
        k = 0.177 + 0.000823 * h
        l_u, l_w, s_u, s_w = h / k**1.2, h, low_w / k**0.4, low_w
    elif h <= 2000.0:
        f = (h - 1000.0) / 1000.0
        k = 0.177 + 0.000823 * 1000.0
        l_u = 1000.0 / k**1.2 + f * (1750.0 - 1000.0 / k**1.2)
        l_w = 1000.0 + f * 750.0
        s_u = low_w / k**0.4 + f * (high - low_w / k**0.4)
        s_w = low_w + f * (high - low_w)
    else:
        l_u = l_w = 1750.0
        s_u = s_w = high
    return l_u * FT_M, l_w * FT_M, s_u * FT_M, s_w * FT_M


class Dryden:
    """The turbulence of one flight: :meth:`step` gives the gust (north, east, down, m/s) for the next
    ``dt_s`` at the height above the ground and the true airspeed there."""

    #: normal draws made at a time (the per-step cost is the simulator's; the draws are the seed's all the same)
    BLOCK = 4096
    #: the filters are recomputed when the height or the airspeed has moved this much (m, m/s) since
    HEIGHT_STEP_M, SPEED_STEP_MPS = 0.5, 0.1

    def __init__(self, level: str, seed: int, dt_s: float, wind_from_deg: float = 0.0) -> None:
        if level not in W20_KT:
            raise InputError(f"--turbulence must be light, moderate or severe, got {level!r}")
        self.level = level
        self.dt_s = float(dt_s)
        self._rng = np.random.default_rng(seed)
        self._draws: list[float] = []
        self._x = [0.0, 0.0, 0.0]  # u (along the mean wind, downwind), v (to its right), w (down)
        a = math.radians(wind_from_deg + 180.0)  # the direction the mean wind blows towards
        self._along = (math.cos(a), math.sin(a))
        self._at = (math.nan, math.nan)
        self._filters: tuple[tuple[float, float], ...] = ()

    def _filters_at(self, h_agl_m: float, tas_mps: float) -> tuple[tuple[float, float], ...]:
        """Each component's ``(a, sigma sqrt(1 - a^2))`` at this height and airspeed."""
        h, v = self._at
        if abs(h_agl_m - h) < self.HEIGHT_STEP_M and abs(tas_mps - v) < self.SPEED_STEP_MPS:
            return self._filters
        l_u, l_w, s_u, s_w = scales(self.level, h_agl_m)
        v = max(tas_mps, 1.0)
        out = []
        for tau, sigma in ((l_u / v, s_u), (l_u / (2.0 * v), s_u), (l_w / (2.0 * v), s_w)):
            a = math.exp(-self.dt_s / tau)
            out.append((a, sigma * math.sqrt(1.0 - a * a)))
        self._at, self._filters = (h_agl_m, tas_mps), tuple(out)
        return self._filters

    def step(self, h_agl_m: float, tas_mps: float) -> tuple[float, float, float]:
        if len(self._draws) < 3:
            self._draws = self._rng.standard_normal(3 * self.BLOCK).tolist()[::-1]
        x, draws = self._x, self._draws
        for k, (a, b) in enumerate(self._filters_at(h_agl_m, tas_mps)):
            x[k] = a * x[k] + b * draws.pop()
        u, v_right, down = x
        cn, ce = self._along
        return u * cn - v_right * ce, u * ce + v_right * cn, down
