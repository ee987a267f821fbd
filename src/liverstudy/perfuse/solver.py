"""Linear solves of the perfusion system: MUMPS where small, CG + AMG where large.

The iterative default is CG preconditioned by GAMG on the whole blocked system (block
size 3: the three pressures of a node are aggregated together and the near-null space
is one constant per compartment), which handles the strong pointwise beta coupling.
Unsmoothed aggregation: its setup is 10x cheaper than smoothed aggregation's on the blocked
P2 matrix, for one more iteration. One SSOR sweep per level: Chebyshev's eigenvalue estimate
made the preconditioner indefinite on liver coefficients, and two sweeps cost 16-25 % more
time for a quarter fewer iterations (liver at 0.17, 0.41 and 1.72 M dofs). ``fieldsplit``
is CG with a symmetric block Gauss-Seidel preconditioner, one GAMG per compartment (cheaper
per iteration, about twice the iterations). ``hypre`` is BoomerAMG on the whole blocked system
(unknown-based: PETSc passes the block size as hypre's number of functions), HMIS coarsening with
ext+i interpolation, strength threshold 0.7 as for 3D problems, one aggressive level: its CG
iterations stay nearly flat under refinement (liver P2, lumped, 0.41-5.31 M dofs: 19, 20, 21, 22
against GAMG's 19, 23, 36, 78) at about twice GAMG's cost per iteration; ``auto`` takes it from
``hypre_min_dofs`` on. Every solve checks the true residual; failure raises :class:`SolverError`
naming the solver, residual and iterations.

Repeated solves with a changing operator (the growth loop: K_micro pulled back by F) may
keep the AMG hierarchy of an earlier operator (``reuse_factor`` > 0): it stays a symmetric
positive definite preconditioner, so CG still converges to the same tolerance, and it is set
up again once a solve needs more than ``reuse_factor`` x the iterations of the solve right
after its setup, or at once if a solve with it fails.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc

from ..fem.ksp import reason_name

DIRECT = {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"}
GAMG = {"ksp_type": "cg", "pc_type": "gamg", "pc_gamg_type": "agg", "pc_gamg_agg_nsmooths": 0,
        "pc_gamg_threshold": 0.01, "mg_levels_ksp_type": "richardson", "mg_levels_pc_type": "sor",
        "mg_levels_ksp_max_it": 1}


def fieldsplit(n: int) -> dict:
    """CG with symmetric block Gauss-Seidel over n compartments, one GAMG each."""
    return {"ksp_type": "cg", "pc_type": "fieldsplit", "pc_fieldsplit_type": "symmetric_multiplicative",
            "pc_fieldsplit_block_size": n,
            **{f"fieldsplit_{i}_{k}": v for i in range(n) for k, v in GAMG.items() if k != "ksp_type"},
            **{f"fieldsplit_{i}_ksp_type": "preonly" for i in range(n)}}


HYPRE = {"ksp_type": "cg", "pc_type": "hypre", "pc_hypre_type": "boomeramg",
         "pc_hypre_boomeramg_coarsen_type": "HMIS", "pc_hypre_boomeramg_interp_type": "ext+i",
         "pc_hypre_boomeramg_strong_threshold": 0.7, "pc_hypre_boomeramg_P_max": 4,
         "pc_hypre_boomeramg_agg_nl": 1, "pc_hypre_boomeramg_relax_type_all": "symmetric-SOR/Jacobi"}


FIELDSPLIT = fieldsplit(3)
PRECONDITIONERS = {"gamg": GAMG, "fieldsplit": FIELDSPLIT, "hypre": HYPRE}


def has_hypre() -> bool:
    """Whether this PETSc was built with hypre (Debian's is, on Debian 12 and 13)."""
    return bool(PETSc.Sys.hasExternalPackage("hypre"))


def preconditioner(name: str, n_compartments: int, n_dofs: int = 0, hypre_min_dofs: int = 2_000_000) -> dict:
    """The options of ``perfusion.preconditioner`` for a system of n_compartments pressures per node
    (``auto``: hypre from ``hypre_min_dofs`` dofs on, where PETSc has it, else gamg)."""
    if name == "auto":
        name = "hypre" if n_dofs >= hypre_min_dofs and has_hypre() else "gamg"
    if name not in PRECONDITIONERS:
        raise ValueError(f"perfusion.preconditioner must be one of auto, {', '.join(PRECONDITIONERS)}, "
                         f"got {name!r}")
    if name == "hypre" and not has_hypre():
        raise ValueError("perfusion.preconditioner: hypre, but this PETSc was built without hypre; "
                         "use gamg or fieldsplit")
    return fieldsplit(n_compartments) if name == "fieldsplit" else PRECONDITIONERS[name]


class SolverError(RuntimeError):
    """The linear solver failed; the message names the solver, the residual and the iterations."""


@dataclass
class SolveInfo:
    method: str               # "direct" or "iterative"
    description: str          # e.g. "cg/gamg" or "preonly/lu(mumps)"
    iterations: int
    residual: float           # true relative residual ||b - A x|| / ||b||
    seconds: float
    n_dofs: int
    setup_seconds: float = 0.0   # preconditioner setup (factorisation, AMG hierarchy) within ``seconds``
    reused: bool = False         # the preconditioner of an earlier operator served this solve


def choose(method: str, n_dofs: int, direct_max_dofs: int) -> str:
    if method == "auto":
        return "direct" if n_dofs <= direct_max_dofs else "iterative"
    if method not in ("direct", "iterative"):
        raise ValueError(f"perfusion.solver must be auto, direct or iterative, got {method!r}")
    return method


class LinearSolver:
    """A KSP configured once (options under its own prefix) and reused for every solve."""

    _count = 0

    def __init__(self, comm, method: str, rtol: float = 1e-10, max_it: int = 1000,
                 petsc_options: dict | None = None, block_size: int = 3, base: dict | None = None,
                 reuse_factor: float = 0.0, warm_start: bool = False, names: tuple[str, ...] | None = None):
        if reuse_factor < 0:
            raise ValueError(f"perfusion.reuse_preconditioner must be >= 0, got {reuse_factor}")
        LinearSolver._count += 1
        self.prefix = f"liverstudy_{LinearSolver._count}_"
        self.method, self.rtol, self.max_it, self.block_size = method, rtol, max_it, block_size
        self.names = names or (("supply", "micro", "drain") if block_size == 3 else None)
        self.reuse_factor = reuse_factor if method == "iterative" else 0.0
        self.warm_start = warm_start and method == "iterative"     # x on entry is the initial guess
        self._setup_iterations = None     # iterations of the solve right after the last setup; None: set up next
        opts = dict(base if base is not None else (DIRECT if method == "direct" else GAMG))
        if method == "iterative":
            opts.update(ksp_rtol=rtol, ksp_atol=0.0, ksp_max_it=max_it, ksp_norm_type="unpreconditioned")
        opts.update(petsc_options or {})
        self.options = opts
        self.ksp = PETSc.KSP().create(comm)
        self.ksp.setOptionsPrefix(self.prefix)
        db = PETSc.Options()
        for k, v in opts.items():
            db[f"{self.prefix}{k}"] = v if not isinstance(v, bool) else str(v).lower()
        self.ksp.setFromOptions()
        self._nullspace = None

    def set_near_nullspace(self, A: PETSc.Mat) -> None:
        """One constant vector per block component (GAMG's coarse space)."""
        bs = self.block_size
        vecs = []
        for i in range(bs):
            v = A.createVecRight()
            arr = v.getArray()
            arr[:] = 0.0
            arr[i::bs] = 1.0
            v.setArray(arr)
            vecs.append(v)
        ns = PETSc.NullSpace().create(vectors=vecs, comm=A.getComm())
        A.setNearNullSpace(ns)
        self._nullspace = (ns, vecs)

    def solve(self, A: PETSc.Mat, b: PETSc.Vec, x: PETSc.Vec) -> SolveInfo:
        """x = A^-1 b (x on entry is the initial guess of an iterative solver with ``warm_start``)."""
        t0 = time.perf_counter()
        check_diagonal(A, self.block_size, self.names)
        if A.getBlockSize() != self.block_size:
            A.setBlockSize(self.block_size)
        reuse = self._setup_iterations is not None
        x0 = x.copy() if reuse else None
        its, reason, setup_s = self._run(A, b, x, reuse)
        if reuse and reason < 0:              # the old hierarchy no longer serves: set up and solve again
            x0.copy(x)
            reuse = False
            its, reason, setup_s = self._run(A, b, x, reuse)
        if x0 is not None:
            x0.destroy()
        if not reuse:
            self._setup_iterations = its if self.reuse_factor > 0 else None
        elif its > self.reuse_factor * max(self._setup_iterations, 1):
            self._setup_iterations = None
        res = true_residual(A, b, x)
        pc = self.ksp.getPC()
        desc = f"{self.ksp.getType()}/{pc.getType()}"
        if pc.getType() == "lu":
            desc += f"({pc.getFactorSolverType()})"
        info = SolveInfo(self.method, desc, int(its), float(res), time.perf_counter() - t0,
                         int(A.getSize()[0]), setup_s, reuse)
        limit = max(1e3 * self.rtol, 1e-8) if self.method == "iterative" else 1e-8
        if reason < 0 or not np.isfinite(res) or res > limit:
            self._setup_iterations = None
            why = reason_name(reason)
            raise SolverError(f"perfusion solver {desc} failed ({why}) after {its} iterations: "
                              f"relative residual {res:.3e} (tolerance {self.rtol:.1e}, "
                              f"limit {limit:.1e}); see perfusion.solver / perfusion.petsc_options")
        return info

    def _run(self, A: PETSc.Mat, b: PETSc.Vec, x: PETSc.Vec, reuse: bool) -> tuple[int, int, float]:
        """One KSP solve: iterations, converged reason, seconds of preconditioner setup."""
        if self.method == "iterative" and not reuse and self.options.get("pc_type") != "hypre":
            self.set_near_nullspace(A)
        self.ksp.setOperators(A)
        self.ksp.setFromOptions()
        self.ksp.getPC().setReusePreconditioner(reuse)      # (KSP.setReusePreconditioner: petsc4py >= 3.19)
        self.ksp.setInitialGuessNonzero(self.warm_start)
        t0 = time.perf_counter()
        self.ksp.setUp()
        setup_s = time.perf_counter() - t0
        self.ksp.solve(b, x)
        return self.ksp.getIterationNumber(), self.ksp.getConvergedReason(), setup_s

    def destroy(self) -> None:
        self.ksp.destroy()
        db = PETSc.Options()
        for k in self.options:
            db.delValue(f"{self.prefix}{k}")


def true_residual(A: PETSc.Mat, b: PETSc.Vec, x: PETSc.Vec) -> float:
    """||b - A x|| / ||b|| (||b - A x|| where b = 0)."""
    r = b.duplicate()
    A.mult(x, r)
    r.aypx(-1.0, b)
    bnorm = b.norm()
    res = r.norm() / bnorm if bnorm > 0 else r.norm()
    r.destroy()
    return res


def check_diagonal(A: PETSc.Mat, block_size: int = 3, names: tuple[str, ...] | None = None) -> None:
    """A zero diagonal entry means a dof where a compartment (``names``, one per block component) has no
    permeability and no coupling."""
    diag = A.getDiagonal()
    arr = np.abs(diag.getArray())
    diag.destroy()
    zero = np.flatnonzero(arr == 0.0)
    n = A.getComm().tompi4py().allreduce(len(zero)) if A.getComm().getSize() > 1 else len(zero)
    if n:
        comps = sorted({names[i % block_size] for i in zero}) if names and len(zero) else []
        raise SolverError(f"perfusion matrix has {n} zero diagonal entries"
                          f"{' (compartment ' + ', '.join(comps) + ')' if comps else ''}: cells where "
                          "K and beta of a compartment vanish (no lower-hierarchy vessels in the AV); "
                          "increase homogenization.av_radius or homogenization.r_thresh")
