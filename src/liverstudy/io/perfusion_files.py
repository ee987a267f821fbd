"""Perfusion files: perfusion.nc (DESIGN.md contract), an XDMF of the fields, PNG maps."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

from ..analysis.maps import plot_cell_fields
from ..mesh.domain import Mesh
from .atomic import atomic_outputs
from .netcdf import read_dataset

COMPARTMENTS = ("supply", "micro", "drain")
P_UNITS = "kg mm-1 s-2"


def _fields() -> dict:
    f = {}
    for c in COMPARTMENTS:
        f[f"p_{c}"] = (P_UNITS, f"cell mean of the pressure of compartment {c}")
    for c in COMPARTMENTS:
        f[f"q_{c}"] = ("s-1", f"cell mean of the intercompartment flow density q_{c}")
    for c in COMPARTMENTS:
        f[f"w_{c}_magnitude"] = ("mm s-1", f"|w_{c}|, magnitude of the cell-mean Darcy velocity")
    return f


FIELDS = _fields()


def to_dataset(cells: dict, cell_volume: np.ndarray, on_boundary: np.ndarray, attrs: dict,
               provenance: dict | None = None) -> xr.Dataset:
    data = {name: ("cell", cells[name], {"units": u, "long_name": ln}) for name, (u, ln) in FIELDS.items()}
    d = cells["w_supply"].shape[1]
    for c in COMPARTMENTS:
        data[f"w_{c}"] = (("cell", "i"), cells[f"w_{c}"],
                          {"units": "mm s-1", "long_name": f"cell mean of the Darcy velocity -K_{c} grad p_{c}"})
    data["cell_volume"] = ("cell", cell_volume, {"units": "mm3", "long_name": "cell volume (area x 1 mm in 2D)"})
    data["on_boundary"] = ("cell", on_boundary.astype(np.int8),
                           {"units": "1", "long_name": "1 for cells with a boundary facet"})
    ds = xr.Dataset(data, coords={"i": np.arange(d)})
    ds.attrs = {k: (int(v) if isinstance(v, bool) else v) for k, v in attrs.items()}
    ds.attrs.update(provenance or {})
    return ds


def write_perfusion(path: str | Path, mesh: Mesh, functions: list, cells: dict | None, cell_volume, on_boundary,
                    attrs: dict, provenance: dict | None, comm) -> list[Path]:
    """perfusion.nc, perfusion.xdmf/.h5 (``functions``, collective) and perfusion.png (rank 0 data)."""
    from ..fem.compat import XDMFWriter

    path = Path(path)
    targets = [path, path.with_suffix(".xdmf"), path.with_suffix(".h5"), path.with_suffix(".png")]
    with atomic_outputs(*targets, comm=comm) as tmps:
        with XDMFWriter(functions[0].function_space.mesh, tmps[1], comm) as xdmf:
            xdmf.write(functions)
        if comm.rank == 0:
            to_dataset(cells, cell_volume, on_boundary, attrs, provenance).to_netcdf(tmps[0], engine="netcdf4")
            panels = [(f"$p_{{{c}}}$ [kPa]", cells[f"p_{c}"]) for c in COMPARTMENTS]
            panels += [(f"$|w_{{{c}}}|$ [mm/s]", cells[f"w_{c}_magnitude"]) for c in COMPARTMENTS]
            panels += [(f"$q_{{{c}}}$ [1/s]", cells[f"q_{c}"]) for c in COMPARTMENTS]
            plot_cell_fields(mesh, panels, tmps[3], title="perfusion",
                             log=tuple(p[0] for p in panels[3:6]))
    return targets


def read_perfusion(path: str | Path) -> xr.Dataset:
    return read_dataset(path, "perfusion file")
