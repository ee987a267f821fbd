"""PNG maps of per-cell fields: the whole mesh in 2D; in 3D a planar section (each tetrahedron's exact
intersection polygon with the plane, coloured by its cell's value), by default at mid-height z = const."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..mesh.domain import Mesh


_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])


def section_polygons(points: np.ndarray, cells: np.ndarray, z: float) -> tuple[np.ndarray, np.ndarray]:
    """The section of a tetrahedral mesh (points (n, 3) mm, possibly deformed) by the plane z = const:
    (polygons (m, 4, 2) in (x, y), triangles with their last corner repeated; the m cells they cut)."""
    zc = points[cells][:, :, 2] - z
    cut = np.flatnonzero((zc.min(axis=1) < 0) & (zc.max(axis=1) > 0))
    x = points[cells[cut]]                                       # (m, 4, 3)
    d = zc[cut]
    a, b = d[:, _EDGES[:, 0]], d[:, _EDGES[:, 1]]                 # (m, 6)
    crosses = a * b < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crosses, a / (a - b), np.nan)
    xa, xb = x[:, _EDGES[:, 0], :2], x[:, _EDGES[:, 1], :2]
    q = xa + t[..., None] * (xb - xa)                             # (m, 6, 2), NaN where no crossing
    centre = np.nanmean(q, axis=1, keepdims=True)
    angle = np.where(crosses, np.arctan2(q[..., 1] - centre[..., 1], q[..., 0] - centre[..., 0]), np.inf)
    order = np.argsort(angle, axis=1)[:, :4]
    poly = np.take_along_axis(q, order[..., None], axis=1)
    three = crosses.sum(axis=1) == 3
    poly[three, 3] = poly[three, 2]
    return poly, cut


def centroid_height(mesh: Mesh, cells: np.ndarray) -> float:
    """z [mm] of the volume centroid of the (bool-selected) ``cells``: a section there cuts through them."""
    return float(np.average(mesh.centroids()[cells, 2], weights=mesh.cell_volumes()[cells]))


def plot_cell_fields(mesh: Mesh, fields: list[tuple[str, np.ndarray]], path: str | Path,
                     ncols: int = 3, title: str | None = None, log: tuple[str, ...] = (),
                     categorical: tuple[str, ...] = (), z: float | None = None) -> None:
    """One panel per (label, values) with a colour bar; labels in ``log`` use a log colour scale, those in
    ``categorical`` (integer labels) one colour per value. In 3D the section z = ``z`` [mm] (default:
    mid-height)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm, LogNorm
    from matplotlib.tri import Triangulation

    nrows = -(-len(fields) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 4.0 * nrows), squeeze=False)
    if mesh.dim == 2:
        tri = Triangulation(mesh.points[:, 0], mesh.points[:, 1], mesh.cells)
    else:
        z = 0.5 * (mesh.points[:, 2].min() + mesh.points[:, 2].max()) if z is None else z
        poly, keep = section_polygons(mesh.points, mesh.cells, z)
    for ax, (label, values) in zip(axes.flat, fields):
        v = np.asarray(values, dtype=float)
        norm, cmap = None, "viridis"
        if label in log:
            pos = v[v > 0]
            norm = LogNorm(vmin=pos.min(), vmax=pos.max()) if len(pos) else None
        if label in categorical:
            edges = np.arange(v.min(), v.max() + 2) - 0.5
            norm, cmap = BoundaryNorm(edges, len(edges) - 1), plt.get_cmap("tab10", len(edges) - 1)
        if mesh.dim == 2:
            im = ax.tripcolor(tri, facecolors=v, cmap=cmap, norm=norm)
        else:
            im = _section(ax, poly, v[keep], norm, cmap=cmap)
        ax.set_aspect("equal")
        ax.set_title(label)
        ax.set_xticks([])
        ax.set_yticks([])
        bar = fig.colorbar(im, ax=ax, shrink=0.8)
        if label in categorical:
            bar.set_ticks(np.arange(v.min(), v.max() + 1))
    for ax in list(axes.flat)[len(fields):]:
        ax.axis("off")
    if title or mesh.dim == 3:
        extra = "" if mesh.dim == 2 else f" (slice z = {z:.3g} mm)"
        fig.suptitle((title or "") + extra)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def _section(ax, poly: np.ndarray, values: np.ndarray, norm=None, vmax=None, cmap="viridis"):
    from matplotlib.collections import PolyCollection
    pc = PolyCollection(poly, array=values, cmap=cmap, norm=norm, edgecolors="face", linewidths=0.2)
    if vmax is not None and norm is None:
        pc.set_clim(0.0, vmax)
    ax.add_collection(pc)
    ax.autoscale_view()
    return pc


def plot_sections(panels: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]], z: float, path: str | Path,
                  label: str) -> None:
    """One section z = const per (title, points (n, 3), cells, values per cell) on one shared colour scale
    [0, max], e.g. q_supply of one organ at several times on its deformed configurations."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cut = [section_polygons(p, c, z) + (v,) for _, p, c, v in panels]
    vmax = max(float(np.max(v[k])) for _, k, v in cut if len(k))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.8 * len(panels), 4.4), squeeze=False,
                             constrained_layout=True)
    lo = np.min([p.reshape(-1, 2).min(axis=0) for p, _, _ in cut if len(p)], axis=0)
    hi = np.max([p.reshape(-1, 2).max(axis=0) for p, _, _ in cut if len(p)], axis=0)
    for ax, (title, *_), (poly, keep, v) in zip(axes.flat, panels, cut):
        im = _section(ax, poly, v[keep], vmax=vmax)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
    fig.colorbar(im, ax=list(axes.flat), shrink=0.8, label=label)
    fig.suptitle(f"section z = {z:.3g} mm")
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def plot_coefficients(mesh: Mesh, c, path: str | Path) -> None:
    """beta_supply, beta_drain, tr K_supply and theta_in of homogenized coefficients (homogenize.Coefficients),
    summed over the compartments of a side with per-tree compartments."""
    panels = [(r"$\beta_{supply}$ [mm s kg$^{-1}$]", c.total("beta_supply")),
              (r"$\beta_{drain}$", c.total("beta_drain")),
              (r"tr $K_{supply}$ [mm$^3$ s kg$^{-1}$]", np.trace(c.total("K_supply"), axis1=1, axis2=2)),
              (r"$\theta_{in}$ [s$^{-1}$]", c.total("source_in"))]
    plot_cell_fields(mesh, panels, path, ncols=4,
                     title=f"AV radius {c.attrs['av_radius']:g} mm, r_thresh {c.attrs['r_thresh']:g} mm")
