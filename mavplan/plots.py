"""Figures (matplotlib, imported only here): a mission's plan view, elevation profile and 3D
view (the paper's Figure 4), and convergence curves (its Figure 5)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .fileio import OutputSet

#: colours fixed per algorithm so figures of different terrains read alike
#: a convergence plot's infeasible stretch: a slate grey, unlike any text's antialiased grey
INFEASIBLE_COLOUR = "#7f8fa6"
COLOURS = {"mpso": "tab:red", "apso": "tab:blue", "pso": "tab:green", "ga": "tab:orange", "de": "tab:purple"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path, formats: Sequence[str], dpi: int = 110, outputs: OutputSet | None = None) -> list[Path]:
    """Write ``fig`` once per format beside ``path``, close it, and return the files.

    With ``outputs`` the files are staged there (they appear at its commit); without, they
    are written atomically now.
    """
    plt = _pyplot()
    out = []
    try:
        with OutputSet() as own:
            target = outputs if outputs is not None else own
            for ext in formats:
                p = Path(f"{path}.{ext}")  # (not with_suffix: a name with dots would lose its view's suffix)
                target.add(p, lambda f, ext=ext: fig.savefig(f, dpi=dpi, format=ext))
                out.append(p)
            own.commit()
    finally:
        plt.close(fig)
    return out


def _cost_axes(ax, title: str) -> None:
    """The axes of a convergence plot: log cost against evaluations."""
    ax.set_yscale("log")
    ax.set_xlabel("cost evaluations")
    ax.set_ylabel("best cost F (log scale)")
    ax.set_title(title)
    ax.grid(True, which="both", lw=0.3, alpha=0.5)


def best_so_far(history_evaluations: np.ndarray, history_cost: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The best cost known after each number of evaluations in ``grid`` (NaN before the first)."""
    idx = np.searchsorted(history_evaluations, grid, side="right") - 1
    best = np.minimum.accumulate(history_cost)
    return np.where(idx >= 0, best[np.clip(idx, 0, None)], np.nan)


def feasible_from(evaluations: np.ndarray, feasible: np.ndarray) -> float:
    """The evaluations after which a run's best path stays feasible (inf: it never does)."""
    feasible = np.asarray(feasible, bool)
    if not len(feasible) or not feasible[-1]:
        return np.inf
    bad = np.flatnonzero(~feasible)
    return float(evaluations[bad[-1] + 1] if len(bad) else evaluations[0])


def convergence_figure(records: Sequence, path: str | Path, title: str = "", outputs: OutputSet | None = None) -> None:
    """Best cost against evaluations: mean over the runs of each algorithm, band from best to
    worst run. The mean is dotted until every run's best path is feasible (the one rule,
    recorded per batch in each run's trace), solid after; an algorithm whose runs do not all
    get there says so in the legend."""
    plt = _pyplot()
    top = max(int(r.history_evaluations[-1]) for r in records)
    grid = np.linspace(0, top, 300)
    fig, ax = plt.subplots(figsize=(7.5, 4.5), layout="constrained")
    for algorithm in dict.fromkeys(r.algorithm for r in records):
        runs = [r for r in records if r.algorithm == algorithm]
        curves = np.array([best_so_far(r.history_evaluations, r.history_cost, grid) for r in runs])
        ok = ~np.isnan(curves).any(axis=0)
        # a seeded run in its algorithm's colour, dashed
        colour = COLOURS.get(algorithm.removesuffix("+seed"))
        style = "--" if algorithm.endswith("+seed") else "-"
        all_feasible = max(feasible_from(r.history_evaluations, r.history_feasible) for r in runs)
        mean = curves[:, ok].mean(axis=0)
        after = grid[ok] >= all_feasible
        label = f"{algorithm} (mean of {len(runs)})"
        if not after.any():
            label += ", not all feasible"
        # the infeasible stretch runs on to the feasible one's first point, so the line is unbroken
        before = ~after | np.r_[False, after[1:] & ~after[:-1]]
        ax.plot(grid[ok][before], mean[before], ":", color=colour, lw=1.4, label=None if after.any() else label)
        if after.any():
            ax.plot(grid[ok][after], mean[after], style, color=colour, lw=1.8, label=label)
        ax.fill_between(grid[ok], curves[:, ok].min(axis=0), curves[:, ok].max(axis=0), color=colour, alpha=0.15, lw=0)
    ax.plot([], [], ":", color="0.4", lw=1.4, label="dotted: some run's best path infeasible")
    _cost_axes(ax, f"{title}: best cost against evaluations (band: best to worst run)" if title else "Convergence")
    ax.legend(fontsize=8, loc="upper right")
    p = Path(path)
    _save(fig, p.with_suffix("") if p.suffix else p, (p.suffix.lstrip(".") or "png",), dpi=120, outputs=outputs)


