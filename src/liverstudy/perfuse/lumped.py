"""Lumped zeroth-order terms: a perfusion matrix whose coupling blocks are diagonal (``perfusion.mass_lumping``).

The terms without a derivative in the forms of forms.py -- the exchanges beta_supply (p_s - p_m) and
beta_drain (p_m - p_d), the outflow beta_out p_d and the sources theta_in, beta_out p_out (paper,
eqs. reduced_multi_compartment1a-c) -- are integrated with the row-scaled (HRZ) lumped rule: the weight
of node i for a coefficient g is

    w_i(g) = sum_e |e| int_e g phi_i^2 dx / sum_j int_e phi_j^2 dx,

so every cell keeps its total int_e g and every weight is positive (the row sums of P2 would give the
vertices -|e|/20). On affine simplices the ratio in the denominator is the same for all cells, which
gives w = diag(M_g) |Omega| / sum_i diag(M_1)_i; for a P2 tetrahedron with constant g that is
|e|/36 per vertex and 4|e|/27 per edge node (P2 triangle: 1/19 and 16/57; P1: row sums).

The matrix is then the N scalar stiffness blocks interleaved (dof N n + i, as in the blocked
space) plus 3 N - 2 entries per node (7 for the three lumped compartments), a third of the non-zeros
of the consistent system's full 3 x 3 blocks; it is stored as AIJ with block size N, so GAMG
aggregates the pressures of a node together as before. All zeroth-order terms use the same rule,
so the uniform state stays exact and the mass balance exact (the stiffness rows sum to zero, the
exchange rows cancel); the rule is exact for linear functions only, which costs P2 its L2 rate 3
(tests/test_perfuse.py measures what remains).
"""
from __future__ import annotations

import time

import dolfinx.fem
import dolfinx.fem.petsc
import numpy as np
import scipy.sparse as sp
import ufl
from petsc4py import PETSc

from ..fem import compat
from .forms import UFLCoefficients


def _csr(A: PETSc.Mat, n_cols: int) -> sp.csr_matrix:
    """The locally owned rows of a PETSc AIJ matrix (global column indices)."""
    ai, aj, av = A.getValuesCSR()
    return sp.csr_matrix((av, aj, ai), shape=(A.getLocalSize()[0], n_cols))


def _same_numbering(V, P) -> None:
    """The scalar space's node numbering is the blocked space's (so that dof N n + i is node n, component i)."""
    iv, ip = V.dofmap.index_map, P.dofmap.index_map
    lv, lp = V.dofmap.list, P.dofmap.list
    lv = np.asarray(lv.array if hasattr(lv, "array") else lv)
    lp = np.asarray(lp.array if hasattr(lp, "array") else lp)
    if (iv.size_local != ip.size_local or not np.array_equal(iv.local_range, ip.local_range)
            or not np.array_equal(iv.ghosts, ip.ghosts) or not np.array_equal(lv, lp)):
        raise RuntimeError("perfusion.mass_lumping: the scalar and the blocked pressure spaces number their "
                           "nodes differently on this DOLFINx version")


def nodal_couplings(c: UFLCoefficients, w: dict) -> dict[tuple[int, int], np.ndarray]:
    """The lumped zeroth-order block of every node, (i, j) -> per-node values: per supplying compartment s
    [[ws, -ws], [-ws, ws]] on (s, m), per draining compartment d [[wd, -wd], [-wd, wd + wo]] on (m, d)."""
    m = c.micro
    out: dict[tuple[int, int], np.ndarray] = {}

    def add(i, j, val):
        out[(i, j)] = out[(i, j)] + val if (i, j) in out else val

    for s, ws in zip(c.supplying, w["supply"]):
        add(s, s, ws), add(s, m, -ws), add(m, s, -ws), add(m, m, ws)
    for d, wd, wo in zip(c.draining, w["drain"], w["out"]):
        add(m, m, wd), add(m, d, -wd), add(d, m, -wd), add(d, d, wd + wo)
    return out


