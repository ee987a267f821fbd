"""Reading a step's input files and checking that they belong together."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..mesh.domain import Mesh
from ..mesh.locate import MeshLocator
from ..trees.forest import Forest
from .forest_files import read_forest
from .layout import MeshOutputs
from .mesh_files import read_mesh, read_summary


class InputError(ValueError):
    """Input files that cannot be used together; the message names the files."""


def mesh_and_forest(mesh_path: Path, trees_path: Path) -> tuple[Mesh, Forest, float]:
    """The mesh and the forest, checked to be of one dimension, and the trees' viscosity eta [kg mm^-1 s^-1]."""
    mesh = read_mesh(mesh_path)
    forest = read_forest(trees_path)
    planar = bool(forest.attrs.get("planar", 0))
    if planar != (mesh.dim == 2):
        raise InputError(f"--mesh {mesh_path} is {mesh.dim}D but --trees {trees_path} was grown in a "
                         f"{'2D' if planar else '3D'} domain")
    ours, theirs = read_summary(mesh_path).get("domain_hash"), forest.attrs.get("domain_hash")
    if ours and theirs and ours != theirs:
        raise InputError(f"--trees {trees_path} was grown in another domain than --mesh {mesh_path} "
                         f"(domain config hash {theirs} vs {ours})")
    lo, hi = mesh.bounding_box()
    slack = 0.05 * float(np.max(hi - lo))
    # terminals only: a cut keeps the hilar trunk that feeds the remnant, which lies outside the remnant
    x = forest.position[np.intersect1d(forest.terminals(), np.flatnonzero(forest.active))][:, :mesh.dim]
    out = np.any((x < lo - slack) | (x > hi + slack), axis=1)
    if out.any():
        raise InputError(f"--trees {trees_path}: {int(out.sum())} of {len(x)} active terminals lie outside the "
                         f"bounding box of --mesh {mesh_path} ({lo.round(3).tolist()} .. "
                         f"{hi.round(3).tolist()} mm): trees of another domain")
    far = _terminals_far_outside(mesh, forest)
    if far:
        raise InputError(f"--trees {trees_path}: {far} terminals lie outside --mesh {mesh_path} by more than a "
                         "cell size: trees of another domain")
    if "eta" not in forest.trees[0].attrs:
        raise InputError(f"--trees {trees_path}: no viscosity attribute {forest.trees[0].name}_eta")
    return mesh, forest, float(forest.trees[0].attrs["eta"])


def _terminals_far_outside(mesh: Mesh, forest: Forest) -> int:
    """Active terminals outside every cell and farther than two cell sizes from the nearest cell centre
    (a remnant's staircase cut leaves terminals just outside; another domain's trees lie far out)."""
    t = forest.terminals()
    x = forest.position[t[forest.active[t]]][:, :mesh.dim]
    locator = MeshLocator(mesh)
    out = ~locator.contains(x)
    if not out.any():
        return 0
    dist, _ = locator.tree.query(x[out])
    return int(np.sum(dist > 2.0 * locator.reach))


def dolfinx_mesh_path(mesh_path: Path) -> Path:
    """The XDMF that the mesh (or resect) step wrote beside ``mesh.msh``."""
    xdmf = mesh_path if mesh_path.suffix == ".xdmf" else MeshOutputs.at(mesh_path).xdmf
    if not xdmf.exists():
        raise InputError(f"--mesh {mesh_path}: no {xdmf.name} beside it (written by `liverstudy mesh`)")
    return xdmf


def source_cells(mesh_path: Path, n_cells: int) -> np.ndarray:
    """Cells of the source (healthy) mesh that this mesh's cells came from (resect step); identity otherwise."""
    extra = read_summary(mesh_path)
    cells = np.asarray(extra.get("source_cells", np.arange(n_cells)), dtype=np.int64)
    if len(cells) != n_cells:
        raise InputError(f"--mesh {mesh_path}: {MeshOutputs.at(mesh_path).summary.name} lists {len(cells)} "
                         f"source cells for {n_cells} cells")
    return cells