# ----------------------------------------------------------------------------- mission figures


#: The profile samples every half cell, or this many points in all if that is fewer
MAX_PROFILE_POINTS = 50_000


def _extent_km(terrain):
    rows, cols = terrain.shape
    x0, y0, c = terrain.x0_m, terrain.y0_m, terrain.cell_m
    return [x0 / 1000, (x0 + cols * c) / 1000, (y0 - rows * c) / 1000, y0 / 1000]


#: what the figures draw in which colour: red is kept for what fails the check
ZONE_COLOUR, PATH_COLOUR, BAD_COLOUR = "#7b2cbf", "navy", "red"


@dataclass
class Drawing:
    """A checked mission as the figures draw it, from :class:`~mavplan.check.MissionCheck`'s
    own flown geometry: the points ``check`` judged, their item numbers, what failed and where.

    Distances in km in the plan, altitudes in m AMSL.
    """

    vertices: np.ndarray  # (F, 4): x, y (km), z_in, z_out
    seqs: list[int]  # the mission item at each vertex
    radii_km: list[float]  # loiter circle at each vertex (0: none)
    bad_leg: list[bool]  # leg j (vertex j to j+1) fails the check
    lows: list[tuple[float, float, float, str]]  # x, y (km), z, label: each failing leg's worst point
    climb_out: np.ndarray | None  # (2, 3): home on the ground to where NAV_TAKEOFF levels off
    climb_out_bad: bool
    zones: list[tuple[float, float, float, str]]  # x, y, radius (km), name
    problems: list[str]
    #: a simulated or flown track over the path (:func:`flown_track`), or None
    track: dict | None = None

    @classmethod
    def of(cls, check, zones_m: np.ndarray, zone_names: Sequence[str] = ()) -> Drawing:
        from .flown import climb_out_line

        f = check.flight.pts
        v = np.column_stack([f[:, 0] / 1000, f[:, 1] / 1000, f[:, 2], f[:, 3]])
        legs = check.legs
        seqs = [legs[0].start_seq, *(leg.end_seq for leg in legs)]
        lows = []
        for leg in legs:
            if not leg.clearance_ok:
                x, y = leg.lowest_at_m
                t = np.hypot(x - leg.a_m[0], y - leg.a_m[1]) / max(np.hypot(*(leg.b_m[:2] - leg.a_m[:2])), 1e-9)
                z = float(leg.a_m[2] + min(t, 1.0) * (leg.b_m[2] - leg.a_m[2]))
                lows.append((x / 1000, y / 1000, z, f"leg {leg.index}: {leg.short_clearance_m:.0f} m"))
        bad_climb = any(p.startswith("the climb-out") for p in check.problems)
        climb = climb_out_line(check.flight)  # the climb-out the check judged
        if climb is not None:
            climb[:, :2] /= 1000
        radii = np.maximum(check.flight.radius, 0.0)
        names = list(zone_names) + [""] * len(zones_m)
        zones = [(x / 1000, y / 1000, d / 2000, names[k] or f"zone {k + 1}") for k, (x, y, d) in enumerate(zones_m)]
        return cls(
            v, seqs, [r / 1000 for r in radii], [bool(leg.flags) for leg in legs], lows, climb, bad_climb,
            zones, list(check.problems),
        )  # fmt: skip

    @property
    def ok(self) -> bool:
        return not self.problems


