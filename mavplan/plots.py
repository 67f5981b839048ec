"""Figures (matplotlib, imported only here): a mission's plan view, elevation profile and 3D
view (the paper's Figure 4), and convergence curves (its Figure 5)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .cost import PENALTY
from .fileio import OutputSet

#: colours fixed per algorithm so figures of different terrains read alike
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
                p = Path(path).with_suffix(f".{ext}")
                target.add(p, lambda f, ext=ext: fig.savefig(f, dpi=dpi, format=ext))
                out.append(p)
            own.commit()
    finally:
        plt.close(fig)
    return out


def _cost_axes(ax, x0: float, title: str) -> None:
    """The axes of a convergence plot: log cost against evaluations, the penalty's line."""
    ax.axhline(PENALTY, color="0.3", ls="--", lw=0.8)
    ax.text(x0, PENALTY, "a penalty (infeasible) adds 3", va="bottom", ha="left", fontsize=8, color="0.3")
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


def convergence_figure(records: Sequence, path: str | Path, title: str = "", outputs: OutputSet | None = None) -> None:
    """Best cost against evaluations: mean over the runs of each algorithm, band from best to worst run."""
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
        label = f"{algorithm} (mean of {len(runs)})"
        ax.plot(grid[ok], curves[:, ok].mean(axis=0), style, color=colour, lw=1.8, label=label)
        ax.fill_between(grid[ok], curves[:, ok].min(axis=0), curves[:, ok].max(axis=0), color=colour, alpha=0.15, lw=0)
    _cost_axes(
        ax, grid[0], f"{title}: best cost against evaluations (band: best to worst run)" if title else "Convergence"
    )
    ax.legend(fontsize=8, loc="upper right")
    _save(fig, Path(path), (Path(path).suffix.lstrip(".") or "png",), dpi=120, outputs=outputs)


# ----------------------------------------------------------------------------- mission figures


#: The profile samples every half cell, or this many points in all if that is fewer
MAX_PROFILE_POINTS = 50_000
#: At most this many waypoint labels in a figure (a 65535-item mission would take hours to draw)
MAX_LABELS = 60


