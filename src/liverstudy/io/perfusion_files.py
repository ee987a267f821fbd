"""Perfusion files: perfusion.nc (docs/design.md, "Perfusion file")."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

from .netcdf import read_dataset

COMPARTMENTS = ("supply", "micro", "drain")
P_UNITS = "kg mm-1 s-2"


def fields(names: tuple[str, ...] = COMPARTMENTS) -> dict:
    """name -> (units, long name) of the per-cell scalars for compartments ``names``; with per-tree
    compartments also the totals q_supply (the growth stimulus) and q_drain."""
    f = {}
    for c in names:
        f[f"p_{c}"] = (P_UNITS, f"cell mean of the pressure of compartment {c}")
    for c in names:
        f[f"q_{c}"] = ("s-1", f"cell mean of the intercompartment flow density q_{c}")
    f.setdefault("q_supply", ("s-1", "cell mean of the total supply inflow into the microcirculation"))
    f.setdefault("q_drain", ("s-1", "cell mean of the total flow from the microcirculation into draining trees"))
    for c in names:
        f[f"w_{c}_magnitude"] = ("mm s-1", f"|w_{c}|, magnitude of the cell-mean Darcy velocity")
    return f


def to_dataset(cells: dict, cell_volume: np.ndarray, on_boundary: np.ndarray, attrs: dict,
               provenance: dict | None = None, names: tuple[str, ...] = COMPARTMENTS,
               supplied: np.ndarray | None = None) -> xr.Dataset:
    """The perfusion file's dataset; ``supplied``: the cells whose AV holds a supplying vessel
    (homogenize.coefficients.supplied_cells), stored as ``supply_vessels``."""
    data = {name: ("cell", cells[name], {"units": u, "long_name": ln}) for name, (u, ln) in fields(names).items()}
    d = cells["w_micro"].shape[1]
    for c in names:
        data[f"w_{c}"] = (("cell", "i"), cells[f"w_{c}"],
                          {"units": "mm s-1", "long_name": f"cell mean of the Darcy velocity -K_{c} grad p_{c}"})
    data["cell_volume"] = ("cell", cell_volume, {"units": "mm3", "long_name": "cell volume (area x 1 mm in 2D)"})
    data["on_boundary"] = ("cell", on_boundary.astype(np.int8),
                           {"units": "1", "long_name": "1 for cells with a boundary facet"})
    if supplied is not None:
        data["supply_vessels"] = ("cell", np.asarray(supplied).astype(np.int8),
                                  {"units": "1", "long_name": "1 where the averaging volume holds a lower-"
                                   "hierarchy supplying vessel (0: supplied only through perfusion.beta_floor)"})
    ds = xr.Dataset(data, coords={"i": np.arange(d), "compartment": list(names)})
    ds.attrs = {k: (int(v) if isinstance(v, bool) else v) for k, v in attrs.items()}
    ds.attrs.update(provenance or {})
    return ds


def read_perfusion(path: str | Path) -> xr.Dataset:
    return read_dataset(path, "perfusion file")
