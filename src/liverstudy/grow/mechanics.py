"""Total-Lagrangian poroelastic growth mechanics (paper, sections kinematics, momentum, constitutive).

    F = I + Grad u = Fe Fg,   Fg = theta^(1/d) I  (det Fg = theta; d = 2 on the disk: planar growth)
    Psi(Ce) = lambda/8 ln^2(I3) + mu/2 (I1 - d - ln I3),   Ce = Fe^T Fe, I1 = tr Ce, I3 = det Ce
    P = dPsi/dF - J p F^-T      (S = S' - J p C^-1, S' = 2 Fg^-1 dPsi/dCe Fg^-T)
    0 = int P : Grad v dX + int_Gamma dW_c/du_N (v . N) dA,   W_c = zeta(u_N) u_N
    zeta(u_N) = 2 alpha / (1 + exp(-2 u_N / u0)) - alpha   (paper, eq. stiffnesscontact)

The paper includes W_c "variationally", so W_c is read as an interaction energy per area:
its variation restores in both directions (zeta u_N alone as a traction would push
inwards for u_N < 0) and alpha is a traction [kg mm^-1 s^-2].

p is the microcirculation pressure driving the skeleton (see loop.py for its reference level).
W_c is concave for u_N beyond about 1.2 u0 (W_c'' = alpha/u0 (1 - t^2)(2 - 2 t u_N/u0), t = tanh(u_N/u0)):
where the surface has grown out further, the normal springs soften.
A weak tangential spring (growth.tangential_stiffness, relative to the normal stiffness)
restrains rigid rotations, which normal springs leave free on a round body; without
springs the rigid modes are a null space of the Krylov solver. Newton with a backtracking
line search (a Newton step along which the residual does not decrease stops it: stalled);
GMRES preconditioned on the right, so that its tolerance bounds the true linear residual
(left preconditioning stopped on the preconditioned one, and Newton then stalled at 1e-4 of
its start: paper disk, t = 38 h). The linear tolerance follows Eisenstat and Walker
(1996, choice 2): loose while the residual is far from zero, tightening as Newton converges,
never tighter than the Newton tolerance needs (a floating body, without springs or supports, is
solved tightly: its equilibria differ by rigid motions, and loose steps would add one). Where
Newton fails on a step's growth increment, the increment is applied in load increments
(:meth:`Mechanics.solve_growth`).

Quadrature: with P1 displacements on affine simplices and a cell-wise theta, F is constant in
each cell, so the strain-energy term is integrated exactly by one point and the pressure term
by the degree of p (:meth:`Mechanics.set_pressure`); elsewhere the forms use quadrature_degree.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx.fem
import dolfinx.fem.petsc
import dolfinx.mesh

from ..fem import cellwise, compat
from ..fem.ksp import reason_name
from ..logs import get_logger

log = get_logger("grow")

MIN_LOAD_FRACTION = 1.0 / 64     # the smallest piece of a growth increment tried before giving up
LINE_SEARCH_HALVINGS = 8
EW_GAMMA, EW_ALPHA, EW_MAX = 0.9, 2.0, 0.1    # Eisenstat-Walker choice 2 and the loosest linear tolerance
LINEAR_RTOL_FLOATING = 1e-12                  # without springs or supports


class MechanicsError(RuntimeError):
    """Newton did not converge; the message names the time step and the residual."""


@dataclass
class NewtonInfo:
    iterations: int
    residual: float
    seconds: float
    null_modes: int
    increments: int = 1           # load increments the growth increment was applied in
    krylov_iterations: int = 0    # linear (GMRES) iterations of all Newton iterations


def lame(E: float, nu: float) -> tuple[float, float]:
    return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))


def zeta(u_N, alpha: float, u0: float, exp=np.exp):
    """zeta(u_N) = 2 alpha / (1 + exp(-2 u_N / u0)) - alpha = alpha tanh(u_N / u0) [kg mm^-1 s^-2]."""
    return 2 * alpha / (1 + exp(-2 * u_N / u0)) - alpha


def spring_force(u_N, alpha: float, u0: float):
    """dW_c/du_N of the interaction energy W_c = zeta(u_N) u_N (paper; included variationally):
    zeta'(u_N) u_N + zeta(u_N) -- restoring in both directions, stiffness 2 alpha / u0 at u_N = 0,
    force saturating at alpha for |u_N| >> u0 [kg mm^-1 s^-2]."""
    if isinstance(u_N, (float, int, np.ndarray)):
        t = np.tanh(np.asarray(u_N, float) / u0)
        return alpha * (t + (1 - t ** 2) * np.asarray(u_N, float) / u0)
    uN = ufl.variable(u_N)
    return ufl.diff(zeta(uN, alpha, u0, exp=ufl.exp) * uN, uN)


class Mechanics:
    def __init__(self, mesh, E: float, nu: float, alpha: float, u0: float, degree: int = 1,
                 quadrature_degree: int = 4, rtol: float = 1e-10, atol: float | None = None, max_it: int = 25,
                 body_force=None, dirichlet=None, k_tangential: float = 1e-2, theta=None):
        self.mesh = mesh
        d = mesh.geometry.dim
        self.V = compat.function_space(mesh, "Lagrange", degree, (d,))
        self.u = dolfinx.fem.Function(self.V, name="displacement")
        V0 = compat.function_space(mesh, "DG", 0)
        self.theta = dolfinx.fem.Function(V0, name="theta")
        self.theta.x.array[:] = 1.0
        self._theta_expr = self.theta if theta is None else theta    # a UFL expression in tests
        self.p = dolfinx.fem.Function(V0)       # replaced by set_pressure
        self._p_expr, self._p_degree = self.p, 0
        self.E, self.nu, self.alpha, self.u0, self.k_tangential = E, nu, alpha, u0, k_tangential
        self.qd = quadrature_degree
        self.rtol, self.max_it = rtol, max_it
        size = cellwise.integral(mesh, 1.0 + 0 * ufl.SpatialCoordinate(mesh)[0], 1) ** ((d - 1) / d)
        self.atol = atol if atol is not None else 1e-11 * E * size     # force scale E L^(d-1)
        self.body_force, self.dirichlet = body_force, dirichlet
        self._build()
        self.ksp = PETSc.KSP().create(mesh.comm)
        self._null = None

    # ---------------------------------------------------------------- forms
    def F(self):
        return ufl.Identity(self.mesh.geometry.dim) + ufl.grad(self.u)

    def elastic_piola(self, F, theta):
        """dPsi/dF of the growth-split neo-Hookean energy [kg mm^-1 s^-2]."""
        d = self.mesh.geometry.dim
        lam, mu = lame(self.E, self.nu)
        F = ufl.variable(F)
        Fe = F * theta ** (-1.0 / d)
        Ce = Fe.T * Fe
        I1, I3 = ufl.tr(Ce), ufl.det(Ce)
        psi = lam / 8 * ufl.ln(I3) ** 2 + mu / 2 * (I1 - d - ufl.ln(I3))
        return ufl.diff(psi, F)

    def first_piola(self, F, theta, p):
        """P = dPsi/dF - J p F^-T [kg mm^-1 s^-2]."""
        return self.elastic_piola(F, theta) - ufl.det(F) * p * ufl.inv(F).T

    def _cellwise_constant_F(self) -> bool:
        """F and theta constant in every cell: P1 displacements on affine simplices, theta cell-wise."""
        cell = self.mesh.ufl_cell().cellname()
        return (compat.element_degree(self.V)[0] == 1 and self.mesh.geometry.cmap.degree == 1
                and cell in ("triangle", "tetrahedron") and self._theta_expr is self.theta)

    def _build(self):
        v, du = ufl.TestFunction(self.V), ufl.TrialFunction(self.V)
        exact = self._cellwise_constant_F()

        def measure(kind, degree):
            return ufl.Measure(kind, domain=self.mesh, metadata={"quadrature_degree": degree})
        ds = measure("ds", self.qd)
        dx_elastic = measure("dx", 0 if exact else self.qd)
        dx_pressure = measure("dx", self._p_degree if exact and self._p_degree is not None else self.qd)
        F = self.F()
        R = (ufl.inner(self.elastic_piola(F, self._theta_expr), ufl.grad(v)) * dx_elastic
             - ufl.det(F) * self._p_expr * ufl.inner(ufl.inv(F).T, ufl.grad(v)) * dx_pressure)
        N = ufl.FacetNormal(self.mesh)
        if self.alpha > 0 and self.dirichlet is None:
            R = R + spring_force(ufl.dot(self.u, N), self.alpha, self.u0) * ufl.dot(v, N) * ds
            if self.k_tangential > 0:
                k_t = self.k_tangential * 2 * self.alpha / self.u0
                u_T = self.u - ufl.dot(self.u, N) * N
                R = R + k_t * ufl.dot(u_T, v - ufl.dot(v, N) * N) * ds
        if self.body_force is not None:
            R = R - ufl.dot(self.body_force, v) * measure("dx", self.qd)
        self.R_ufl = R
        self.R = dolfinx.fem.form(R)
        self.J = dolfinx.fem.form(ufl.derivative(R, self.u, du))
        self._floating = not (self.alpha > 0) and self.dirichlet is None     # held by no spring or support
        self.bcs = []
        if self.dirichlet is not None:
            g = dolfinx.fem.Function(self.V)
            compat.interpolate_expression(g, self.dirichlet)
            fdim = self.mesh.topology.dim - 1
            self.mesh.topology.create_connectivity(fdim, fdim + 1)

            facets = dolfinx.mesh.exterior_facet_indices(self.mesh.topology)
            dofs = dolfinx.fem.locate_dofs_topological(self.V, fdim, facets)
            self.bcs = [dolfinx.fem.dirichletbc(g, dofs)]
        self.A = dolfinx.fem.petsc.create_matrix(self.J)
        self.b = dolfinx.fem.petsc.create_vector(self.R)

    def set_pressure(self, p, degree: int | None = None) -> None:
        """The driving pressure as a UFL expression [kPa]; ``degree``: its polynomial degree, if it is a
        polynomial (then integrated exactly where F is cell-wise constant; None: quadrature_degree).
        Rebuilds the forms if it is a new object."""
        if p is not self._p_expr or degree != self._p_degree:
            self._p_expr, self._p_degree = p, degree
            self._build()

    def set_theta(self, theta_cells: np.ndarray) -> None:
        """Growth factor per cell in mesh-file order."""
        f = compat.cell_values_to_function(self.theta.function_space, theta_cells)
        self.theta.x.array[:] = f.x.array

    # ---------------------------------------------------------------- Newton
    def _residual(self) -> float:
        """Assemble R(u) into b; its norm without the unrestrained rigid modes (which it cannot reduce)."""
        with self.b.localForm() as loc:
            loc.set(0.0)
        dolfinx.fem.petsc.assemble_vector(self.b, self.R)
        if self.bcs:
            compat.apply_lifting(self.b, [self.J], [self.bcs], [compat.petsc_vec(self.u)], -1.0)
        self.b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        if self.bcs:
            dolfinx.fem.petsc.set_bc(self.b, self.bcs, compat.petsc_vec(self.u), -1.0)
        if self._null:
            PETSc.NullSpace().create(vectors=self._null, comm=self.mesh.comm).remove(self.b)
        return self.b.norm()

    def _jacobian(self) -> None:
        """Assemble the tangent at u and hand it to the Krylov solver."""
        self.A.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(self.A, self.J, bcs=self.bcs)
        self.A.assemble()
        self._configure_ksp()

    def rigid_modes(self) -> list:
        """Orthonormal translations and rotations (of the reference dof positions) as PETSc vectors."""
        if getattr(self, "_modes", None) is None:
            self._modes = self._build_rigid_modes()
        return self._modes

    def _build_rigid_modes(self) -> list:
        d = self.mesh.geometry.dim
        x = self.V.tabulate_dof_coordinates()
        n = self.V.dofmap.index_map.size_local
        x = x[:n]
        c = self.mesh.comm.allreduce(x.sum(axis=0)) / max(self.mesh.comm.allreduce(n), 1)
        x = x - c
        modes = []
        for k in range(d):
            m = np.zeros((n, d))
            m[:, k] = 1.0
            modes.append(m)
        rot = [(0, 1)] if d == 2 else [(0, 1), (1, 2), (0, 2)]
        for i, j in rot:
            m = np.zeros((n, d))
            m[:, i], m[:, j] = -x[:, j], x[:, i]
            modes.append(m)
        vecs = []
        for m in modes:
            v = self.A.createVecRight()
            v.setArray(m.ravel())
            for w in vecs:
                v.axpy(-v.dot(w), w)
            v.normalize()
            vecs.append(v)
        return vecs

    def _null_space(self):
        """Rigid modes the tangent does not restrain at all (Rayleigh quotient < 1e-9 of the mean
        diagonal): all of them without springs. With springs a weak tangential spring
        (k_tangential x the normal stiffness 2 alpha / u0) restrains the rotation of a round
        body, which normal springs alone leave free."""
        if self.bcs:
            return None
        vecs = self.rigid_modes()
        diag = self.A.getDiagonal()
        scale = diag.sum() / diag.getSize()
        free = []
        for v in vecs:
            w = v.duplicate()
            self.A.mult(v, w)
            if abs(w.dot(v)) < 1e-9 * scale:
                free.append(v)
        return free

    def _configure_ksp(self):
        opts = PETSc.Options()
        pre = "liverstudy_mech_"
        self.ksp.setOptionsPrefix(pre)
        for k, v in {"ksp_type": "gmres", "ksp_atol": 1e-14, "ksp_max_it": 2000,
                     "pc_type": "gamg", "mg_levels_ksp_type": "chebyshev", "mg_levels_pc_type": "jacobi",
                     "pc_gamg_reuse_interpolation": True,
                     "ksp_gmres_restart": 200, "ksp_pc_side": "right"}.items():
            opts[pre + k] = v
        self.A.setBlockSize(self.mesh.geometry.dim)
        self.A.setNearNullSpace(PETSc.NullSpace().create(vectors=self.rigid_modes(), comm=self.mesh.comm))
        free = self._null_space()
        if free:
            self.A.setNullSpace(PETSc.NullSpace().create(vectors=free, comm=self.mesh.comm))
        self._null = free or []
        self.ksp.setOperators(self.A)
        self.ksp.setFromOptions()

    def solve(self, step: int | str = "-") -> NewtonInfo:
        """Newton on R(u) = 0 from the current u; raises MechanicsError naming ``step`` on failure."""
        t0 = time.perf_counter()
        x = compat.petsc_vec(self.u)
        self._jacobian()
        r0 = self._residual()
        r, r_last = r0, None
        target = max(self.atol, self.rtol * max(r0, 1.0))
        du = self.A.createVecRight()
        it = krylov = 0
        while it < self.max_it and r > target:
            # a floating body's equilibria differ by rigid motions: loose steps would pick up a rotation
            eta = LINEAR_RTOL_FLOATING if self._floating else self._forcing(r, r_last, target)
            self.ksp.setTolerances(rtol=eta)
            self.ksp.solve(self.b, du)
            krylov += self.ksp.getIterationNumber()
            if self.ksp.getConvergedReason() < 0:
                raise MechanicsError(f"mechanics linear solve failed at time step {step} (Newton iteration "
                                     f"{it}, residual {r:.3e}: {reason_name(self.ksp.getConvergedReason())})")
            x0 = x.copy()
            step_len, r_new, decreased = 1.0, math.inf, False
            for _ in range(LINE_SEARCH_HALVINGS):          # backtracking on ||R||
                x.waxpy(-step_len, du, x0)
                self.u.x.scatter_forward()
                r_new = self._residual()
                decreased = np.isfinite(r_new) and r_new < r * (1 - 1e-4 * step_len) or r_new <= self.atol
                if decreased:
                    break
                step_len *= 0.5
            if not np.isfinite(r_new):
                raise MechanicsError(f"mechanics Newton diverged at time step {step}: residual {r_new} "
                                     f"after {it + 1} iterations (inverted elements?)")
            if not decreased:     # stalled: solve_growth takes a smaller piece of the increment instead
                raise MechanicsError(f"mechanics Newton stalled at time step {step}: no decrease of the residual "
                                     f"{r:.3e} (start {r0:.3e}) along Newton step {it + 1}, down to "
                                     f"{2 * step_len:.3g} of it")
            r_last, r = r, r_new
            it += 1
            if r > target or self._floating:    # a floating body: the free rigid modes of the solution's tangent
                free = [id(v) for v in self._null]
                self._jacobian()
                if [id(v) for v in self._null] != free:
                    r = self._residual()       # without the free modes of the new tangent
        if r > target:
            raise MechanicsError(f"mechanics Newton did not converge at time step {step}: residual {r:.3e} "
                                 f"(start {r0:.3e}) after {it} iterations")
        return NewtonInfo(it, float(r), time.perf_counter() - t0, len(self._null or []), krylov_iterations=krylov)

    @staticmethod
    def _forcing(r: float, r_last: float | None, target: float) -> float:
        """Linear tolerance of the next Newton step (Eisenstat-Walker choice 2): gamma (r / r_last)^alpha, at
        most EW_MAX (their safeguard, gamma eta_last^alpha > 0.1, cannot occur below it), and no tighter than
        needed to bring the residual to ``target``."""
        eta = EW_MAX if r_last is None else EW_GAMMA * (r / r_last) ** EW_ALPHA
        return float(min(EW_MAX, max(eta, 0.5 * target / r, 1e-12)))

    def solve_growth(self, theta_cells: np.ndarray, step: int | str = "-",
                     min_fraction: float = MIN_LOAD_FRACTION) -> NewtonInfo:
        """Equilibrium at the growth factor ``theta_cells`` (mesh-file order) from the last equilibrium.

        Where Newton fails (or stalls) on the whole growth increment, the increment is applied in load
        increments: the piece that failed is halved (u back at the last equilibrium), and doubled after a
        success. A failure on a piece smaller than ``min_fraction`` of the increment is the error.
        """
        t0 = time.perf_counter()
        start = self.theta.x.array.copy()
        target = compat.cell_values_to_function(self.theta.function_space, theta_cells).x.array.copy()
        u_good = self.u.x.array.copy()
        done, width, iterations, krylov, pieces = 0.0, 1.0, 0, 0, 0
        while done < 1.0:
            s = min(1.0, done + width)
            self.theta.x.array[:] = target if s == 1.0 else start + s * (target - start)
            try:
                info = self.solve(step)
            except MechanicsError as exc:
                self.u.x.array[:] = u_good
                width = (s - done) / 2           # half the piece that failed (the last one may be short)
                if width < min_fraction:
                    raise MechanicsError(f"{exc}; also with the growth increment split into pieces of "
                                         f"{2 * width:.3g}") from None
                log.warning("mechanics at time step %s: Newton failed from %.3g to %.3g of the growth "
                            "increment (%s); trying pieces of %.3g", step, done, s, exc, width)
                continue
            iterations += info.iterations
            krylov += info.krylov_iterations
            pieces += 1
            done, u_good = s, self.u.x.array.copy()
            width = min(2 * width, 1.0)
        return NewtonInfo(iterations, info.residual, time.perf_counter() - t0, info.null_modes, pieces, krylov)

    # ---------------------------------------------------------------- post-processing
    def J_cells(self) -> np.ndarray | None:
        """Cell means of J = det F in mesh-file order (rank 0)."""
        return compat.function_to_cell_values(cellwise.cell_means(self.mesh, ufl.det(self.F()), self.qd))

    def current_volume(self) -> float:
        return cellwise.integral(self.mesh, ufl.det(self.F()), self.qd)

    def displacement_at(self):
        """Callable x (n, 3) -> u(x) (n, 3), e.g. for remodelling the trees; points outside the
        mesh (vessels on the boundary) take the displacement of the nearest dof. Collective under
        MPI: every rank gets every point's value (from the rank whose cells hold it)."""
        from scipy.spatial import cKDTree

        d = self.mesh.geometry.dim
        comm = self.mesh.comm
        n_owned = self.V.dofmap.index_map.size_local
        udofs = self.u.x.array.reshape(-1, d)[:n_owned]
        nearest = cKDTree(self.V.tabulate_dof_coordinates()[:n_owned, :d])

        def u(x):
            pts = np.zeros((len(x), 3))
            pts[:, :d] = np.asarray(x, float)[:, :d]
            vals = compat.eval_at_points(self.u, pts).reshape(len(x), d)
            found = np.isfinite(vals).all(axis=1)
            if comm.size > 1:           # each point from the lowest rank that holds it
                owner = np.where(found, comm.rank, comm.size).astype(np.int64)
                comm.Allreduce(MPI.IN_PLACE, owner, op=MPI.MIN)
                vals = np.where((owner == comm.rank)[:, None], vals, 0.0)
                comm.Allreduce(MPI.IN_PLACE, vals, op=MPI.SUM)
                found = owner < comm.size
            miss = np.flatnonzero(~found)
            if len(miss):               # outside every cell: the globally nearest dof
                dist, k = nearest.query(pts[miss, :d]) if n_owned else (np.full(len(miss), np.inf), None)
                near = udofs[k] if n_owned else np.zeros((len(miss), d))
                best = np.array(dist, dtype=float)
                if comm.size > 1:       # buffer reduction: a pickled allreduce of arrays has no MIN
                    comm.Allreduce(MPI.IN_PLACE, best, op=MPI.MIN)
                take = np.where((dist == best)[:, None], near, 0.0)
                count = (dist == best).astype(float)
                if comm.size > 1:
                    comm.Allreduce(MPI.IN_PLACE, take, op=MPI.SUM)
                    comm.Allreduce(MPI.IN_PLACE, count, op=MPI.SUM)
                vals[miss] = take / count[:, None]
            out = np.zeros((len(x), 3))
            out[:, :d] = vals
            return out
        return u
