"""The one place that knows DOLFINx versions (0.5.2 on Debian 12, 0.9 on Debian 13).

Everything else in liverstudy calls these functions instead of version-specific APIs:
function spaces (scalar, vector, DG0 tensor, blocked "mixed" pressures), reading the
mesh, moving per-cell arrays between mesh-file order and DOLFINx order (also under
MPI), Expression interpolation, XDMF output, PETSc vector access
and point evaluation.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx
import dolfinx.fem
import dolfinx.fem.petsc
import dolfinx.geometry
import dolfinx.io
import dolfinx.mesh

# PT-Scotch, which partitions DOLFINx meshes on Debian, runs one thread per core by default and then gives another
# partition on every run, so MPI results differed in the last bits and solver iteration counts by up to a third;
# with one thread the partition, and so every result, is the same from run to run
os.environ["SCOTCH_PTHREAD_NUMBER"] = "1"

VERSION = tuple(int(p) for p in dolfinx.__version__.split(".")[:2])
NEW_API = VERSION >= (0, 7)     # fem.functionspace, bb_tree

__all__ = [
    "VERSION", "read_mesh", "function_space", "pressure_space", "dg0_tensor_space",
    "cell_values_to_function", "function_to_cell_values", "original_cell_index",
    "interpolate_expression", "XDMFWriter", "petsc_vec", "eval_at_points",
    "num_local_cells", "apply_lifting",
]


def read_mesh(path: str | Path, comm=MPI.COMM_WORLD, name: str = "Grid"):
    """Read the XDMF mesh written by the mesh step (partitioned over ``comm``)."""
    with dolfinx.io.XDMFFile(comm, str(path), "r") as f:
        mesh = f.read_mesh(name=name)
    mesh.topology.create_connectivity(mesh.topology.dim - 1, mesh.topology.dim)
    return mesh


def num_local_cells(mesh) -> int:
    return mesh.topology.index_map(mesh.topology.dim).size_local


def original_cell_index(mesh) -> np.ndarray:
    """Mesh-file cell index of each locally owned DOLFINx cell."""
    return np.asarray(mesh.topology.original_cell_index[:num_local_cells(mesh)], dtype=np.int64)


def function_space(mesh, family: str = "Lagrange", degree: int = 1, shape: tuple = ()):
    """Scalar (shape ()), vector ((d,)) or tensor ((d, d)) function space."""
    if NEW_API:
        return dolfinx.fem.functionspace(mesh, (family, degree, shape) if shape else (family, degree))
    if not shape:
        return dolfinx.fem.FunctionSpace(mesh, (family, degree))
    if len(shape) == 1:
        return dolfinx.fem.VectorFunctionSpace(mesh, (family, degree), dim=shape[0])
    return dolfinx.fem.TensorFunctionSpace(mesh, (family, degree), shape=shape)


def pressure_space(mesh, degree: int, n: int = 3):
    """One monolithic space of ``n`` Lagrange pressures (blocked: dofs interleaved, block size n).

    Component i is ``u[i]`` in UFL and ``V.sub(i)`` as a subspace.
    """
    return function_space(mesh, "Lagrange", degree, (n,))


def dg0_tensor_space(mesh):
    d = mesh.geometry.dim
    return function_space(mesh, "DG", 0, (d, d))


def _cell_dofs(V) -> np.ndarray:
    """DG0 dof (block) index of each locally owned cell."""
    lst = V.dofmap.list
    arr = lst.array if hasattr(lst, "array") else np.asarray(lst)
    n = num_local_cells(V.mesh)
    return np.asarray(arr, dtype=np.int64).reshape(-1, V.dofmap.dof_layout.num_dofs)[:n, 0]


def cell_values_to_function(V, values: np.ndarray, name: str | None = None):
    """DG0 Function on V from per-cell values given in mesh-file order.

    values: (n_cells_global,) or (n_cells_global, *value_shape), identical on every rank.
    """
    f = dolfinx.fem.Function(V, name=name) if name else dolfinx.fem.Function(V)
    bs = V.dofmap.index_map_bs
    vals = np.asarray(values, dtype=PETSc.ScalarType).reshape(len(values), -1)
    if vals.shape[1] != bs:
        raise ValueError(f"per-cell values have {vals.shape[1]} components, space has {bs}")
    dofs = _cell_dofs(V)
    arr = f.x.array.reshape(-1, bs)
    arr[dofs] = vals[original_cell_index(V.mesh)]
    f.x.scatter_forward()
    return f


def function_to_cell_values(f, comm=None) -> np.ndarray | None:
    """Per-cell values of a DG0 Function in mesh-file order, gathered on rank 0 (None elsewhere)."""
    V = f.function_space
    mesh = V.mesh
    comm = comm or mesh.comm
    bs = V.dofmap.index_map_bs
    local = f.x.array.reshape(-1, bs)[_cell_dofs(V)]
    idx = original_cell_index(mesh)
    all_idx = comm.gather(idx, root=0)
    all_val = comm.gather(local, root=0)
    if comm.rank != 0:
        return None
    out = np.empty((sum(len(i) for i in all_idx), bs), dtype=local.dtype)
    for i, v in zip(all_idx, all_val):
        out[i] = v
    return out[:, 0] if bs == 1 else out


def interpolation_points(V) -> np.ndarray:
    pts = V.element.interpolation_points
    return pts() if callable(pts) else pts


def interpolate_expression(f, expr) -> None:
    """f <- interpolation of the UFL expression ``expr`` into f's space."""
    f.interpolate(dolfinx.fem.Expression(expr, interpolation_points(f.function_space)))
    f.x.scatter_forward()