def lumped_matrix(blocks: list[sp.csr_matrix], first_node: int, nodal: dict[tuple[int, int], np.ndarray],
                  index_dtype=np.int64) -> sp.csr_matrix:
    """The interleaved matrix A[N r + i, N c + i] = blocks[i][r, c] (N = len(blocks)) plus, per node r,
    A[N r + i, N r + j] += nodal[i, j][r].

    blocks: the N scalar stiffness matrices' owned rows (first_node = global index of row 0; global
    columns; every row holds its diagonal). Every stored entry is kept, zeros included, so the pattern
    is the same at every call whatever the values. In row N r + i the node's own columns N r + j sit
    together where the diagonal is: every other column of that row belongs to another node.
    """
    N = len(blocks)
    n, n_cols = blocks[0].shape
    group = [sorted({i} | {j for (k, j) in nodal if k == i}) for i in range(N)]     # the node's columns per row
    left = [g.index(i) for i, g in enumerate(group)]                                 # of them before the diagonal
    right = [len(g) - 1 - left[i] for i, g in enumerate(group)]
    lengths = np.stack([np.diff(b.indptr) + left[i] + right[i] for i, b in enumerate(blocks)], axis=1).ravel()
    indptr = np.concatenate([[0], np.cumsum(lengths)]).astype(index_dtype)
    indices = np.empty(indptr[-1], dtype=index_dtype)
    data = np.zeros(indptr[-1])
    node = first_node + np.arange(n)
    for i, b in enumerate(blocks):
        rows = np.repeat(np.arange(n), np.diff(b.indptr))
        offset = np.arange(b.nnz) - b.indptr[rows]
        at_diag = np.flatnonzero(b.indices == node[rows])
        if len(at_diag) != n:
            raise RuntimeError(f"stiffness block {i}: {n - len(at_diag)} rows without a diagonal entry")
        shift = left[i] * (b.indices >= node[rows]) + right[i] * (b.indices > node[rows])
        start = indptr[N * np.arange(n) + i]
        pos = start[rows] + offset + shift
        indices[pos] = N * b.indices + i
        data[pos] = b.data
        first = start + offset[at_diag]            # where the node's own columns begin in each row
        for k, j in enumerate(group[i]):
            indices[first + k] = N * node + j
            if (i, j) in nodal:
                data[first + k] += nodal[(i, j)]
    return sp.csr_matrix((data, indices, indptr), shape=(N * n, N * n_cols))


