"""Cell means of UFL expressions as DG0 Functions, and whole-domain integrals."""
from __future__ import annotations

import numpy as np
import ufl
from mpi4py import MPI

import dolfinx.fem
import dolfinx.fem.petsc

from . import compat


def cell_means(mesh, expr, quadrature_degree: int, name: str | None = None):
    """DG0 Function whose value on each cell is (1/|T|) * integral over T of expr (scalar or vector)."""
    shape = expr.ufl_shape
    V0 = compat.function_space(mesh, "DG", 0, shape)
    v = ufl.TestFunction(V0)
    dx = compat.ufl_mesh_measure(mesh, quadrature_degree)
    b = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(ufl.inner(expr, v) * dx))
    vol = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(
        ufl.TestFunction(compat.function_space(mesh, "DG", 0)) * compat.ufl_mesh_measure(mesh, 0)))
    bs = int(np.prod(shape)) if shape else 1
    n = b.getLocalSize() // bs
    f = dolfinx.fem.Function(V0, name=name) if name else dolfinx.fem.Function(V0)
    f.x.array[:n * bs] = (b.getArray().reshape(n, bs) / vol.getArray()[:n, None]).ravel()
    f.x.scatter_forward()
    b.destroy()
    vol.destroy()
    return f


def integral(mesh, expr, quadrature_degree: int) -> float:
    """Integral of a scalar expression over the whole mesh (summed over ranks)."""
    dx = compat.ufl_mesh_measure(mesh, quadrature_degree)
    local = dolfinx.fem.assemble_scalar(dolfinx.fem.form(expr * dx))
    return float(mesh.comm.allreduce(local, op=MPI.SUM))
