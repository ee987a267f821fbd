"""Coefficients files: homogenized.nc (docs/design.md, "Coefficients file") and an XDMF of the cell fields."""
from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np
import xarray as xr

from ..homogenize.coefficients import (BOOKKEEPING, DRAIN_SIDE, SCALARS, SUPPLY_SIDE, TENSORS, Coefficients,
                                       validate, with_beta_floor)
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


def _dims(c: Coefficients, name: str, per_cell: tuple[str, ...]) -> tuple[str, ...]:
    """The variable's dimensions: per cell, behind the compartment axis of its side with per-tree compartments."""
    if not c.per_tree or name not in (*SUPPLY_SIDE, *DRAIN_SIDE):
        return per_cell
    return ("supply_compartment" if name in SUPPLY_SIDE else "drain_compartment", *per_cell)


def to_dataset(c: Coefficients, provenance: dict | None = None) -> xr.Dataset:
    d = c.K_supply.shape[-1]
    data = {name: (_dims(c, name, ("cell",)), getattr(c, name), {"units": u, "long_name": ln})
            for name, (u, ln) in FIELDS.items() if getattr(c, name) is not None}
    for name in TENSORS:
        data[name] = (_dims(c, name, ("cell", "i", "j")), getattr(c, name),
                      {"units": "mm3 s kg-1", "long_name": f"permeability tensor {name[2:]}"})
    if c.centroid is not None:
        data["centroid"] = (("cell", "xyz"), c.centroid, {"units": "mm", "long_name": "cell centroid"})
    coords = {"i": np.arange(d), "j": np.arange(d), "xyz": ["x", "y", "z"]}
    if c.per_tree:
        coords.update(supply_compartment=list(c.supply_names), drain_compartment=list(c.drain_names))
    ds = xr.Dataset(data, coords=coords)
    ds.attrs = {k: (int(v) if isinstance(v, bool) else v) for k, v in c.attrs.items()}
    ds.attrs.update(provenance or {})
    return ds


def from_dataset(ds: xr.Dataset, source: str = "coefficients") -> Coefficients:
    """The coefficients of a homogenized.nc dataset; ValueError naming the missing variables."""
    missing = [v for v in (*SCALARS, *TENSORS) if v not in ds.variables]
    if missing:
        raise ValueError(f"{source}: missing variables {', '.join(missing)} (not a homogenize output?)")
    vals = {v: np.asarray(ds[v].values, dtype=float) for v in (*SCALARS, *TENSORS, *BOOKKEEPING)
            if v in ds.variables}
    per_tree = {}
    if "supply_compartment" in ds.coords:
        per_tree = {"supply_trees": tuple(str(n) for n in ds["supply_compartment"].values),
                    "drain_trees": tuple(str(n) for n in ds["drain_compartment"].values)}
    return Coefficients(**vals, attrs=dict(ds.attrs), **per_tree)


def write_coefficients(c: Coefficients, mesh: Mesh, nc_path: Path, xdmf_path: Path,
                       provenance: dict | None = None, cell_labels: dict[str, np.ndarray] | None = None) -> None:
    """homogenized.nc and homogenized.xdmf/.h5 (cell data for ParaView), atomically, with the mesh's
    ``cell_labels`` (``couinaud_segment``, ``territory``) as integer cell variables."""
    ds = to_dataset(c, provenance)
    labels = {k: np.asarray(v, np.int32) for k, v in (cell_labels or {}).items() if k != "gmsh:physical"}
    for name, v in labels.items():
        ds[name] = ("cell", v, {"long_name": f"cell label {name} of the mesh"})
    with atomic_outputs(nc_path, xdmf_path, xdmf_path.with_suffix(".h5")) as (nc, xdmf, _h5):
        ds.to_netcdf(nc, engine="netcdf4")
        cell_data = {name: [v] for name, v in labels.items()}
        for name in (*FIELDS, *TENSORS):
            if getattr(c, name) is None:
                continue
            names = c.supply_names if name in SUPPLY_SIDE else c.drain_names if name in DRAIN_SIDE else ("",)
            for what, v in zip(names, c.stacked(name) if names != ("",) else [getattr(c, name)]):
                key = f"{name}_{what}" if c.per_tree and what else name
                if name in TENSORS:       # as 3 x 3 tensors (zero z row/column in 2D)
                    K = np.zeros((len(mesh.cells), 3, 3))
                    K[:, :mesh.dim, :mesh.dim] = v
                    v = K.reshape(len(mesh.cells), 9)
                cell_data[key] = [v]
        meshio.write(xdmf, meshio.Mesh(mesh.points, [(mesh.cell_type, mesh.cells)], cell_data=cell_data))


def read_coefficients(path: str | Path) -> xr.Dataset:
    return read_dataset(path, "coefficients file")


def load_coefficients(path: str | Path, mesh: Mesh, beta_floor: float) -> tuple[Coefficients, dict]:
    """The coefficients of ``path`` checked against ``mesh``, with ``perfusion.beta_floor`` applied.

    Returns the coefficients and the floor report of :func:`with_beta_floor`; ValueError naming
    the file and the variable for coefficients of another mesh or unphysical values.
    """
    source = f"--coefficients {path}"
    c = from_dataset(read_coefficients(path), source=source)
    validate(c, len(mesh.cells), mesh.dim, mesh.centroids(), source=source)
    return with_beta_floor(c, beta_floor)
