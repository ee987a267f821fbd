"""Forest files: netCDF (docs/design.md, "Forest file") and a VTK polydata (.vtp) beside it for ParaView.

Written with netCDF4 directly (the trees step does not import xarray and pandas), read with xarray.
"""
from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np

from ..trees.forest import KINDS, Forest, TreeInfo
from ..trees.stats import strahler
from .atomic import atomic_outputs

REQUIRED = ("position", "parent", "tree", "radius", "flow", "pressure", "active")
TREE_FIELDS = ("root_pressure", "pressure_drop", "flow", "n_terminals")


class ForestFileError(ValueError):
    """A forest file that is missing, malformed or lacks required variables."""


def _attr(v):
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    if isinstance(v, (list, tuple)):
        return np.asarray(v)
    if isinstance(v, dict):
        return json.dumps(v)
    return v


def forest_variables(forest: Forest) -> dict[str, tuple[tuple[str, ...], np.ndarray, dict]]:
    """The forest file's variables: name -> (dimensions, values, attributes)."""
    f = forest
    seg = f.parent >= 0
    with np.errstate(invalid="ignore", divide="ignore"):
        velocity = np.where(seg & (f.radius > 0), f.flow / (np.pi * f.radius**2), np.nan)
    return {
        "position": (("node", "xyz"), np.asarray(f.position, float),
                     {"units": "mm", "long_name": "node position"}),
        "parent": (("node",), f.parent.astype(np.int64), {"long_name": "index of the parent node, -1 for a root"}),
        "tree": (("node",), f.tree.astype(np.int64), {"long_name": "tree index into attribute tree_names"}),
        "radius": (("node",), np.asarray(f.radius, float),
                   {"units": "mm", "long_name": "radius of the segment ending in the node"}),
        "flow": (("node",), np.asarray(f.flow, float),
                 {"units": "mm3 s-1", "long_name": "flow magnitude of the segment ending in the node"}),
        "pressure": (("node",), np.asarray(f.pressure, float),
                     {"units": "kg mm-1 s-2", "long_name": "node pressure"}),
        "velocity": (("node",), velocity,
                     {"units": "mm s-1", "long_name": "mean velocity Q / (pi r^2) of the segment"}),
        "strahler": (("node",), strahler(f.parent).astype(np.int32),
                     {"long_name": "Strahler order of the segment (0 on roots)"}),
        "active": (("node",), f.active.astype(np.int8),
                   {"long_name": "1 if connected to its root, 0 for an orphan", "flag_values": "0 1"}),
    }


def forest_attributes(forest: Forest, provenance: dict | None = None) -> dict:
    """The forest file's global attributes: tree names and kinds, per-tree parameters and results, provenance."""
    f = forest
    attrs = {
        "tree_names": ",".join(t.name for t in f.trees),
        "tree_kinds": ",".join(t.kind for t in f.trees),
        "conventions": "segment values on the distal node; NaN on roots",
    }
    for t in f.trees:
        for key in TREE_FIELDS:
            attrs[f"{t.name}_{key}"] = getattr(t, key)
        for key, v in t.attrs.items():
            attrs[f"{t.name}_{key}"] = _attr(v)
    attrs.update({k: _attr(v) for k, v in f.attrs.items()})
    attrs.update(provenance or {})
    return attrs


def _write_netcdf(path: Path, variables: dict, attrs: dict) -> None:
    import netCDF4

    with netCDF4.Dataset(path, "w", format="NETCDF4") as nc:
        nc.createDimension("node", len(variables["parent"][1]))
        nc.createDimension("xyz", 3)
        xyz = nc.createVariable("xyz", str, ("xyz",))
        xyz[:] = np.array(["x", "y", "z"], dtype=object)
        for name, (dims, values, var_attrs) in variables.items():
            v = nc.createVariable(name, values.dtype, dims)
            v.setncatts(var_attrs)
            v[:] = values
        nc.setncatts(attrs)