def _label_step(n: int) -> int:
    """Label every k-th waypoint so that at most :data:`MAX_LABELS` are drawn."""
    return max(1, -(-n // MAX_LABELS))


def _extent_km(terrain):
    rows, cols = terrain.shape
    x0, y0, c = terrain.x0_m, terrain.y0_m, terrain.cell_m
    return [x0 / 1000, (x0 + cols * c) / 1000, (y0 - rows * c) / 1000, y0 / 1000]


def plan_view(
    terrain,
    path_m: np.ndarray,
    zones_m: np.ndarray,
    path: Path,
    formats=("png", "svg"),
    title: str = "",
    outputs: OutputSet | None = None,
) -> list[Path]:
    """Hillshaded terrain with contours, danger zones, the path and numbered waypoints, scale bar, north arrow."""
    plt = _pyplot()
    from matplotlib.colors import LightSource

    h = np.where(terrain.known, terrain.heights_m, np.nan) if terrain.known is not None else terrain.heights_m
    lo, hi = np.nanmin(h), np.nanmax(h)
    ext = _extent_km(terrain)
    aspect = (ext[3] - ext[2]) / max(ext[1] - ext[0], 1e-9)
    fig, ax = plt.subplots(figsize=(9, min(max(9 * aspect * 0.85 + 1.2, 4), 11)), layout="constrained")
    shade = LightSource(315, 45).shade(
        np.nan_to_num(h, nan=lo), cmap=plt.cm.terrain, vert_exag=2, blend_mode="soft", vmin=lo, vmax=hi
    )
    ext = _extent_km(terrain)
    ax.imshow(shade, extent=ext, origin="upper", interpolation="bilinear")
    rows, cols = terrain.shape
    xs = (terrain.x0_m + (np.arange(cols) + 0.5) * terrain.cell_m) / 1000
    ys = (terrain.y0_m - (np.arange(rows) + 0.5) * terrain.cell_m) / 1000
    cs = ax.contour(
        xs, ys, h, levels=np.arange(np.floor(lo / 100) * 100, hi + 100, 100), colors="k", linewidths=0.3, alpha=0.6
    )
    ax.clabel(cs, fontsize=6, fmt="%d m")
    from matplotlib.patches import Circle

    for k, (x, y, d) in enumerate(zones_m):
        ax.add_patch(
            Circle(
                (x / 1000, y / 1000),
                d / 2000,
                facecolor="red",
                alpha=0.25,
                edgecolor="darkred",
                lw=1.2,
                label="danger zone" if k == 0 else None,
            )
        )
    ax.plot(path_m[:, 0] / 1000, path_m[:, 1] / 1000, "-", color="navy", lw=2, label="path")
    ax.plot(path_m[:, 0] / 1000, path_m[:, 1] / 1000, "o", color="white", mec="navy", ms=7)
    every = _label_step(len(path_m))
    for k, (x, y, _z) in enumerate(path_m):
        if k % every and k != len(path_m) - 1:
            continue
        label = "S" if k == 0 else "G" if k == len(path_m) - 1 else str(k)
        ax.annotate(
            label,
            (x / 1000, y / 1000),
            xytext=(6, 6),
            textcoords="offset points",
            fontsize=9,
            fontweight="bold",
            color="navy",
        )
    ax.set_xlim(ext[0], ext[1])
    ax.set_ylim(ext[2], ext[3])
    ax.set_aspect("equal")
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    # scale bar (a round length near a fifth of the width) and north arrow, bottom left / top right
    width = ext[1] - ext[0]
    bar = [b for b in (0.5, 1, 2, 5, 10, 20) if b <= width / 4][-1] if width > 2 else 0.5
    x0, y0 = ext[0] + 0.05 * width, ext[2] + 0.05 * (ext[3] - ext[2])
    ax.plot([x0, x0 + bar], [y0, y0], color="k", lw=4, solid_capstyle="butt")
    ax.text(x0 + bar / 2, y0 + 0.02 * (ext[3] - ext[2]), f"{bar:g} km", ha="center", va="bottom", fontsize=9)
    # the north arrow in the top corner farther from the path
    fx = (path_m[:, 0] / 1000 - ext[0]) / (ext[1] - ext[0])
    fy = (path_m[:, 1] / 1000 - ext[2]) / (ext[3] - ext[2])
    corner = max((0.05, 0.95), key=lambda cx: np.min(np.hypot(fx - cx, fy - 0.9)))
    ax.annotate(
        "N",
        xy=(corner, 0.95),
        xytext=(corner, 0.85),
        xycoords="axes fraction",
        ha="center",
        fontsize=12,
        fontweight="bold",
        arrowprops=dict(arrowstyle="-|>", color="k", lw=1.5),
    )
    sm = plt.cm.ScalarMappable(cmap=plt.cm.terrain, norm=plt.Normalize(lo, hi))
    fig.colorbar(sm, ax=ax, shrink=0.7, label="terrain (m AMSL)")
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title or "Plan view")
    return _save(fig, path, formats, outputs=outputs)


def profile(
    terrain,
    path_m: np.ndarray,
    zones_m: np.ndarray,
    clearance_m: float,
    path: Path,
    formats=("png", "svg"),
    title: str = "",
    outputs: OutputSet | None = None,
) -> list[Path]:
    """Flight altitude and terrain along the path, the clearance band, zone crossings shaded."""
    plt = _pyplot()
    pts, dist, inside = [], [], []
    s0 = 0.0
    total = float(np.hypot(*np.diff(path_m[:, :2], axis=0).T).sum())
    step = max(terrain.cell_m / 2, total / MAX_PROFILE_POINTS)  # every half cell, within reason
    for a, b in zip(path_m[:-1], path_m[1:]):
        run = float(np.hypot(*(b[:2] - a[:2])))
        n = max(int(run / step), 2)
        t = np.linspace(0, 1, n)
        seg = a + t[:, None] * (b - a)
        pts.append(seg)
        dist.append(s0 + t * run)
        if len(zones_m):
            d = np.hypot(seg[:, None, 0] - zones_m[None, :, 0], seg[:, None, 1] - zones_m[None, :, 1])
            inside.append((d < zones_m[None, :, 2] / 2).any(axis=1))
        else:
            inside.append(np.zeros(n, bool))
        s0 += run
    pts, dist, inside = np.vstack(pts), np.concatenate(dist) / 1000, np.concatenate(inside)
    ground = terrain.highest_near(pts[:, 0], pts[:, 1])
    fig, ax = plt.subplots(figsize=(10, 4.2), layout="constrained")
    ax.fill_between(
        dist,
        np.minimum(ground.min(), pts[:, 2].min()) - 20,
        ground,
        color="saddlebrown",
        alpha=0.5,
        lw=0,
        label="terrain (highest nearby cell)",
    )
    ax.fill_between(
        dist, ground, ground + clearance_m, color="orange", alpha=0.3, lw=0, label=f"clearance band ({clearance_m:g} m)"
    )
    ax.plot(dist, pts[:, 2], color="navy", lw=2, label="flight altitude")
    edges = np.flatnonzero(np.diff(np.r_[0, inside.astype(int), 0]))
    for k, (i0, i1) in enumerate(zip(edges[::2], edges[1::2])):
        ax.axvspan(
            dist[i0],
            dist[min(i1, len(dist) - 1)],
            color="red",
            alpha=0.15,
            lw=0,
            label="inside a danger zone" if k == 0 else None,
        )
    legs = np.cumsum([0] + [float(np.hypot(*(b[:2] - a[:2]))) for a, b in zip(path_m[:-1], path_m[1:])]) / 1000
    every = _label_step(len(legs))
    for k, x in enumerate(legs):
        if k % every and k != len(legs) - 1:
            continue
        ax.axvline(x, color="0.4", lw=0.6, ls=":")
        ax.text(
            x,
            1.01,
            "S" if k == 0 else "G" if k == len(legs) - 1 else str(k),
            transform=ax.get_xaxis_transform(),
            ha="center",
            va="bottom",
            fontsize=8,
        )
    ax.set_xlim(0, dist[-1])
    ax.set_xlabel("distance along the path (km)")
    ax.set_ylabel("altitude (m AMSL)")
    ax.set_title(title or "Elevation profile", pad=14)
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(True, lw=0.3, alpha=0.5)
    return _save(fig, path, formats, outputs=outputs)


def view_3d(
    terrain,
    path_m: np.ndarray,
    zones_m: np.ndarray,
    path: Path,
    formats=("png", "svg"),
    title: str = "",
    outputs: OutputSet | None = None,
) -> list[Path]:
    """The terrain surface with the path, waypoints and danger cylinders (the paper's Figure 4)."""
    plt = _pyplot()

    rows, cols = terrain.shape
    step = max(1, int(max(rows, cols) / 120))
    h = terrain.heights_m[::step, ::step]
    if terrain.known is not None:
        h = np.where(terrain.known[::step, ::step], h, np.nan)
    xs = (terrain.x0_m + (np.arange(0, cols, step) + 0.5) * terrain.cell_m) / 1000
    ys = (terrain.y0_m - (np.arange(0, rows, step) + 0.5) * terrain.cell_m) / 1000
    xx, yy = np.meshgrid(xs, ys)
    fig = plt.figure(figsize=(10, 7), layout="constrained")
    # computed_zorder off: drawn in order, so the path and zones stay visible over the surface
    ax = fig.add_subplot(projection="3d", computed_zorder=False)
    ax.plot_surface(xx, yy, h, cmap="terrain", linewidth=0, antialiased=False, alpha=0.85, rstride=1, cstride=1)
    top = float(max(np.nanmax(h), path_m[:, 2].max())) + 100
    for x, y, d in zones_m:
        ang = np.linspace(0, 2 * np.pi, 40)
        z = np.linspace(float(np.nanmin(h)), top, 2)
        a, zz = np.meshgrid(ang, z)
        ax.plot_surface(
            x / 1000 + d / 2000 * np.cos(a), y / 1000 + d / 2000 * np.sin(a), zz, color="red", alpha=0.2, linewidth=0
        )
    ax.plot(path_m[:, 0] / 1000, path_m[:, 1] / 1000, path_m[:, 2], color="navy", lw=2.5, label="path")
    ax.scatter(
        path_m[:, 0] / 1000,
        path_m[:, 1] / 1000,
        path_m[:, 2],
        color="white",
        edgecolor="k",
        s=30,
        depthshade=False,
        label="waypoints",
    )
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    ax.set_zlabel("altitude (m AMSL)")
    width, depth = float(np.ptp(xs)), float(np.ptp(ys))
    ax.set_box_aspect((width, depth, 0.35 * max(width, depth)))
    ax.view_init(elev=35, azim=-60)
    ax.set_title(title or "3D view")
    ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path, formats, outputs=outputs)


