"""The perfusion problem on a DOLFINx mesh: assemble, solve, post-process.

    prob = PerfusionProblem(mesh, coefficients, K_micro, degree=2, solver="auto")
    prob = PerfusionProblem.from_config(mesh, coefficients, cfg["perfusion"])   # the same, from the config
    info = prob.solve()           # pressures in prob.p (blocked space, components prob.names: supply/micro/drain,
                                  # or with per-tree coefficients the supplying trees, micro, the draining trees)
    cells = prob.cell_results()   # per-cell means in mesh-file order (rank 0)

For the growth step pass F (a UFL deformation gradient of a displacement Function that
the caller updates between solves): the problem is then posed in the reference
configuration with K_micro pulled back and is reassembled at every solve; there each
solve may start from the last pressures (``warm_start``) and keep the AMG hierarchy of an
earlier step (``reuse_preconditioner``, see solver.py). ``mass_lumping`` integrates the terms
without derivatives with the lumped rule of lumped.py (diagonal coupling blocks).
"""
from __future__ import annotations

import time

import dolfinx.fem
import dolfinx.fem.petsc
from petsc4py import PETSc

from ..fem import compat
from ..homogenize.coefficients import Coefficients
from . import postprocess
from .bounds import PressureBounds, check_pressures
from .forms import bilinear_form, coefficient_functions, linear_form
from .lumped import LumpedSystem
from .solver import LinearSolver, SolveInfo, choose, preconditioner as preconditioner_options


class PerfusionProblem:
    def __init__(self, mesh, coefficients: Coefficients, K_micro: float, degree: int = 2, solver: str = "auto",
                 direct_max_dofs: int = 300_000, direct_max_dofs_3d: int = 10_000, rtol: float = 1e-10,
                 max_it: int = 1000, preconditioner: str = "gamg", petsc_options: dict | None = None, F=None,
                 hypre_min_dofs: int = 2_000_000,
                 quadrature_degree: int | None = None, bounds: PressureBounds | None = None,
                 reuse_preconditioner: float = 0.0, warm_start: bool = False, mass_lumping: bool = False):
        if not K_micro > 0:
            raise ValueError(f"perfusion.K_micro must be > 0, got {K_micro}")
        self.mesh, self.degree, self.F, self.K_micro, self.bounds = mesh, degree, F, float(K_micro), bounds
        self.coefficients = coefficient_functions(mesh, coefficients, K_micro, F)
        self.names = self.coefficients.names
        self.micro = self.coefficients.micro
        self.P = compat.pressure_space(mesh, degree, len(self.names))
        self.p = dolfinx.fem.Function(self.P, name="pressures")
        qd = quadrature_degree or (2 * degree + (2 if F is not None else 0))
        dx = compat.ufl_mesh_measure(mesh, qd)
        self.n_dofs = self.P.dofmap.index_map.size_global * self.P.dofmap.index_map_bs
        method = choose(solver, self.n_dofs, direct_max_dofs if mesh.geometry.dim == 2 else direct_max_dofs_3d)
        self.solver = LinearSolver(mesh.comm, method, rtol, max_it, petsc_options,
                                   block_size=len(self.names), names=self.names,
                                   base=None if method == "direct" else preconditioner_options(
                                       preconditioner, len(self.names), self.n_dofs, hypre_min_dofs),
                                   reuse_factor=reuse_preconditioner, warm_start=warm_start)
        self.lumped = LumpedSystem(self.P, self.coefficients, degree, dx,
                                   variable=(self.micro,) if F is not None else ()) if mass_lumping else None
        if self.lumped is None:
            self.a = dolfinx.fem.form(bilinear_form(self.P, self.coefficients, dx))
            self.L = dolfinx.fem.form(linear_form(self.P, self.coefficients, dx))
            self.A = dolfinx.fem.petsc.create_matrix(self.a)
            self.b = dolfinx.fem.petsc.create_vector(self.L)
        else:
            self.A, self.b = None, self.lumped.b
        self.assembly_seconds = 0.0

    @classmethod
    def from_config(cls, mesh, coefficients: Coefficients, perfusion: dict, F=None,
                    quadrature_degree: int | None = None, repeated: bool = False) -> "PerfusionProblem":
        """The problem as the ``perfusion`` config section sets it up (K_micro, degree, solver, the pressure
        check against the trees' pressures recorded in the coefficients); ``repeated``: solved again and
        again for a slowly changing F (the growth loop), each solve starting from the last pressures and
        keeping the preconditioner as ``perfusion.reuse_preconditioner`` says."""
        p = perfusion
        return cls(mesh, coefficients, p["K_micro"], degree=p["degree"], solver=p["solver"],
                   direct_max_dofs=p["direct_max_dofs"], direct_max_dofs_3d=p["direct_max_dofs_3d"],
                   rtol=p["rtol"], max_it=p["max_it"],
                   preconditioner=p["preconditioner"], hypre_min_dofs=p["hypre_min_dofs"],
                   petsc_options=p["petsc_options"], F=F,
                   quadrature_degree=quadrature_degree,
                   bounds=PressureBounds.of(coefficients.attrs, p["pressure_tolerance"]),
                   reuse_preconditioner=p["reuse_preconditioner"] if repeated else 0.0, warm_start=repeated,
                   mass_lumping=p["mass_lumping"])

    def assemble(self) -> None:
        t0 = time.perf_counter()
        if self.lumped is not None:                 # b is constant there
            self.A = self.lumped.assemble()
            self.assembly_seconds = time.perf_counter() - t0
            return
        self.A.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(self.A, self.a)
        self.A.assemble()
        with self.b.localForm() as loc:
            loc.set(0.0)
        dolfinx.fem.petsc.assemble_vector(self.b, self.L)
        self.b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        self.assembly_seconds = time.perf_counter() - t0

    def solve(self) -> SolveInfo:
        """Assemble (again: F may have changed) and solve; SolverError if the solver fails, PerfusionError
        if a pressure leaves the trees' range (``bounds``)."""
        self.assemble()
        x = compat.petsc_vec(self.p)
        info = self.solver.solve(self.A, self.b, x)
        self.p.x.scatter_forward()
        if self.bounds is not None:
            check_pressures(self.p, self.bounds, self.names)
        return info

    def split(self) -> list:
        """The pressures as separate collapsed Functions p_<compartment> (for output)."""
        out = []
        for i, name in enumerate(self.names):
            sub = self.p.sub(i).collapse()
            sub.name = f"p_{name}"
            out.append(sub)
        return out

    def cell_results(self) -> dict:
        return postprocess.cell_results(self.mesh, self.p, self.coefficients, self.degree, self.F)

    def mass_balance(self) -> dict:
        """Inflow, outflow and their relative difference [mm^3/s], integrated as the solved system does."""
        if self.lumped is not None:
            return self.lumped.mass_balance(self.p.x.array.reshape(-1, len(self.names))[:self.lumped.n_owned])
        return postprocess.mass_balance(self.mesh, self.p, self.coefficients, self.degree)

    def destroy(self) -> None:
        self.solver.destroy()
        if self.lumped is not None:
            self.lumped.destroy()
        else:
            self.A.destroy()
            self.b.destroy()