def _geo_axes(ax, terrain) -> None:
    """Latitude and longitude on the top and right axes (the frame is local, so they are near-linear)."""
    frame = terrain.frame
    ext = _extent_km(terrain)
    xs = np.linspace(ext[0], ext[1], 50)
    ys = np.linspace(ext[2], ext[3], 50)
    _, lon = frame.to_geo(xs * 1000, np.zeros_like(xs))
    lat, _ = frame.to_geo(np.zeros_like(ys), ys * 1000)
    lon, lat = np.asarray(lon, float), np.asarray(lat, float)
    top = ax.secondary_xaxis("top", functions=(lambda x: np.interp(x, xs, lon), lambda v: np.interp(v, lon, xs)))
    right = ax.secondary_yaxis("right", functions=(lambda y: np.interp(y, ys, lat), lambda v: np.interp(v, lat, ys)))
    top.set_xlabel("longitude (deg E)", fontsize=8)
    right.set_ylabel("latitude (deg N)", fontsize=8)
    for a in (top, right):
        a.tick_params(labelsize=7)


def _vertex_labels(where: np.ndarray, min_gap: float) -> list[int]:
    """Which vertices to label so that labels keep ``min_gap`` apart (``where``: (N,) or (N, 2)
    positions), the first always, and failing ends are never dropped by the caller."""
    where = np.asarray(where, float).reshape(len(where), -1)
    keep = [0]
    for k in range(1, len(where)):
        if np.linalg.norm(where[k] - where[keep[-1]]) >= min_gap:
            keep.append(k)
    return keep


TRACK_COLOUR = "#e4007c"


def flown_track(terrain, drawing: Drawing, flown) -> dict:
    """A flown track (``flown``: a :class:`mavplan.sim.simulate.Simulation`) as the figures draw it: x, y (km)
    on the map; for the profile, each sample's distance along the planned legs (its projection on the leg
    it flies, from its active item), its altitude and the DEM's pixel under it; its lowest point."""
    track, verdict = flown.track, flown.verdict
    x, y = terrain.frame.to_local(track.lat_deg, track.lon_deg)
    x, y = np.asarray(x, float) / 1000, np.asarray(y, float) / 1000
    v = drawing.vertices
    runs = np.hypot(*np.diff(v[:, :2], axis=0).T)
    cum = np.r_[0.0, np.cumsum(runs)]
    j = np.clip(np.searchsorted(np.asarray(drawing.seqs), track.seq, side="left"), 1, len(v) - 1)
    a, b = v[j - 1, :2], v[j, :2]
    ab = b - a
    t = np.clip(((x - a[:, 0]) * ab[:, 0] + (y - a[:, 1]) * ab[:, 1]) / np.maximum((ab**2).sum(1), 1e-12), 0, 1)
    along = cum[j - 1] + t * runs[j - 1]
    if drawing.climb_out is not None:  # the climb-out is drawn before 0, home at minus its run (as the model's)
        c = drawing.climb_out
        run = float(np.hypot(*(c[1, :2] - c[0, :2])))
        taking_off = np.cumsum(track.seq > drawing.seqs[0]) == 0
        along = np.where(taking_off, np.hypot(x - c[0, 0], y - c[0, 1]) - run, along)
    low = verdict.lowest
    lowest = None
    if low is not None:
        k = int(np.argmin(np.abs(track.t_s - low.t_s)))
        lowest = (x[k], y[k], along[k], track.alt_m[k], f"flown: {low.height_m:.0f} m above the DEM")
    return {"x": x, "y": y, "along": along, "alt": track.alt_m, "ground": track.alt_m - verdict.height_m,
            "ok": verdict.ok, "lowest": lowest, "label": f"simulated track ({flown.conditions.text})"}  # fmt: skip


