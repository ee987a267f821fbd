"""Coefficients files: homogenized.nc (DESIGN.md contract), an XDMF of the cell fields, a PNG in 2D."""
from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np
import xarray as xr

from ..homogenize.coefficients import Coefficients
from ..mesh.domain import Mesh
from .atomic import atomic_outputs
from .netcdf import read_dataset

FIELDS = {
    "beta_supply": ("mm s kg-1", "perfusion coefficient supply-micro"),
    "beta_drain": ("mm s kg-1", "perfusion coefficient micro-drain"),
    "beta_out": ("mm s kg-1", "outflow perfusion coefficient"),
    "p_out": ("kg mm-1 s-2", "outflow reference pressure"),
    "source_in": ("s-1", "cell mean of the inflow source theta_in"),
    "sink_rate": ("s-1", "cell mean of the distributed resolved outflow"),
    "p_supply_bar": ("kg mm-1 s-2", "AV mean pressure of the lower supplying vessels"),
    "p_drain_bar": ("kg mm-1 s-2", "AV mean pressure of the lower draining vessels"),
    "cell_volume": ("mm3", "cell volume (area x 1 mm in 2D)"),
}


def to_dataset(c: Coefficients, provenance: dict | None = None) -> xr.Dataset:
    d = c.K_supply.shape[1]
    data = {name: ("cell", getattr(c, name), {"units": u, "long_name": ln}) for name, (u, ln) in FIELDS.items()}
    for name in ("K_supply", "K_drain"):
        data[name] = (("cell", "i", "j"), getattr(c, name),
                      {"units": "mm3 s kg-1", "long_name": f"permeability tensor {name[2:]}"})
    data["centroid"] = (("cell", "xyz"), c.centroid, {"units": "mm", "long_name": "cell centroid"})
    ds = xr.Dataset(data, coords={"i": np.arange(d), "j": np.arange(d), "xyz": ["x", "y", "z"]})
    ds.attrs = {k: (int(v) if isinstance(v, bool) else v) for k, v in c.attrs.items()}
    ds.attrs.update(provenance or {})
    return ds


def write_coefficients(c: Coefficients, mesh: Mesh, path: str | Path, provenance: dict | None = None,
                       png: bool = True) -> list[Path]:
    """homogenized.nc, homogenized.xdmf/.h5 (cell data for ParaView) and, for 2D, homogenized.png."""
    path = Path(path)
    ds = to_dataset(c, provenance)
    targets = [path, path.with_suffix(".xdmf"), path.with_suffix(".h5")]
    if png and mesh.dim == 2:
        targets.append(path.with_suffix(".png"))
    with atomic_outputs(*targets) as tmps:
        ds.to_netcdf(tmps[0], engine="netcdf4")
        cell_data = {name: [getattr(c, name)] for name in FIELDS}
        for name in ("K_supply", "K_drain"):       # as 3 x 3 tensors (zero z row/column in 2D)
            K = np.zeros((len(mesh.cells), 3, 3))
            K[:, :mesh.dim, :mesh.dim] = getattr(c, name)
            cell_data[name] = [K.reshape(len(mesh.cells), 9)]
        meshio.write(tmps[1], meshio.Mesh(mesh.points, [(mesh.cell_type, mesh.cells)], cell_data=cell_data))
        if len(tmps) > 3:
            plot_2d(mesh, c, tmps[3])
    return targets


def plot_2d(mesh: Mesh, c: Coefficients, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.tri import Triangulation

    tri = Triangulation(mesh.points[:, 0], mesh.points[:, 1], mesh.cells)
    fields = [("beta_supply", r"$\beta_{supply}$ [mm s kg$^{-1}$]"), ("beta_drain", r"$\beta_{drain}$"),
              ("K_supply", r"tr $K_{supply}$ [mm$^3$ s kg$^{-1}$]"), ("source_in", r"$\theta_{in}$ [s$^{-1}$]")]
    fig, axes = plt.subplots(1, 4, figsize=(16, 4.2))
    for ax, (name, label) in zip(axes, fields):
        v = getattr(c, name)
        v = np.trace(v, axis1=1, axis2=2) if v.ndim == 3 else v
        im = ax.tripcolor(tri, facecolors=v, cmap="viridis")
        ax.set_aspect("equal")
        ax.set_title(label)
        ax.set_xticks([])
        ax.set_yticks([])
        fig.colorbar(im, ax=ax, shrink=0.8)
    fig.suptitle(f"AV radius {c.attrs['av_radius']:g} mm, r_thresh {c.attrs['r_thresh']:g} mm")
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def read_coefficients(path: str | Path) -> xr.Dataset:
    return read_dataset(path, "coefficients file")
