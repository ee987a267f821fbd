"""Mesh files: gmsh .msh (the cell order of record), XDMF for DOLFINx and ParaView, a JSON summary.

meshio is imported where a function needs it: reading the step's own .msh (gmsh 2.2 ASCII) goes
through the lean gmsh_ascii reader, so that steps that only read a mesh start fast.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..mesh.domain import Mesh
from .atomic import atomic_outputs
from .gmsh_ascii import read_gmsh22
from .layout import MeshOutputs


class MeshFileError(ValueError):
    """A mesh file that is missing or unusable."""


def _meshio(mesh: Mesh):
    import meshio

    facet_type = {2: "line", 3: "triangle"}[mesh.dim]
    return meshio.Mesh(
        mesh.points,
        [(mesh.cell_type, mesh.cells), (facet_type, mesh.facets)],
        cell_data={"gmsh:physical": [np.ones(len(mesh.cells), np.int32),
                                     np.ones(len(mesh.facets), np.int32)],
                   "gmsh:geometrical": [np.ones(len(mesh.cells), np.int32),
                                        np.ones(len(mesh.facets), np.int32)]},
    )


def write_mesh(mesh: Mesh, msh_path: str | Path, attributes: dict, extra: dict | None = None,
               cell_labels: dict[str, np.ndarray] | None = None) -> MeshOutputs:
    """Write mesh.msh, mesh.xdmf/.h5 (cells in the same order, with ``cell_labels`` such as the
    Couinaud segment of every cell) and mesh.json (summary, provenance, extra)."""
    out = MeshOutputs.at(msh_path)
    if out.msh.suffix != ".msh":
        raise MeshFileError(f"mesh output must end in .msh: {out.msh}")
    import meshio

    labels = {k: [np.asarray(v, np.int32)] for k, v in (cell_labels or {}).items()}
    with atomic_outputs(*out.paths()) as (msh, xdmf, _h5, js):
        meshio.write(msh, _meshio(mesh), file_format="gmsh22", binary=False)
        meshio.write(xdmf, meshio.Mesh(mesh.points, [(mesh.cell_type, mesh.cells)], cell_data=labels))
        js.write_text(json.dumps({"summary": mesh.summary(), "provenance": attributes, **(extra or {})}))
    return out


def read_mesh(path: str | Path) -> Mesh:
    """Read a mesh written by :func:`write_mesh` (.msh or .xdmf), cells in file order."""
    path = Path(path)
    if not path.exists():
        raise MeshFileError(f"mesh file not found: {path}")
    try:
        lean = read_gmsh22(path) if path.suffix == ".msh" else None
    except ValueError as exc:
        raise MeshFileError(f"cannot read mesh file {path}: {exc}") from None
    if lean is not None:
        points, blocks = lean
    else:
        import meshio

        try:
            m = meshio.read(path)
        except Exception as exc:  # meshio raises many types
            raise MeshFileError(f"cannot read mesh file {path}: {exc}") from None
        points = m.points
        blocks = {}
        for c in m.cells:
            blocks.setdefault(c.type, []).append(c.data)
        blocks = {k: np.concatenate(v) for k, v in blocks.items()}
    for dim, ctype, ftype in ((3, "tetra", "triangle"), (2, "triangle", "line")):
        if ctype in blocks:
            cells = blocks[ctype].astype(np.int64)
            facets = blocks[ftype].astype(np.int64) if ftype in blocks else np.zeros((0, dim), np.int64)
            return Mesh(points=np.ascontiguousarray(points[:, :dim], dtype=float), cells=cells, facets=facets)
    raise MeshFileError(f"{path}: no triangle or tetrahedron cells (found {sorted(blocks)})")


def read_cell_labels(path: str | Path) -> dict[str, np.ndarray]:
    """The per-cell labels of a mesh's .xdmf (e.g. ``couinaud_segment``), in cell order."""
    import meshio

    xdmf = MeshOutputs.at(Path(path).with_suffix(".msh")).xdmf
    try:
        m = meshio.read(xdmf)
    except Exception as exc:  # meshio raises many types
        raise MeshFileError(f"cannot read mesh file {xdmf}: {exc}") from None
    return {k: np.concatenate(v).astype(np.int64) for k, v in m.cell_data.items()}


def read_summary(msh_path: str | Path) -> dict:
    """The JSON written beside a mesh (summary, provenance and extras such as ``source_cells``)."""
    js = MeshOutputs.at(msh_path).summary
    if not js.exists():
        return {}
    try:
        return json.loads(js.read_text())
    except json.JSONDecodeError as exc:
        raise MeshFileError(f"cannot read mesh summary {js}: {exc}") from None