def plan_view(
    terrain,
    drawing: Drawing,
    path: Path,
    formats=("png",),
    title: str = "",
    outputs: OutputSet | None = None,
) -> list[Path]:
    """Hillshaded terrain with contours, labelled danger zones, the flown path with its item
    numbers and altitudes, loiter circles, the climb-out, what fails in red; scale bar,
    north arrow, km and lat/lon axes."""
    plt = _pyplot()
    from matplotlib.colors import LightSource
    from matplotlib.patches import Circle

    d = drawing
    h = np.where(terrain.known, terrain.heights_m, np.nan) if terrain.known is not None else terrain.heights_m
    lo, hi = np.nanmin(h), np.nanmax(h)
    ext = _extent_km(terrain)
    aspect = (ext[3] - ext[2]) / max(ext[1] - ext[0], 1e-9)
    fig, ax = plt.subplots(figsize=(10, min(max(8 * aspect + 1.5, 4.5), 11)), layout="constrained")
    shade = LightSource(315, 45).shade(
        np.nan_to_num(h, nan=lo), cmap=plt.cm.terrain, vert_exag=2, blend_mode="soft", vmin=lo, vmax=hi
    )
    ax.imshow(shade, extent=ext, origin="upper", interpolation="bilinear")
    rows, cols = terrain.shape
    xs = (terrain.x0_m + (np.arange(cols) + 0.5) * terrain.cell_m) / 1000
    ys = (terrain.y0_m - (np.arange(rows) + 0.5) * terrain.cell_m) / 1000
    cs = ax.contour(
        xs, ys, h, levels=np.arange(np.floor(lo / 100) * 100, hi + 100, 100), colors="k", linewidths=0.3, alpha=0.5
    )
    ax.clabel(cs, fontsize=6, fmt="%d m")
    for k, (x, y, r, name) in enumerate(d.zones):
        ax.add_patch(Circle((x, y), r, facecolor=ZONE_COLOUR, alpha=0.25, edgecolor="none", hatch="//",
                            label="danger zone" if k == 0 else None))  # fmt: skip
        ax.add_patch(Circle((x, y), r, fill=False, edgecolor=ZONE_COLOUR, lw=2))
        ax.annotate(name, (x, y), ha="center", va="center", fontsize=9, color="white", fontweight="bold",
                    bbox=dict(boxstyle="round,pad=0.15", fc=ZONE_COLOUR, ec="none", alpha=0.85))  # fmt: skip
    v = d.vertices
    for j in range(len(v) - 1):
        bad = d.bad_leg[j]
        ax.plot(v[j : j + 2, 0], v[j : j + 2, 1], "-", color=BAD_COLOUR if bad else PATH_COLOUR, lw=3 if bad else 2,
                label=None, zorder=3)  # fmt: skip
    ax.plot([], [], "-", color=PATH_COLOUR, lw=2, label="flown path (as check judges it)")
    for k, r in enumerate(d.radii_km):
        if r > 0:
            ax.add_patch(Circle((v[k, 0], v[k, 1]), r, fill=False, edgecolor=PATH_COLOUR, lw=1.2, ls="-", zorder=3))
    if d.climb_out is not None:
        c = d.climb_out
        ax.plot(c[:, 0], c[:, 1], "--", color=BAD_COLOUR if d.climb_out_bad else "k", lw=2, zorder=4,
                label="climb-out (NAV_TAKEOFF)")  # fmt: skip
    ax.plot(v[:, 0], v[:, 1], "o", color="white", mec=PATH_COLOUR, ms=6, zorder=4)
    for k in _vertex_labels(v[:, :2], (ext[1] - ext[0]) / 14):
        ax.annotate(f"{d.seqs[k]}: {v[k, 3]:.0f} m", (v[k, 0], v[k, 1]), xytext=(5, 5), textcoords="offset points",
                    fontsize=7, color=PATH_COLOUR, zorder=5)  # fmt: skip
    for x, y, _z, text in d.lows:
        ax.plot(x, y, "X", color=BAD_COLOUR, ms=11, mec="white", zorder=6)
        ax.annotate(text, (x, y), xytext=(6, -12), textcoords="offset points", fontsize=8, color=BAD_COLOUR,
                    fontweight="bold", zorder=6)  # fmt: skip
    if d.lows:
        ax.plot([], [], "X", color=BAD_COLOUR, ms=9, label="below the clearance (check)")
    if any(d.bad_leg):
        ax.plot([], [], "-", color=BAD_COLOUR, lw=3, label="leg that fails the check")
    if d.track is not None:
        tr = d.track
        ax.plot(tr["x"], tr["y"], "-", color=TRACK_COLOUR, lw=1.0, zorder=5, label=tr["label"])
        if tr["lowest"] is not None:
            lx, ly, _, _, text = tr["lowest"]
            ax.plot(lx, ly, "v", color=TRACK_COLOUR if tr["ok"] else BAD_COLOUR, ms=9, mec="white", zorder=6,
                    label=text)  # fmt: skip
    ax.set_xlim(ext[0], ext[1])
    ax.set_ylim(ext[2], ext[3])
    ax.set_aspect("equal")
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    _geo_axes(ax, terrain)
    width = ext[1] - ext[0]
    bar = [b for b in (0.5, 1, 2, 5, 10, 20) if b <= width / 4][-1] if width > 2 else 0.5
    x0, y0 = ext[0] + 0.05 * width, ext[2] + 0.05 * (ext[3] - ext[2])
    ax.plot([x0, x0 + bar], [y0, y0], color="k", lw=4, solid_capstyle="butt")
    ax.text(x0 + bar / 2, y0 + 0.02 * (ext[3] - ext[2]), f"{bar:g} km", ha="center", va="bottom", fontsize=9)
    ax.annotate("N", xy=(0.95, 0.95), xytext=(0.95, 0.85), xycoords="axes fraction", ha="center", fontsize=12,
                fontweight="bold", arrowprops=dict(arrowstyle="-|>", color="k", lw=1.5))  # fmt: skip
    sm = plt.cm.ScalarMappable(cmap=plt.cm.terrain, norm=plt.Normalize(lo, hi))
    fig.colorbar(sm, ax=ax, shrink=0.6, label="terrain (m AMSL)", location="left")
    # the legend outside the map: it hides nothing
    ax.legend(loc="upper left", bbox_to_anchor=(1.12, 1.0), fontsize=8, borderaxespad=0)
    verdict = "passes the check" if d.ok else f"FAILS the check ({len(d.problems)} problems, in red)"
    ax.set_title(f"{title or 'Plan view'}: {verdict}", color="k" if d.ok else BAD_COLOUR)
    return _save(fig, path, formats, outputs=outputs)