def from_dataset(ds, source: str = "forest") -> Forest:
    missing = [v for v in REQUIRED if v not in ds.variables]
    if missing:
        raise ForestFileError(f"{source}: not a forest file, missing variables {', '.join(missing)}")
    for key in ("tree_names", "tree_kinds"):
        if key not in ds.attrs:
            raise ForestFileError(f"{source}: missing attribute {key}")
    names = ds.attrs["tree_names"].split(",")
    kinds = ds.attrs["tree_kinds"].split(",")
    if len(names) != len(kinds) or any(k not in KINDS for k in kinds):
        raise ForestFileError(f"{source}: tree_kinds {kinds} do not match tree_names {names}")
    infos = []
    for name, kind in zip(names, kinds):
        prefix = f"{name}_"
        extra = {k[len(prefix):]: v for k, v in ds.attrs.items()
                 if k.startswith(prefix) and k[len(prefix):] not in TREE_FIELDS}
        try:
            infos.append(TreeInfo(name=name, kind=kind,
                                  root_pressure=float(ds.attrs[prefix + "root_pressure"]),
                                  pressure_drop=float(ds.attrs[prefix + "pressure_drop"]),
                                  flow=float(ds.attrs[prefix + "flow"]),
                                  n_terminals=int(ds.attrs[prefix + "n_terminals"]), attrs=extra))
        except KeyError as exc:
            raise ForestFileError(f"{source}: missing attribute {exc.args[0]}") from None
    tree_keys = {f"{n}_" for n in names}
    attrs = {k: v for k, v in ds.attrs.items()
             if not any(k.startswith(p) for p in tree_keys) and k not in ("tree_names", "tree_kinds")}
    pos = np.asarray(ds["position"].values, float)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ForestFileError(f"{source}: position must have dims (node, xyz=3)")
    return Forest(position=pos, parent=np.asarray(ds["parent"].values, np.int64),
                  tree=np.asarray(ds["tree"].values, np.int64),
                  radius=np.asarray(ds["radius"].values, float),
                  flow=np.asarray(ds["flow"].values, float),
                  pressure=np.asarray(ds["pressure"].values, float),
                  active=np.asarray(ds["active"].values).astype(bool), trees=tuple(infos), attrs=attrs)


def vtp_path(nc_path: str | Path) -> Path:
    return Path(nc_path).with_suffix(".vtp")


def write_forest(forest: Forest, path: str | Path, provenance: dict | None = None,
                 texts: dict[str, str] | None = None) -> list[Path]:
    """Write trees.nc, trees.vtp and optional text files (name -> content, beside it) atomically."""
    path = Path(path)
    variables = forest_variables(forest)
    attrs = forest_attributes(forest, provenance)
    extra = [path.with_name(name) for name in (texts or {})]
    with atomic_outputs(path, vtp_path(path), *extra) as (nc, vtp, *tmp_extra):
        _write_netcdf(nc, variables, attrs)
        vtp.write_text(polydata_xml({k: v[1] for k, v in variables.items()}))
        for tmp, text in zip(tmp_extra, (texts or {}).values()):
            tmp.write_text(text)
    return [path, vtp_path(path), *extra]


def read_forest(path: str | Path) -> Forest:
    import xarray as xr

    path = Path(path)
    if not path.exists():
        raise ForestFileError(f"forest file not found: {path}")
    try:
        with xr.open_dataset(path, engine="netcdf4") as ds:
            ds.load()
            return from_dataset(ds, str(path))
    except (OSError, ValueError) as exc:
        if isinstance(exc, ForestFileError):
            raise
        raise ForestFileError(f"cannot read forest file {path}: {exc}") from None


def _b64(a: np.ndarray) -> str:
    raw = np.ascontiguousarray(a).tobytes()
    return base64.b64encode(np.uint32(len(raw)).tobytes() + raw).decode()


def polydata_xml(values: dict[str, np.ndarray]) -> str:
    """VTK XML PolyData of the forest file's variables (name -> values): one line cell per segment, segment
    values as cell data (binary, base64)."""
    parent = values["parent"]
    seg = np.flatnonzero(parent >= 0)
    conn = np.stack([parent[seg], seg], axis=1).astype(np.int64).ravel()
    offsets = np.arange(2, 2 * len(seg) + 1, 2, dtype=np.int64)
    cell = {"radius": values["radius"][seg], "flow": values["flow"][seg],
            "velocity": values["velocity"][seg], "tree": values["tree"][seg].astype(np.int32),
            "strahler": values["strahler"][seg].astype(np.int32),
            "active": values["active"][seg].astype(np.int32)}
    point = {"pressure": values["pressure"]}
    vtk_type = {np.dtype(np.float64): "Float64", np.dtype(np.int32): "Int32", np.dtype(np.int64): "Int64"}

    def arr(name, a):
        a = np.ascontiguousarray(a)
        return (f'<DataArray type="{vtk_type[a.dtype]}" Name="{name}" format="binary">'
                f"{_b64(a)}</DataArray>")

    return "\n".join([
        '<?xml version="1.0"?>',
        '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt32">',
        "<PolyData>",
        f'<Piece NumberOfPoints="{len(parent)}" NumberOfVerts="0" NumberOfLines="{len(seg)}" '
        'NumberOfStrips="0" NumberOfPolys="0">',
        "<Points>" + arr("position", values["position"].astype(np.float64)).replace(
            'Name="position"', 'Name="position" NumberOfComponents="3"') + "</Points>",
        "<Lines>" + arr("connectivity", conn) + arr("offsets", offsets) + "</Lines>",
        "<PointData>" + "".join(arr(k, v) for k, v in point.items()) + "</PointData>",
        "<CellData>" + "".join(arr(k, v) for k, v in cell.items()) + "</CellData>",
        "</Piece>", "</PolyData>", "</VTKFile>", ""])