def run_convergence(
    history_evaluations: np.ndarray,
    history_cost: np.ndarray,
    path: Path,
    formats=("png", "svg"),
    title: str = "",
    outputs: OutputSet | None = None,
) -> list[Path]:
    """Best cost of one run against evaluations (the paper's Figure 5 for a single plan)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4), layout="constrained")
    ax.step(history_evaluations, np.minimum.accumulate(history_cost), where="post", color="tab:red", lw=1.8)
    _cost_axes(ax, history_evaluations[0], title or "Convergence")
    return _save(fig, path, formats, outputs=outputs)


def mission_figures(
    terrain,
    path_m: np.ndarray,
    zones_m: np.ndarray,
    clearance_m: float,
    out_dir: str | Path,
    name: str = "mission",
    history=None,
    formats=("png", "svg"),
    outputs: OutputSet | None = None,
) -> list[Path]:
    """All figures of a mission into ``out_dir``: plan view, profile, 3D view and (given a run) convergence.

    With ``outputs`` the files are staged there and appear at its commit (the folder too, if
    it has to be made); without, they are written now, all or none.
    """
    out_dir = Path(out_dir)
    with OutputSet() as own:
        out = outputs if outputs is not None else own
        files = plan_view(terrain, path_m, zones_m, out_dir / f"{name}_plan", formats, f"{name}: plan view", out)
        files += profile(
            terrain,
            path_m,
            zones_m,
            clearance_m,
            out_dir / f"{name}_profile",
            formats,
            f"{name}: elevation profile",
            out,
        )
        files += view_3d(terrain, path_m, zones_m, out_dir / f"{name}_3d", formats, f"{name}: 3D view", out)
        if history is not None:
            files += run_convergence(*history, out_dir / f"{name}_convergence", formats, f"{name}: convergence", out)
        own.commit()
    return files