def _along(d: Drawing, terrain):
    """Samples along the flown legs (every half cell, within reason): distance (km), x, y, z, leg."""
    v = d.vertices
    runs = np.hypot(*np.diff(v[:, :2], axis=0).T) * 1000
    step = max(terrain.cell_m / 2, float(runs.sum()) / MAX_PROFILE_POINTS)
    dist, pts, leg = [], [], []
    s0 = 0.0
    for j, run in enumerate(runs):
        n = max(int(run / step), 2)
        t = np.linspace(0, 1, n)
        a = np.array([v[j, 0] * 1000, v[j, 1] * 1000, v[j, 3]])
        b = np.array([v[j + 1, 0] * 1000, v[j + 1, 1] * 1000, v[j + 1, 2]])
        pts.append(a + t[:, None] * (b - a))
        dist.append((s0 + t * run) / 1000)
        leg.append(np.full(n, j))
        s0 += run
    return np.concatenate(dist), np.vstack(pts), np.concatenate(leg), np.r_[0.0, np.cumsum(runs)] / 1000


def profile(
    terrain,
    drawing: Drawing,
    zones_m: np.ndarray,
    clearance_m: float,
    path: Path,
    formats=("png",),
    title: str = "",
    outputs: OutputSet | None = None,
) -> list[Path]:
    """Flight altitude and terrain along the flown legs, the clearance band, the climb-out,
    zone crossings shaded, item numbers, what fails in red."""
    plt = _pyplot()
    d = drawing
    dist, pts, leg, at = _along(d, terrain)
    inside = np.zeros(len(pts), bool)
    for x, y, dd in zones_m:
        inside |= np.hypot(pts[:, 0] - x, pts[:, 1] - y) < dd / 2
    ground = terrain.highest_near(pts[:, 0], pts[:, 1])
    fig, ax = plt.subplots(figsize=(11, 4.4), layout="constrained")
    base = float(min(ground.min(), pts[:, 2].min())) - 20
    ax.fill_between(dist, base, ground, color="saddlebrown", alpha=0.5, lw=0, label="terrain (highest nearby cell)")
    ax.fill_between(dist, ground, ground + clearance_m, color="orange", alpha=0.3, lw=0,
                    label=f"clearance band ({clearance_m:g} m)")  # fmt: skip
    for j in range(len(d.vertices) - 1):
        sel = leg == j
        bad = d.bad_leg[j]
        ax.plot(dist[sel], pts[sel, 2], color=BAD_COLOUR if bad else PATH_COLOUR, lw=2.6 if bad else 1.8)
    ax.plot([], [], color=PATH_COLOUR, lw=1.8, label="flight altitude")
    if any(d.bad_leg):
        ax.plot([], [], color=BAD_COLOUR, lw=2.6, label="leg that fails the check")
    if d.climb_out is not None:  # from home on the ground, along the first leg
        from .flightpath import TAKEOFF_SURFACE

        c = d.climb_out
        run = float(np.hypot(*(c[1, :2] - c[0, :2])))
        # the ground under it, and the take-off surface it is judged against (:func:`flightpath.climb_out_of`)
        u = np.linspace(0.0, 1.0, max(int(run * 1000 / (terrain.cell_m / 2)), 2))
        under = terrain.highest_near(*(c[0, :2, None] + (c[1, :2, None] - c[0, :2, None]) * u) * 1000)
        x = -run + u * run
        ax.fill_between(x, base, under, color="saddlebrown", alpha=0.5, lw=0)
        surface = under + np.minimum(TAKEOFF_SURFACE * u * run * 1000, clearance_m)
        ax.plot(
            x,
            surface,
            ":",
            color="darkorange",
            lw=1.4,
            label=f"take-off surface ({100 * TAKEOFF_SURFACE:g} % of the distance, up to {clearance_m:g} m)",
        )
        ax.plot([-run, 0.0], [c[0, 2], c[1, 2]], "--", color=BAD_COLOUR if d.climb_out_bad else "k", lw=1.8,
                label="climb-out from home")  # fmt: skip
    edges = np.flatnonzero(np.diff(np.r_[0, inside.astype(int), 0]))
    for k, (i0, i1) in enumerate(zip(edges[::2], edges[1::2])):
        ax.axvspan(dist[i0], dist[min(i1, len(dist) - 1)], color=ZONE_COLOUR, alpha=0.2, lw=0,
                   label="inside a danger zone" if k == 0 else None)  # fmt: skip
    for x, y, z, text in d.lows:  # where along the path: the nearest sample to the worst point
        i = int(np.argmin(np.hypot(pts[:, 0] / 1000 - x, pts[:, 1] / 1000 - y)))
        ax.plot(dist[i], z, "X", color=BAD_COLOUR, ms=10, mec="white", zorder=5)
        ax.annotate(text, (dist[i], z), xytext=(5, 8), textcoords="offset points", color=BAD_COLOUR, fontsize=8,
                    fontweight="bold")  # fmt: skip
    if d.track is not None:
        tr = d.track
        order = np.argsort(tr["along"], kind="stable")
        ax.plot(tr["along"], tr["alt"], "-", color=TRACK_COLOUR, lw=0.9, label=tr["label"])
        ax.plot(tr["along"][order], tr["ground"][order], ",", color="0.2", alpha=0.5,
                label="the DEM's pixel under the track")  # fmt: skip
        if tr["lowest"] is not None:
            _, _, la, lz, text = tr["lowest"]
            ax.plot(la, lz, "v", color=TRACK_COLOUR if tr["ok"] else BAD_COLOUR, ms=9, mec="white", zorder=6,
                    label=text)  # fmt: skip
    for k in _vertex_labels(at, at[-1] / 45):
        ax.axvline(at[k], color="0.4", lw=0.5, ls=":")
        ax.text(at[k], 1.01, str(d.seqs[k]), transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=7)
    left = -float(np.hypot(*(d.climb_out[1, :2] - d.climb_out[0, :2]))) if d.climb_out is not None else 0.0
    ax.set_xlim(left, dist[-1])
    ax.set_xlabel("distance along the flown path (km; the climb-out before 0)")
    ax.set_ylabel("altitude (m AMSL)")
    verdict = "passes the check" if d.ok else "FAILS the check (in red)"
    ax.set_title(f"{title or 'Elevation profile'}: {verdict}; mission item numbers above", pad=14,
                 color="k" if d.ok else BAD_COLOUR)  # fmt: skip
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0)
    ax.grid(True, lw=0.3, alpha=0.5)
    return _save(fig, path, formats, outputs=outputs)