def petsc_vec(f) -> PETSc.Vec:
    """The PETSc vector that wraps a Function's dofs."""
    return f.x.petsc_vec if hasattr(f.x, "petsc_vec") else f.vector


def element_degree(V) -> tuple[int, bool]:
    """(polynomial degree, discontinuous?) of a function space's element."""
    el = V.ufl_element()
    if NEW_API:
        return el.embedded_superdegree, bool(el.discontinuous)
    return el.degree(), el.family() in ("DG", "Discontinuous Lagrange", "DQ")


class XDMFWriter:
    """XDMF output for ParaView: the mesh once, then Functions per time.

    Functions of degree > 1 are interpolated to the mesh degree (1) first, as XDMF
    stores vertex values only; DG0 functions are written as cell data.
    """

    def __init__(self, mesh, path: str | Path, comm=None):
        self.mesh = mesh
        self.comm = comm or mesh.comm
        self.file = dolfinx.io.XDMFFile(self.comm, str(path), "w")
        self.file.write_mesh(mesh)
        self._p1 = {}

    def _output(self, f):
        degree, discontinuous = element_degree(f.function_space)
        if degree == 0 or (degree == 1 and not discontinuous):
            return f
        key = (f.name, f.ufl_shape)
        if key not in self._p1:
            V1 = function_space(self.mesh, "Lagrange", 1, f.ufl_shape)
            self._p1[key] = dolfinx.fem.Function(V1, name=f.name)
        g = self._p1[key]
        g.interpolate(f)
        return g

    def write(self, functions, t: float = 0.0) -> None:
        for f in functions:
            self.file.write_function(self._output(f), t)

    def close(self) -> None:
        self.file.close()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        if exc_type is not None and self.comm.size > 1:
            return              # closing is collective: a failed rank must not wait for the others
        self.close()


def apply_lifting(b, forms, bcs, x0, coefficient: float) -> None:
    """b -= coefficient * A (g - x0) for Dirichlet data (``scale`` became ``alpha`` in 0.8)."""
    key = "alpha" if VERSION >= (0, 8) else "scale"
    dolfinx.fem.petsc.apply_lifting(b, forms, bcs, x0=x0, **{key: coefficient})


def eval_at_points(f, points: np.ndarray) -> np.ndarray:
    """Values of f at points (n, 3) on this rank; NaN for points not in a local cell."""
    mesh = f.function_space.mesh
    points = np.ascontiguousarray(points, dtype=np.float64)
    tdim = mesh.topology.dim
    if NEW_API:
        tree = dolfinx.geometry.bb_tree(mesh, tdim)
        cand = dolfinx.geometry.compute_collisions_points(tree, points)
    else:
        tree = dolfinx.geometry.BoundingBoxTree(mesh, tdim)
        cand = dolfinx.geometry.compute_collisions(tree, points)
    cells = dolfinx.geometry.compute_colliding_cells(mesh, cand, points)
    shape = f.ufl_shape
    out = np.full((len(points), int(np.prod(shape)) if shape else 1), np.nan)
    offsets = np.asarray(cells.offsets)
    found = np.flatnonzero(np.diff(offsets) > 0)
    if len(found):
        first = np.asarray(cells.array)[offsets[found]].astype(np.int32)
        out[found] = f.eval(points[found], first).reshape(len(found), -1)
    return out[:, 0] if not shape else out


def ufl_mesh_measure(mesh, quadrature_degree: int | None = None):
    """The cell measure dx, with an explicit quadrature degree when given."""
    md = {"quadrature_degree": quadrature_degree} if quadrature_degree else {}
    return ufl.Measure("dx", domain=mesh, metadata=md)
