"""Reading the project's netCDF files (engine pinned to netcdf4, loaded into memory, file closed)."""
from __future__ import annotations

from pathlib import Path

import xarray as xr


def read_dataset(path: str | Path, what: str) -> xr.Dataset:
    """The whole dataset at ``path``; FileNotFoundError names ``what`` (e.g. 'perfusion file') and the path."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{what} not found: {path}")
    with xr.open_dataset(path, engine="netcdf4") as ds:
        return ds.load()