def view_3d(
    terrain,
    drawing: Drawing,
    path: Path,
    formats=("png",),
    title: str = "",
    outputs: OutputSet | None = None,
) -> list[Path]:
    """The terrain surface with the flown path, item numbers, labelled danger cylinders and
    what fails in red (the paper's Figure 4)."""
    plt = _pyplot()
    d = drawing
    rows, cols = terrain.shape
    step = max(1, int(max(rows, cols) / 100))
    h = terrain.heights_m[::step, ::step]
    if terrain.known is not None:
        h = np.where(terrain.known[::step, ::step], h, np.nan)
    xs = (terrain.x0_m + (np.arange(0, cols, step) + 0.5) * terrain.cell_m) / 1000
    ys = (terrain.y0_m - (np.arange(0, rows, step) + 0.5) * terrain.cell_m) / 1000
    xx, yy = np.meshgrid(xs, ys)
    fig = plt.figure(figsize=(11, 7.5), layout="constrained")
    # computed_zorder off: drawn in order, so the path and zones stay visible over the surface
    ax = fig.add_subplot(projection="3d", computed_zorder=False)
    ax.plot_surface(xx, yy, h, cmap="terrain", linewidth=0, antialiased=False, alpha=0.85, rstride=1, cstride=1)
    v = d.vertices
    top = float(max(np.nanmax(h), v[:, 2:].max())) + 100
    for x, y, r, name in d.zones:
        ang = np.linspace(0, 2 * np.pi, 40)
        a, zz = np.meshgrid(ang, np.linspace(float(np.nanmin(h)), top, 2))
        ax.plot_surface(x + r * np.cos(a), y + r * np.sin(a), zz, color=ZONE_COLOUR, alpha=0.2, linewidth=0)
        ax.text(x, y, top, name, color=ZONE_COLOUR, fontsize=8, ha="center")
    for j in range(len(v) - 1):
        bad = d.bad_leg[j]
        ax.plot(v[j : j + 2, 0], v[j : j + 2, 1], [v[j, 3], v[j + 1, 2]], color=BAD_COLOUR if bad else PATH_COLOUR,
                lw=3 if bad else 2.2)  # fmt: skip
    ax.plot([], [], color=PATH_COLOUR, lw=2.2, label="flown path")
    if any(d.bad_leg):
        ax.plot([], [], color=BAD_COLOUR, lw=3, label="leg that fails the check")
    if d.climb_out is not None:
        c = d.climb_out
        ax.plot(c[:, 0], c[:, 1], c[:, 2], "--", color=BAD_COLOUR if d.climb_out_bad else "k", lw=2, label="climb-out")
    ax.scatter(v[:, 0], v[:, 1], v[:, 2], color="white", edgecolor="k", s=20, depthshade=False, label="waypoints")
    for k in _vertex_labels(v[:, :2], float(np.ptp(xs)) / 12):
        ax.text(v[k, 0], v[k, 1], v[k, 2] + 30, str(d.seqs[k]), fontsize=7, color=PATH_COLOUR)
    for x, y, z, text in d.lows:
        ax.scatter([x], [y], [z], color=BAD_COLOUR, marker="X", s=80, depthshade=False)
        ax.text(x, y, z + 60, text, color=BAD_COLOUR, fontsize=8, fontweight="bold")
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    ax.set_zlabel("altitude (m AMSL)")
    width, depth = float(np.ptp(xs)), float(np.ptp(ys))
    ax.set_box_aspect((width, depth, 0.35 * max(width, depth)))
    ax.view_init(elev=35, azim=-60)
    verdict = "passes the check" if d.ok else "FAILS the check (in red)"
    ax.set_title(f"{title or '3D view'}: {verdict}", color="k" if d.ok else BAD_COLOUR)
    ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path, formats, outputs=outputs)


