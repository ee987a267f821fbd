"""PNG maps of per-cell fields: the whole mesh in 2D, the mid-height slice z = const in 3D."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..mesh.domain import Mesh


def _slice_cells(mesh: Mesh, z: float) -> np.ndarray:
    zc = mesh.points[mesh.cells][:, :, 2]
    return np.flatnonzero((zc.min(axis=1) <= z) & (zc.max(axis=1) >= z))


def plot_cell_fields(mesh: Mesh, fields: list[tuple[str, np.ndarray]], path: str | Path,
                     ncols: int = 3, title: str | None = None, log: tuple[str, ...] = ()) -> None:
    """One panel per (label, values) with a colour bar; labels in ``log`` use a log colour scale."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    from matplotlib.tri import Triangulation

    nrows = -(-len(fields) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 4.0 * nrows), squeeze=False)
    if mesh.dim == 2:
        tri = Triangulation(mesh.points[:, 0], mesh.points[:, 1], mesh.cells)
    else:
        z = 0.5 * (mesh.points[:, 2].min() + mesh.points[:, 2].max())
        keep = _slice_cells(mesh, z)
        xy = mesh.centroids()[keep, :2]
        size = max(2.0, 4e4 / max(len(keep), 1))
    for ax, (label, values) in zip(axes.flat, fields):
        v = np.asarray(values, dtype=float)
        norm = None
        if label in log:
            pos = v[v > 0]
            norm = LogNorm(vmin=pos.min(), vmax=pos.max()) if len(pos) else None
        if mesh.dim == 2:
            im = ax.tripcolor(tri, facecolors=v, cmap="viridis", norm=norm)
        else:
            im = ax.scatter(xy[:, 0], xy[:, 1], c=v[keep], s=size, marker="s", linewidths=0,
                            cmap="viridis", norm=norm)
        ax.set_aspect("equal")
        ax.set_title(label)
        ax.set_xticks([])
        ax.set_yticks([])
        fig.colorbar(im, ax=ax, shrink=0.8)
    for ax in list(axes.flat)[len(fields):]:
        ax.axis("off")
    if title or mesh.dim == 3:
        extra = "" if mesh.dim == 2 else f" (slice z = {z:.3g} mm)"
        fig.suptitle((title or "") + extra)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def plot_coefficients(mesh: Mesh, c, path: str | Path) -> None:
    """beta_supply, beta_drain, tr K_supply and theta_in of homogenized coefficients (homogenize.Coefficients)."""
    panels = [(r"$\beta_{supply}$ [mm s kg$^{-1}$]", c.beta_supply), (r"$\beta_{drain}$", c.beta_drain),
              (r"tr $K_{supply}$ [mm$^3$ s kg$^{-1}$]", np.trace(c.K_supply, axis1=1, axis2=2)),
              (r"$\theta_{in}$ [s$^{-1}$]", c.source_in)]
    plot_cell_fields(mesh, panels, path, ncols=4,
                     title=f"AV radius {c.attrs['av_radius']:g} mm, r_thresh {c.attrs['r_thresh']:g} mm")
