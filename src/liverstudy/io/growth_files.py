"""Growth files: growth.nc (docs/design.md, "Growth file")."""
from __future__ import annotations

from pathlib import Path

import xarray as xr

from .netcdf import read_dataset


def write_growth(ds: xr.Dataset, path: str | Path) -> None:
    ds.to_netcdf(path, engine="netcdf4")


def read_growth(path: str | Path) -> xr.Dataset:
    return read_dataset(path, "growth file")