def run_convergence(
    trace,
    path: Path,
    formats=("png",),
    title: str = "",
    outputs: OutputSet | None = None,
) -> list[Path]:
    """Best cost of one run against evaluations (the paper's Figure 5 for a single plan), from
    its :class:`~mavplan.solve.Trace`: slate grey where the best path so far is infeasible, red
    where it is feasible."""
    plt = _pyplot()
    evaluations, cost, feasible = trace.arrays()
    fig, ax = plt.subplots(figsize=(7, 4), layout="constrained")
    # the whole run in slate grey, then its feasible stretch over it in red (NaN leaves a gap in a step)
    if not feasible.all():
        ax.step(evaluations, cost, where="post", color=INFEASIBLE_COLOUR, lw=1.8, label="best path infeasible")
    if feasible.any():
        ax.step(evaluations, np.where(feasible, cost, np.nan), where="post", color="tab:red", lw=1.8,
                label="best path feasible")  # fmt: skip
    _cost_axes(ax, title or "Convergence")
    if feasible.any():
        first = evaluations[int(np.argmax(feasible))]
        ax.axvline(first, color="tab:red", ls=":", lw=0.8)
    ax.legend(fontsize=8, loc="upper right")
    return _save(fig, path, formats, outputs=outputs)


def mission_figures(
    terrain,
    check,
    zones_m: np.ndarray,
    clearance_m: float,
    out_dir: str | Path,
    name: str = "mission",
    trace=None,
    formats=("png",),
    outputs: OutputSet | None = None,
    zone_names: Sequence[str] = (),
    flown=None,
) -> list[Path]:
    """All figures of a checked mission (``check``: its :class:`~mavplan.check.MissionCheck`)
    into ``out_dir``: plan view, profile, 3D view and (given a run) convergence. ``flown`` (a
    :class:`mavplan.sim.simulate.Simulation`): its track is drawn over the plan view and the profile.

    With ``outputs`` the files are staged there and appear at its commit (the folder too, if
    it has to be made); without, they are written now, all or none.
    """
    out_dir = Path(out_dir)
    d = Drawing.of(check, zones_m, zone_names)
    if flown is not None:
        d.track = flown_track(terrain, d, flown)
    with OutputSet() as own:
        out = outputs if outputs is not None else own
        files = plan_view(terrain, d, out_dir / f"{name}_plan", formats, f"{name}: plan view", out)
        files += profile(
            terrain, d, zones_m, clearance_m, out_dir / f"{name}_profile", formats, f"{name}: profile", out
        )
        files += view_3d(terrain, d, out_dir / f"{name}_3d", formats, f"{name}: 3D view", out)
        if trace is not None and trace.evaluations:
            files += run_convergence(trace, out_dir / f"{name}_convergence", formats, f"{name}: convergence", out)
        own.commit()
    return files