class LumpedSystem:
    """A and b of the perfusion problem with lumped zeroth-order terms on the blocked space P.

    ``assemble()`` fills A (created once, AIJ with block size N) and b; when ``variable`` names
    compartments whose K depends on the caller's state (the pulled-back K_micro of the growth loop), only
    their stiffness blocks are assembled again at later calls.
    """

    def __init__(self, P, c: UFLCoefficients, degree: int, dx, variable: tuple[int, ...] = ()):
        mesh = P.mesh
        self.comm = mesh.comm
        self.V = compat.function_space(mesh, "Lagrange", degree)
        _same_numbering(self.V, P)
        imap = self.V.dofmap.index_map
        self.n_owned, self.n_global = imap.size_local, imap.size_global
        self.first = imap.local_range[0]
        self.variable = tuple(variable)
        u, v = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        self.c, self.N = c, len(c.K)
        self._stiffness = [dolfinx.fem.form(ufl.inner(K * ufl.grad(u), ufl.grad(v)) * dx) for K in c.K]
        self._blocks: list[sp.csr_matrix | None] = [None] * self.N
        self._K = dolfinx.fem.petsc.create_matrix(self._stiffness[0])
        t0 = time.perf_counter()
        scale = self._hrz_scale(dx)
        coefficients = {"supply": c.beta_supply, "drain": c.beta_drain, "out": c.beta_out,
                        "source": c.source_in, "out_p": [b * p for b, p in zip(c.beta_out, c.p_out)]}
        self.w = {k: [self.weights(g, dx, scale) for g in gs] for k, gs in coefficients.items()}
        self.nodal = nodal_couplings(c, self.w)
        self.weights_seconds = time.perf_counter() - t0
        self.A: PETSc.Mat | None = None
        N = self.N
        self.b = PETSc.Vec().createMPI((N * self.n_owned, N * self.n_global), bsize=N, comm=self.comm)
        arr = np.zeros((self.n_owned, N))
        for s, w in zip(c.supplying, self.w["source"]):
            arr[:, s] = w
        for d, w in zip(c.draining, self.w["out_p"]):
            arr[:, d] = w
        self.b.setArray(arr.ravel())

    def _diagonal(self, g, dx) -> np.ndarray:
        """diag(M_g) on owned nodes."""
        if isinstance(ufl.as_ufl(g), ufl.constantvalue.Zero):
            return np.zeros(self.n_owned)
        u, v = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        self._K.zeroEntries()                  # the mass matrix has the stiffness blocks' pattern
        dolfinx.fem.petsc.assemble_matrix(self._K, dolfinx.fem.form(g * u * v * dx))
        self._K.assemble()
        d = self._K.getDiagonal()
        out = d.getArray().copy()
        d.destroy()
        return out

    def _hrz_scale(self, dx) -> float:
        """|Omega| / sum_i diag(M_1)_i: the common ratio |e| / sum_j int_e phi_j^2 of affine simplices."""
        one = dolfinx.fem.Constant(self.V.mesh, PETSc.ScalarType(1.0))
        volume = self.comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(one * dx)))
        return volume / self.comm.allreduce(float(self._diagonal(one, dx).sum()))

    def weights(self, g, dx, scale: float | None = None) -> np.ndarray:
        """w_i(g) on owned nodes (see the module docstring)."""
        return self._diagonal(g, dx) * (self._hrz_scale(dx) if scale is None else scale)

    def _block(self, i: int) -> sp.csr_matrix:
        """Stiffness block i; the constant ones are kept for later calls when some block is variable."""
        if self._blocks[i] is not None and i not in self.variable:
            return self._blocks[i]
        self._K.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(self._K, self._stiffness[i])
        self._K.assemble()
        block = _csr(self._K, self.n_global)
        if self.variable and i not in self.variable:
            self._blocks[i] = block
        return block

    def assemble(self) -> PETSc.Mat:
        """A = interleaved stiffness blocks + nodal couplings, in the same Mat (and pattern) at every call."""
        full = lumped_matrix([self._block(i) for i in range(self.N)], self.first, self.nodal,
                             index_dtype=PETSc.IntType)
        indptr = full.indptr.astype(PETSc.IntType, copy=False)
        indices = full.indices.astype(PETSc.IntType, copy=False)
        if self.A is None:
            size = (self.N * self.n_owned, self.N * self.n_global)
            self.A = PETSc.Mat().createAIJ(size=(size, size), bsize=self.N, csr=(indptr, indices, full.data),
                                           comm=self.comm)
        else:
            self.A.zeroEntries()
            self.A.setValuesCSR(indptr, indices, full.data)
        self.A.assemble()
        return self.A

    def mass_balance(self, p_owned: np.ndarray) -> dict:
        """Inflow sum w(theta_in), outflow sum over draining compartments w(beta_out) p_d - w(beta_out p_out)
        [mm^3/s]; p_owned: (owned nodes, N) pressures."""
        inflow = self.comm.allreduce(float(sum(w.sum() for w in self.w["source"])))
        outflow = self.comm.allreduce(float(sum(wo @ p_owned[:, d] - wp.sum() for d, wo, wp in
                                                zip(self.c.draining, self.w["out"], self.w["out_p"]))))
        return {"inflow": inflow, "outflow": outflow,
                "mass_balance_relative": (inflow - outflow) / inflow if inflow else outflow}

    def destroy(self) -> None:
        self._K.destroy()
        self.b.destroy()
        if self.A is not None:
            self.A.destroy()
