"""Mesh files: gmsh .msh (the cell order of record), XDMF for DOLFINx and ParaView, a JSON summary."""
from __future__ import annotations

import json
from pathlib import Path

import meshio
import numpy as np

from ..mesh.domain import Mesh
from .atomic import atomic_outputs


class MeshFileError(ValueError):
    """A mesh file that is missing or unusable."""


def mesh_outputs(msh_path: str | Path) -> dict[str, Path]:
    """The files written beside ``mesh.msh``: .xdmf, .h5 and .json with the same stem."""
    msh_path = Path(msh_path)
    return {"msh": msh_path, "xdmf": msh_path.with_suffix(".xdmf"),
            "h5": msh_path.with_suffix(".h5"), "json": msh_path.with_suffix(".json")}


def _meshio(mesh: Mesh) -> meshio.Mesh:
    facet_type = {2: "line", 3: "triangle"}[mesh.dim]
    return meshio.Mesh(
        mesh.points,
        [(mesh.cell_type, mesh.cells), (facet_type, mesh.facets)],
        cell_data={"gmsh:physical": [np.ones(len(mesh.cells), np.int32),
                                     np.ones(len(mesh.facets), np.int32)],
                   "gmsh:geometrical": [np.ones(len(mesh.cells), np.int32),
                                        np.ones(len(mesh.facets), np.int32)]},
    )


def write_mesh(mesh: Mesh, msh_path: str | Path, attributes: dict, extra: dict | None = None) -> dict[str, Path]:
    """Write mesh.msh, mesh.xdmf/.h5 (cells only, same order) and mesh.json (summary, provenance, extra)."""
    out = mesh_outputs(msh_path)
    if out["msh"].suffix != ".msh":
        raise MeshFileError(f"mesh output must end in .msh: {out['msh']}")
    with atomic_outputs(out["msh"], out["xdmf"], out["h5"], out["json"]) as (msh, xdmf, _h5, js):
        meshio.write(msh, _meshio(mesh), file_format="gmsh22", binary=False)
        meshio.write(xdmf, meshio.Mesh(mesh.points, [(mesh.cell_type, mesh.cells)]))
        js.write_text(json.dumps({"summary": mesh.summary(), "provenance": attributes, **(extra or {})}))
    return out


def read_mesh(path: str | Path) -> Mesh:
    """Read a mesh written by :func:`write_mesh` (.msh or .xdmf), cells in file order."""
    path = Path(path)
    if not path.exists():
        raise MeshFileError(f"mesh file not found: {path}")
    try:
        m = meshio.read(path)
    except Exception as exc:  # meshio raises many types
        raise MeshFileError(f"cannot read mesh file {path}: {exc}") from None
    blocks = {c.type: c.data for c in m.cells}
    for dim, ctype, ftype in ((3, "tetra", "triangle"), (2, "triangle", "line")):
        if ctype in blocks:
            cells = np.concatenate([c.data for c in m.cells if c.type == ctype]).astype(np.int64)
            facets = np.concatenate([c.data for c in m.cells if c.type == ftype]).astype(np.int64) \
                if ftype in blocks else np.zeros((0, dim), np.int64)
            return Mesh(points=np.ascontiguousarray(m.points[:, :dim], dtype=float),
                        cells=cells, facets=facets)
    raise MeshFileError(f"{path}: no triangle or tetrahedron cells (found {sorted(blocks)})")
