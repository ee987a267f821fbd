"""The perfusion step: manufactured solutions, exact uniform states, mass balance, solvers, files."""
import subprocess
from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse
import ufl
import xarray as xr
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx
import dolfinx.fem
import dolfinx.mesh
from conftest import BIN, clean_mpi_env
from liverstudy.fem import cellwise, compat
from liverstudy.io.coefficients_files import FIELDS as COEFF_FIELDS
from liverstudy.io.mesh_files import write_mesh
from liverstudy.mesh import generate
from liverstudy.mesh.domain import Mesh
from liverstudy.homogenize.coefficients import Coefficients, validate, with_beta_floor
from liverstudy.perfuse.forms import UFLCoefficients, bilinear_form, linear_form
from liverstudy.perfuse.lumped import LumpedSystem
from liverstudy.perfuse.postprocess import boundary_cells, darcy_velocities
from liverstudy.perfuse.problem import PerfusionProblem
from liverstudy.perfuse import solver as solver_module
from liverstudy.perfuse.solver import LinearSolver, SolverError


# --------------------------------------------------------------------------- manufactured solutions

def _exact(x, d):
    z = x[2] if d == 3 else 0
    p = (1 + ufl.sin(ufl.pi * x[0]) * ufl.cos(ufl.pi * x[1]) + 0.5 * z,
         ufl.cos(x[0] + 2 * x[1] - z),
         ufl.exp(0.5 * x[0] * x[1]) - z * z)
    if d == 2:
        K = [ufl.as_matrix([[2 + ufl.sin(x[0]), 0.5], [0.5, 1 + x[1] ** 2]]),
             ufl.as_matrix([[0.3, 0.1 * x[0]], [0.1 * x[0], 0.2 + x[1]]]),
             ufl.as_matrix([[1 + x[0] * x[1], -0.4], [-0.4, 1.5]])]
    else:
        K = [ufl.as_matrix([[2 + x[0], 0.3, 0.1], [0.3, 1.5 + x[1] ** 2, 0.2], [0.1, 0.2, 1 + x[2]]]),
             ufl.as_matrix([[0.3, 0.05 * x[0], 0], [0.05 * x[0], 0.2 + x[1], 0.02], [0, 0.02, 0.25]]),
             ufl.as_matrix([[1 + x[0] * x[1], -0.4, 0], [-0.4, 1.5, 0.3 * x[2]], [0, 0.3 * x[2], 2.0]])]
    beta_s, beta_d, beta_out = 1 + x[0], 2 + x[1], 0.5 + x[0] * x[1]
    return p, K, beta_s, beta_d, beta_out


def _mms_errors(d, n, degree, lumped=False):
    mesh = (dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, n, n) if d == 2
            else dolfinx.mesh.create_unit_cube(MPI.COMM_WORLD, n, n, n))
    x = ufl.SpatialCoordinate(mesh)
    p, K, bs, bd, bo = _exact(x, d)
    c = UFLCoefficients(K=tuple(K), beta_supply=(bs,), beta_drain=(bd,), beta_out=(bo,), p_out=(0.0,),
                        source_in=(0.0,))
    f = (-ufl.div(K[0] * ufl.grad(p[0])) + bs * (p[0] - p[1]),
         -ufl.div(K[1] * ufl.grad(p[1])) + bs * (p[1] - p[0]) + bd * (p[1] - p[2]),
         -ufl.div(K[2] * ufl.grad(p[2])) + bd * (p[2] - p[1]) + bo * p[2])
    nrm = ufl.FacetNormal(mesh)
    g = tuple(ufl.dot(K[i] * ufl.grad(p[i]), nrm) for i in range(3))
    qd = 2 * degree + 4
    dx = compat.ufl_mesh_measure(mesh, qd)
    ds = ufl.Measure("ds", domain=mesh, metadata={"quadrature_degree": qd})
    P = compat.pressure_space(mesh, degree)
    L = dolfinx.fem.form(linear_form(P, c, dx, f=f, g=g, ds=ds))
    if lumped:
        A = LumpedSystem(P, c, degree, dx).assemble()
    else:
        A = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(bilinear_form(P, c, dx)))
        A.assemble()
    b = dolfinx.fem.petsc.assemble_vector(L)
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    ph = dolfinx.fem.Function(P)
    LinearSolver(mesh.comm, "direct").solve(A, b, compat.petsc_vec(ph))
    ph.x.scatter_forward()
    e = [ph[i] - p[i] for i in range(3)]
    l2 = np.sqrt(sum(cellwise.integral(mesh, ei * ei, 2 * degree + 6) for ei in e))
    h1 = np.sqrt(sum(cellwise.integral(mesh, ufl.inner(ufl.grad(ei), ufl.grad(ei)), 2 * degree + 6) for ei in e))
    wh = darcy_velocities(ph, c)                      # the post-processed Darcy velocities w_i = -K_i grad p_i
    we = [wh[f"w_{name}"] + K[i] * ufl.grad(p[i]) for i, name in enumerate(("supply", "micro", "drain"))]
    w_l2 = np.sqrt(sum(cellwise.integral(mesh, ufl.inner(w, w), 2 * degree + 6) for w in we))
    return l2, h1, w_l2


@pytest.mark.parametrize("d, degree, sizes", [(2, 1, (4, 8, 16)), (2, 2, (4, 8, 16)),
                                              (3, 1, (3, 6, 12)), (3, 2, (2, 4, 8))],
                         ids=["P1-triangles", "P2-triangles", "P1-tetrahedra", "P2-tetrahedra"])
def test_manufactured_solution_converges_at_the_optimal_rates(d, degree, sizes):
    """Anisotropic, varying K_i and beta_i, full coupling: L2 rate p+1 and H1 rate p (+-0.2); the Darcy
    velocities against -K grad p of the exact solution at rate p (+-0.25)."""
    errs = np.array([_mms_errors(d, n, degree) for n in sizes])
    rates = np.log(errs[:-1] / errs[1:]) / np.log(np.array(sizes[1:]) / np.array(sizes[:-1]))[:, None]
    print(f"d={d} P{degree} L2, H1 rates {rates.round(3).tolist()}")
    assert abs(rates[-1, 0] - (degree + 1)) < 0.2, rates
    assert abs(rates[-1, 1] - degree) < 0.2, rates
    assert abs(rates[-1, 2] - degree) < 0.25, rates
    assert np.all(np.diff(errs[:, 0]) < 0)


@pytest.mark.parametrize("d, degree, sizes, l2_rate, h1_rate",
                         [(2, 1, (4, 8, 16), 2, 1), (3, 1, (3, 6, 12), 2, 1), (2, 2, (8, 16, 32), 2, 1)],
                         ids=["P1-triangles", "P1-tetrahedra", "P2-triangles"])
def test_lumped_zeroth_order_terms_keep_p1_rates_and_cost_p2_one_order(d, degree, sizes, l2_rate, h1_rate):
    """perfusion.mass_lumping on the manufactured solution: P1 keeps L2 rate 2 and H1 rate 1; P2 drops to
    the same orders (the lumped rule is exact for linear functions only), which the schema states."""
    errs = np.array([_mms_errors(d, n, degree, lumped=True) for n in sizes])
    rates = np.log(errs[:-1] / errs[1:]) / np.log(np.array(sizes[1:]) / np.array(sizes[:-1]))[:, None]
    print(f"lumped d={d} P{degree} L2, H1 rates {rates.round(3).tolist()}")
    assert abs(rates[-1, 0] - l2_rate) < 0.2, rates
    assert abs(rates[-1, 1] - h1_rate) < 0.2, rates


@pytest.mark.parametrize("d, vertex, edge", [(2, 1 / 19, 16 / 57), (3, 1 / 36, 4 / 27)],
                         ids=["triangle", "tetrahedron"])
def test_lumped_weights_of_one_p2_cell_are_the_hrz_fractions_of_its_volume(tmp_path, d, vertex, edge):
    """HRZ lumping of the P2 mass matrix by hand: diag(M) = |e| (1/30, 8/45) on triangles and (1/70, 8/105)
    on tetrahedra, scaled to sum |e|; with g = 2.5 every weight is 2.5 times that."""
    pts = np.array([[0.1, 0.0, 0.0], [1.3, 0.2, 0.0], [0.4, 0.9, 0.0], [0.3, 0.2, 0.7]])[: d + 1, :d]
    cells = np.arange(d + 1)[None, :]
    facets = np.array([np.delete(cells[0], i) for i in range(d + 1)])
    write_mesh(Mesh(pts, cells, facets), tmp_path / "mesh.msh", {})
    mesh = compat.read_mesh(tmp_path / "mesh.xdmf")
    P = compat.pressure_space(mesh, 2)
    K = ufl.Identity(d)
    c = UFLCoefficients(K=(K, K, K), beta_supply=(1.0,), beta_drain=(1.0,), beta_out=(1.0,), p_out=(0.0,),
                        source_in=(1.0,))
    system = LumpedSystem(P, c, 2, compat.ufl_mesh_measure(mesh, 4))
    vol = abs(np.linalg.det(pts[1:] - pts[0])) / (2 if d == 2 else 6)
    w = system.weights(2.5, compat.ufl_mesh_measure(mesh, 4))
    geo = mesh.geometry.x[:, :d]
    nodes = system.V.tabulate_dof_coordinates()[:, :d]
    at_vertex = np.array([np.min(np.linalg.norm(geo - x, axis=1)) < 1e-12 for x in nodes])
    assert at_vertex.sum() == d + 1
    assert np.allclose(w[at_vertex], 2.5 * vertex * vol, rtol=1e-12)
    assert np.allclose(w[~at_vertex], 2.5 * edge * vol, rtol=1e-12)


def test_lumped_matrix_is_the_stiffness_plus_the_hand_built_nodal_couplings(disk):
    """A_lumped - (the blocked stiffness-only form) = per node [[ws, -ws, 0], [-ws, ws+wd, -wd], [0, -wd, wd+wo]],
    and it stores a third of the consistent matrix's non-zeros."""
    mesh_np, xdmf, _ = disk
    mesh = compat.read_mesh(xdmf)
    c = _random(mesh_np, seed=4)
    lumped = PerfusionProblem(mesh, c, K_MICRO, degree=2, solver="direct", mass_lumping=True)
    consistent = PerfusionProblem(mesh, c, K_MICRO, degree=2, solver="direct")
    lumped.assemble()
    consistent.assemble()
    uc = consistent.coefficients
    no_zeroth_order = replace(uc, beta_supply=(0.0,), beta_drain=(0.0,), beta_out=(0.0,))
    stiff = dolfinx.fem.form(bilinear_form(consistent.P, no_zeroth_order, compat.ufl_mesh_measure(mesh, 4)))
    S = dolfinx.fem.petsc.assemble_matrix(stiff)
    S.assemble()
    to_scipy = lambda M: scipy.sparse.csr_matrix(M.getValuesCSR()[::-1], shape=M.getSize())
    D = (to_scipy(lumped.A) - to_scipy(S)).toarray()
    w = lumped.lumped.w
    n = len(w["supply"][0])
    ws, wd, wo = w["supply"][0], w["drain"][0], w["out"][0]
    want = np.zeros_like(D)
    r = 3 * np.arange(n)
    for (i, j), val in {(0, 0): ws, (0, 1): -ws, (1, 0): -ws, (1, 1): ws + wd, (1, 2): -wd, (2, 1): -wd,
                        (2, 2): wd + wo}.items():
        want[r + i, r + j] = val
    assert np.abs(D - want).max() < 1e-12 * np.abs(want).max()
    assert np.isclose(ws.sum(), np.sum(c.beta_supply * mesh_np.cell_volumes()), rtol=1e-12)
    nnz = lumped.A.getInfo()["nz_used"] / consistent.A.getInfo()["nz_used"]
    assert 0.3 < nnz < 0.4, nnz


# --------------------------------------------------------------------------- meshes with coefficient arrays

@pytest.fixture(scope="module")
def disk(tmp_path_factory):
    d = tmp_path_factory.mktemp("pdisk")
    mesh = generate.disk(5.0, 0.5)
    write_mesh(mesh, d / "mesh.msh", {})
    return mesh, d / "mesh.xdmf", d


K_MICRO = 1 / 180      # mm^3 s kg^-1


def _uniform(m, dim, theta=0.3, bs=2.0, bd=3.0, bo=4.0, p_out=0.1, K=0.7):
    I = np.broadcast_to(K * np.eye(dim), (m, dim, dim)).copy()
    full = lambda v: np.full(m, float(v))
    return Coefficients(K_supply=I, K_drain=I.copy(), beta_supply=full(bs), beta_drain=full(bd),
                        beta_out=full(bo), p_out=full(p_out), source_in=full(theta))


def _random(mesh, seed=1):
    rng = np.random.default_rng(seed)
    m, d = len(mesh.cells), mesh.dim
    A = rng.normal(size=(m, d, d))
    K = np.einsum("mij,mkj->mik", A, A) + 0.05 * np.eye(d)
    xc = mesh.centroids()
    out_region = (xc[:, 1] < -2.0).astype(float)
    return Coefficients(K_supply=K, K_drain=0.5 * K, beta_supply=rng.uniform(1, 20, m),
                        beta_drain=rng.uniform(1, 20, m), beta_out=50.0 * out_region,
                        p_out=0.05 * out_region, source_in=np.exp(-(xc ** 2).sum(1)))


@pytest.mark.parametrize("lumping", [False, True], ids=["consistent", "lumped"])
def test_uniform_source_and_sink_give_the_exact_uniform_pressures(disk, lumping):
    """theta, beta constant: p_d = p_out + theta/beta_out, p_m = p_d + theta/beta_d, p_s = p_m + theta/beta_s."""
    mesh_np, xdmf, _ = disk
    mesh = compat.read_mesh(xdmf)
    c = _uniform(len(mesh_np.cells), 2)
    prob = PerfusionProblem(mesh, c, 0.01, degree=2, solver="direct", mass_lumping=lumping)
    prob.solve()
    p_d = 0.1 + 0.3 / 4.0
    p_m = p_d + 0.3 / 3.0
    p_s = p_m + 0.3 / 2.0
    cells = prob.cell_results()
    for name, want in (("p_supply", p_s), ("p_micro", p_m), ("p_drain", p_d)):
        assert np.abs(cells[name] - want).max() < 1e-12
    assert np.abs(cells["q_supply"] - 0.3).max() < 1e-12
    assert np.abs(cells["q_drain"] + 0.3).max() < 1e-12
    assert np.abs(cells["q_micro"]).max() < 1e-12
    assert np.abs(cells["w_supply_magnitude"]).max() < 1e-11


@pytest.mark.parametrize("lumping", [False, True], ids=["consistent", "lumped"])
@pytest.mark.parametrize("solver", ["direct", "iterative"])
def test_mass_balance_holds_to_solver_tolerance_on_a_nonuniform_case(disk, solver, lumping):
    """int theta_in = int beta_out (p_drain - p_out), outflow only in part of the domain (lumped: both sums
    with the lumped rule, as the system integrates them)."""
    mesh_np, xdmf, _ = disk
    mesh = compat.read_mesh(xdmf)
    prob = PerfusionProblem(mesh, _random(mesh_np), K_MICRO, degree=2, solver=solver, rtol=1e-11,
                            mass_lumping=lumping)
    info = prob.solve()
    mb = prob.mass_balance()
    assert info.method == solver
    assert mb["inflow"] == pytest.approx(float(np.sum(np.exp(-(mesh_np.centroids() ** 2).sum(1))
                                                      * mesh_np.cell_volumes())), rel=1e-12)
    assert abs(mb["mass_balance_relative"]) < (1e-12 if solver == "direct" else 1e-9)
    q = prob.cell_results()
    # sum_i q_i = 0 pointwise (paper: consistent with beta_ik = beta_ki)
    assert np.abs(q["q_supply"] + q["q_micro"] + q["q_drain"]).max() < 1e-12 * np.abs(q["q_supply"]).max()


def test_iterative_and_direct_solutions_agree(disk):
    mesh_np, xdmf, _ = disk
    mesh = compat.read_mesh(xdmf)
    c = _random(mesh_np, seed=3)
    res = {}
    for solver, pre in (("direct", "gamg"), ("iterative", "gamg"), ("iterative", "fieldsplit"),
                        ("iterative", "hypre")):
        prob = PerfusionProblem(mesh, c, K_MICRO, degree=1, solver=solver, preconditioner=pre, rtol=1e-12,
                                max_it=5000)
        info = prob.solve()
        assert info.description == ("preonly/lu(mumps)" if solver == "direct" else f"cg/{pre}")
        res[(solver, pre)] = prob.p.x.array.copy()
    ref = res[("direct", "gamg")]
    for k, v in res.items():
        assert np.abs(v - ref).max() < 1e-8 * np.abs(ref).max(), k


def test_non_convergence_is_an_error_naming_solver_residual_and_iterations(disk):
    mesh_np, xdmf, _ = disk
    mesh = compat.read_mesh(xdmf)
    prob = PerfusionProblem(mesh, _random(mesh_np), K_MICRO, degree=1, solver="iterative", max_it=2)
    with pytest.raises(SolverError, match=r"cg/gamg.*after 2 iterations: relative residual"):
        prob.solve()


def test_auto_takes_hypre_from_hypre_min_dofs_on(disk):
    def pc(dofs):
        return solver_module.preconditioner("auto", 3, dofs, hypre_min_dofs=1_500_000)["pc_type"]
    assert [pc(1_499_999), pc(1_500_000), pc(4_000_000)] == ["gamg", "hypre", "hypre"]
    # the problem counts its own dofs for the choice
    mesh_np, xdmf, _ = disk
    mesh = compat.read_mesh(xdmf)
    c = _random(mesh_np, seed=4)
    used = []
    for offset in (1, 0):
        n = PerfusionProblem(mesh, c, K_MICRO, degree=1, solver="iterative").n_dofs
        prob = PerfusionProblem(mesh, c, K_MICRO, degree=1, solver="iterative", preconditioner="auto",
                                hypre_min_dofs=n + offset)
        used.append(prob.solve().description)
    assert used == ["cg/gamg", "cg/hypre"]


def test_hypre_on_a_petsc_without_it_is_refused_naming_the_key_and_auto_keeps_gamg(monkeypatch):
    monkeypatch.setattr(solver_module, "has_hypre", lambda: False)
    with pytest.raises(ValueError, match="perfusion.preconditioner: hypre, but this PETSc was built without"):
        solver_module.preconditioner("hypre", 3)
    assert solver_module.preconditioner("auto", 3, 10**8, 1000)["pc_type"] == "gamg"
    with pytest.raises(ValueError, match="must be one of auto, gamg, fieldsplit, hypre, got 'ml'"):
        solver_module.preconditioner("ml", 3)


def _toy_matrix(scale: float, n: int = 400):
    """A blocked SPD matrix (3 coupled chains) whose diagonal grows with ``scale``, as scipy CSR."""
    import scipy.sparse as sps
    chain = sps.diags([-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1])
    couple = np.array([[2.0, -1.3, 0.0], [-1.3, 3.1, -0.7], [0.0, -0.7, 1.9]])
    diag = sps.diags(np.repeat(scale * np.random.default_rng(0).uniform(0.5, 1.5, n), 3))
    return (sps.kron(chain, np.diag([1.0, 0.3, 2.0])) + 1e-3 * sps.kron(sps.eye(n), couple) + 1e-3 * diag).tocsr()


def test_a_kept_preconditioner_is_renewed_once_it_needs_too_many_iterations_or_fails():
    """One matrix refilled in place, as the growth loop does. The AMG of an easy operator (large diagonal) kept
    for a hard one costs more than 1.5 x its own iterations: the next solve sets it up again and needs what a
    fresh solver needs; with max_it below the kept one's count it fails and the same solve sets up and solves
    again. Every solution against scipy's direct solve."""
    from petsc4py import PETSc
    from scipy.sparse.linalg import spsolve
    rhs = np.sin(0.01 * np.arange(1200))
    first = _toy_matrix(3000.0)

    def run(solver, scales):
        A = PETSc.Mat().createAIJ(size=first.shape, csr=(first.indptr, first.indices, first.data))
        A.assemble()
        b, x = A.createVecRight(), A.createVecRight()
        b.setArray(rhs)
        out = []
        for scale in scales:
            M = _toy_matrix(scale)
            A.zeroEntries()
            for row in range(M.shape[0]):
                span = slice(M.indptr[row], M.indptr[row + 1])
                A.setValues(row, M.indices[span], M.data[span])
            A.assemble()
            x.set(0.0)
            info = solver.solve(A, b, x)
            ref = spsolve(M.tocsc(), rhs)
            assert np.abs(x.getArray() - ref).max() < 1e-8 * np.abs(ref).max()
            out.append(info)
        solver.destroy()
        return out

    fresh = run(LinearSolver(MPI.COMM_WORLD, "iterative", 1e-10, 1000), (1.0,))[0].iterations
    kept = run(LinearSolver(MPI.COMM_WORLD, "iterative", 1e-10, 1000, reuse_factor=1.5), (3000.0, 1.0, 1.0, 1.0))
    assert [i.reused for i in kept] == [False, True, False, True]
    easy, stale = kept[0].iterations, kept[1].iterations
    assert stale > 1.5 * easy and stale > fresh + 10
    assert kept[2].iterations == kept[3].iterations == fresh
    limit = (stale + fresh) // 2
    failed = run(LinearSolver(MPI.COMM_WORLD, "iterative", 1e-10, limit, reuse_factor=1.5), (3000.0, 1.0))
    assert [i.reused for i in failed] == [False, False] and failed[1].iterations == fresh


def _random_exchange(mesh, K: float, seed: int) -> Coefficients:
    """Uniform isotropic K on a DOLFINx mesh, random per-cell sources and exchange coefficients."""
    m = mesh.topology.index_map(3).size_global
    rng = np.random.default_rng(seed)
    return replace(_uniform(m, 3, K=K), source_in=rng.uniform(0.1, 1.0, m),
                   beta_supply=rng.uniform(1, 5, m), beta_drain=rng.uniform(1, 5, m))


@pytest.mark.parametrize("pre", ["gamg", "hypre"])
def test_repeated_solves_start_from_the_last_pressures_and_keep_the_amg_while_F_changes(pre):
    """The growth loop's use: F changes a little between solves; each solution equals a direct solve with the
    same F, the hierarchy set up at the first solve serves the next ones, and solving again for the same F
    from its own solution takes no iteration."""
    mesh = dolfinx.mesh.create_unit_cube(MPI.COMM_WORLD, 5, 5, 5)
    c = _random_exchange(mesh, K=0.2, seed=5)
    F = dolfinx.fem.Constant(mesh, np.eye(3))
    kept = PerfusionProblem(mesh, c, 0.3, degree=1, solver="iterative", F=F, reuse_preconditioner=1.5,
                            warm_start=True, preconditioner=pre)
    direct = PerfusionProblem(mesh, c, 0.3, degree=1, solver="direct", F=F)
    infos = []
    for shear in (0.0, 0.04, 0.08, 0.08):
        F.value[:] = np.array([[1.0 + shear, shear, 0.0], [0.0, 1.0, 0.5 * shear], [0.0, 0.0, 1.0 - shear]])
        infos.append(kept.solve())
        assert infos[-1].description == f"cg/{pre}"
        direct.solve()
        ref = direct.p.x.array
        assert np.abs(kept.p.x.array - ref).max() < 1e-7 * np.abs(ref).max()
    assert [i.reused for i in infos] == [False, True, True, True]
    assert infos[0].iterations > 5 and infos[-1].iterations == 0


def test_lumped_solves_follow_a_changing_F_like_a_fresh_problem_would():
    """The lumped system keeps its Mat and assembles only the pulled-back K_micro block again: after F changed,
    the pressures equal those of a problem created for that F."""
    mesh = dolfinx.mesh.create_unit_cube(MPI.COMM_WORLD, 4, 5, 3)
    c = _random_exchange(mesh, K=0.3, seed=8)
    F = dolfinx.fem.Constant(mesh, np.eye(3))
    kept = PerfusionProblem(mesh, c, 0.2, degree=2, solver="direct", F=F, mass_lumping=True)
    for shear in (0.0, 0.07):
        F.value[:] = np.array([[1.0 + shear, shear, 0.0], [0.0, 1.0, 0.6 * shear],
                               [0.1 * shear, 0.0, 1.0 - shear]])
        kept.solve()
    G = dolfinx.fem.Constant(mesh, np.array(F.value))
    fresh = PerfusionProblem(mesh, c, 0.2, degree=2, solver="direct", F=G, mass_lumping=True)
    fresh.solve()
    ref = fresh.p.x.array
    assert np.abs(kept.p.x.array - ref).max() < 1e-12 * np.abs(ref).max()
    unsheared = PerfusionProblem(mesh, c, 0.2, degree=2, solver="direct", mass_lumping=True)
    unsheared.solve()
    assert np.abs(unsheared.p.x.array - ref).max() > 1e-3 * np.abs(ref).max()


def test_reference_configuration_pulls_back_K_micro():
    """F = c I in 3D: J F^-1 K F^-T = c K, so the solution equals the one with K_micro scaled by c."""
    mesh = dolfinx.mesh.create_unit_cube(MPI.COMM_WORLD, 4, 4, 4)
    m = mesh.topology.index_map(3).size_global
    c = _uniform(m, 3, K=0.2)
    c = replace(c, source_in=np.linspace(0.1, 1.0, m))
    s = 1.3
    a = PerfusionProblem(mesh, c, 0.3, degree=1, solver="direct", F=s * ufl.Identity(3))
    a.solve()
    b = PerfusionProblem(mesh, c, 0.3 * s, degree=1, solver="direct")
    b.solve()
    assert np.abs(a.p.x.array - b.p.x.array).max() < 1e-12
    # identity F reproduces the current-configuration problem
    e = PerfusionProblem(mesh, c, 0.3, degree=1, solver="direct", F=ufl.Identity(3))
    e.solve()
    f = PerfusionProblem(mesh, c, 0.3, degree=1, solver="direct")
    f.solve()
    assert np.abs(e.p.x.array - f.p.x.array).max() < 1e-13


def test_doubling_the_inflow_doubles_q_supply(disk):
    """Linearity: with p_out = 0, theta_in -> 2 theta_in doubles every pressure and q."""
    mesh_np, xdmf, _ = disk
    mesh = compat.read_mesh(xdmf)
    c = _random(mesh_np)
    c = replace(c, p_out=np.zeros_like(c.p_out))
    one, two = (PerfusionProblem(mesh, cc, K_MICRO, degree=1, solver="direct")
                for cc in (c, c.scaled(source_in=2.0)))
    one.solve()
    two.solve()
    q1, q2 = one.cell_results()["q_supply"], two.cell_results()["q_supply"]
    assert np.abs(q2 - 2 * q1).max() < 1e-12 * np.abs(q1).max()


def test_boundary_cells_are_the_cells_with_an_exterior_facet():
    mesh = generate.disk(5.0, 1.0)
    on = boundary_cells(mesh.cells)
    # every boundary facet of the mesh file belongs to exactly one flagged cell
    fac = {tuple(sorted(f)) for f in mesh.facets}
    has = np.array([any(tuple(sorted(np.delete(c, i))) in fac for i in range(3)) for c in mesh.cells])
    assert np.array_equal(on, has) and 0 < on.sum() < len(on)


# --------------------------------------------------------------------------- validation and files

def test_validation_names_the_variable():
    c = _uniform(10, 2)
    validate(c, 10, 2)
    with pytest.raises(ValueError, match="another mesh"):
        validate(c, 11, 2)
    K = c.K_supply.copy()
    K[3] = [[1.0, 0.0], [0.0, -0.5]]
    with pytest.raises(ValueError, match="K_supply has a negative eigenvalue .* at cell 3"):
        validate(replace(c, K_supply=K), 10, 2)
    b = c.beta_drain.copy()
    b[4] = np.nan
    with pytest.raises(ValueError, match="beta_drain is not finite .* first cell 4"):
        validate(replace(c, beta_drain=b), 10, 2)
    with pytest.raises(ValueError, match="beta_out is zero everywhere"):
        validate(c.scaled(beta_out=0.0), 10, 2)


def _coefficients_file(path, mesh, c: Coefficients, attrs: dict | None = None):
    d = mesh.dim
    data = {k: ("cell", getattr(c, k)) for k in ("beta_supply", "beta_drain", "beta_out", "p_out", "source_in")}
    data.update(K_supply=(("cell", "i", "j"), c.K_supply), K_drain=(("cell", "i", "j"), c.K_drain),
                cell_volume=("cell", mesh.cell_volumes()),
                centroid=(("cell", "xyz"), np.pad(mesh.centroids(), ((0, 0), (0, 3 - d)))))
    xr.Dataset(data, attrs={"av_radius": 1.0, "r_thresh": 0.1, **(attrs or {})}).to_netcdf(path)
    assert set(COEFF_FIELDS) - {"sink_rate", "p_supply_bar", "p_drain_bar"} <= set(data)


@pytest.mark.parametrize("lumping", ["false", "true"], ids=["consistent", "lumped"])
def test_cli_writes_the_contract_and_mpi_matches_serial(disk, cli, tmp_path, lumping):
    mesh_np, _, d = disk
    coeff = tmp_path / "homogenized.nc"
    _coefficients_file(coeff, mesh_np, _random(mesh_np))
    serial = tmp_path / "serial" / "perfusion.nc"
    opts = ["--set", "perfusion.solver=iterative", "--set", f"perfusion.mass_lumping={lumping}"]
    cli("perfuse", *opts, "--mesh", d / "mesh.msh", "--coefficients", coeff, "--out", serial, check=True)
    par = tmp_path / "mpi" / "perfusion.nc"
    proc = subprocess.run(["mpirun", "-n", "2", str(BIN / "liverstudy"), "perfuse", *opts,
                           "--mesh", str(d / "mesh.msh"), "--coefficients", str(coeff), "--out", str(par)],
                          capture_output=True, text=True, env=clean_mpi_env())
    assert proc.returncode == 0, proc.stderr
    for suffix in (".nc", ".xdmf", ".h5", ".png"):
        assert serial.with_suffix(suffix).exists() and par.with_suffix(suffix).exists()
    a, b = xr.open_dataset(serial), xr.open_dataset(par)
    assert b.attrs["mpi_ranks"] == 2
    for v in ("p_supply", "p_micro", "p_drain", "q_supply", "q_drain", "w_supply_magnitude", "w_drain"):
        assert a[v].dims[0] == "cell" and a[v].shape[0] == len(mesh_np.cells)
        assert float(np.abs(a[v] - b[v]).max()) < 1e-7 * float(np.abs(a[v]).max()), v
    for k in ("total_inflow", "total_outflow", "mass_balance_relative", "solver_iterations", "solve_time_s"):
        assert k in a.attrs
    assert abs(a.attrs["mass_balance_relative"]) < 1e-8
    assert a["p_supply"].attrs["units"] == "kg mm-1 s-2"
    assert int(a["on_boundary"].sum()) == int(boundary_cells(mesh_np.cells).sum())


@pytest.mark.parametrize("break_it, message", [
    ("other_mesh", "another mesh"),
    ("negative_K", "K_drain has a negative eigenvalue"),
    ("nan", "source_in is not finite"),
])
def test_cli_bad_coefficients_fail_clearly_and_write_nothing(disk, cli, tmp_path, break_it, message):
    mesh_np, _, d = disk
    c = _random(mesh_np)
    mesh_for_file = mesh_np
    if break_it == "other_mesh":
        mesh_for_file = generate.disk(5.0, 0.8)
        c = _random(mesh_for_file)
    elif break_it == "negative_K":
        K = c.K_drain.copy()
        K[7] = -K[7]
        c = replace(c, K_drain=K)
    else:
        s = c.source_in.copy()
        s[2] = np.nan
        c = replace(c, source_in=s)
    coeff = tmp_path / "homogenized.nc"
    _coefficients_file(coeff, mesh_for_file, c)
    out = tmp_path / "out" / "perfusion.nc"
    proc = cli("perfuse", "--mesh", d / "mesh.msh", "--coefficients", coeff, "--out", out)
    assert proc.returncode == 1
    assert message in proc.stderr and "homogenized.nc" in proc.stderr
    assert not out.parent.exists() or not any(out.parent.iterdir())


def test_cells_without_lower_vessels_fail_without_and_follow_p_micro_with_the_beta_floor(disk):
    mesh_np, xdmf, _ = disk
    mesh = compat.read_mesh(xdmf)
    c = _random(mesh_np)
    empty = mesh_np.centroids()[:, 0] > 2.0          # no supplying vessels there
    K = c.K_supply.copy()
    K[empty] = 0.0
    c = replace(c, **{"K_supply": K, "beta_supply": np.where(empty, 0.0, c.beta_supply),
                             "source_in": np.where(empty, 0.0, c.source_in)})
    with pytest.raises(SolverError, match="zero diagonal entries .*compartment supply.*av_radius"):
        PerfusionProblem(mesh, c, K_MICRO, degree=1, solver="direct").solve()
    floored, counts = with_beta_floor(c, 1e-6)
    assert counts["beta_supply_floored_cells"] == int(empty.sum()) and counts["beta_drain_floored_cells"] == 0
    prob = PerfusionProblem(mesh, floored, K_MICRO, degree=1, solver="direct")
    prob.solve()
    assert abs(prob.mass_balance()["mass_balance_relative"]) < 1e-12
    cells = prob.cell_results()
    deep = mesh_np.centroids()[:, 0] > 3.5          # cells whose dofs see no supplying vessel
    assert np.abs(cells["p_supply"][deep] - cells["p_micro"][deep]).max() < 1e-3 * np.abs(cells["p_micro"]).max()


def test_the_perfusion_file_marks_the_cells_whose_av_holds_no_supplying_vessel(disk, cli, tmp_path):
    """supply_vessels = 0 exactly where beta_supply was 0 (supplied only through the floor), 1 elsewhere."""
    mesh_np, _, d = disk
    c = _random(mesh_np)
    empty = mesh_np.centroids()[:, 0] > 2.0
    c = replace(c, K_supply=np.where(empty[:, None, None], 0.0, c.K_supply),
                beta_supply=np.where(empty, 0.0, c.beta_supply), source_in=np.where(empty, 0.0, c.source_in))
    coeff = tmp_path / "homogenized.nc"
    _coefficients_file(coeff, mesh_np, c)
    out = tmp_path / "p" / "perfusion.nc"
    cli("perfuse", "--set", "perfusion.solver=direct", "--mesh", d / "mesh.msh", "--coefficients", coeff,
        "--out", out, check=True)
    with xr.open_dataset(out) as p:
        assert 0 < empty.sum() < len(empty)
        assert np.array_equal(p["supply_vessels"].values, (~empty).astype(np.int8))


# --------------------------------------------------------------------------- physical plausibility

def test_a_pressure_outside_the_trees_range_is_an_error_naming_compartment_and_key(disk):
    from liverstudy.perfuse.bounds import PerfusionError, PressureBounds
    mesh_np, xdmf, _ = disk
    mesh = compat.read_mesh(xdmf)
    free = PerfusionProblem(mesh, _random(mesh_np), K_MICRO, degree=1, solver="direct")
    free.solve()
    p = free.p.x.array.reshape(-1, 3)
    lo, hi = float(p.min()), float(p.max())
    wide = PressureBounds(lo + 0.3 * (hi - lo), hi - 0.3 * (hi - lo), 1.0)      # 0.4 span each side: room
    PerfusionProblem(mesh, _random(mesh_np), K_MICRO, degree=1, solver="direct", bounds=wide).solve()
    narrow = PressureBounds(lo + 0.3 * (hi - lo), hi - 0.3 * (hi - lo), 0.5)    # 0.2 each side: too little
    prob = PerfusionProblem(mesh, _random(mesh_np), K_MICRO, degree=1, solver="direct", bounds=narrow)
    message = (r"p_(supply|micro|drain) reaches .* kPa at x = \(.*\) mm, outside the possible pressures "
               r".*perfusion.pressure_tolerance = 0.5 x inflow factor 1")
    with pytest.raises(PerfusionError, match=message):
        prob.solve()
    assert narrow.low == pytest.approx(lo + 0.1 * (hi - lo)) and narrow.high == pytest.approx(hi - 0.1 * (hi - lo))


def test_cli_refuses_impossible_pressures_and_writes_nothing(disk, cli, tmp_path):
    mesh_np, _, d = disk
    coeff = tmp_path / "homogenized.nc"
    _coefficients_file(coeff, mesh_np, _random(mesh_np), {"tree_pressure_min": 0.0, "tree_pressure_max": 0.01})
    out = tmp_path / "out" / "perfusion.nc"
    proc = cli("perfuse", "--mesh", d / "mesh.msh", "--coefficients", coeff, "--out", out)
    assert proc.returncode == 1 and "outside the possible pressures" in proc.stderr
    assert "homogenization.av_radius" in proc.stderr
    assert not out.parent.exists() or not any(out.parent.iterdir())


def test_the_pressure_window_widens_with_the_inflow_factor():
    from liverstudy.perfuse.bounds import PressureBounds
    healthy = PressureBounds.of({"tree_pressure_min": 0.0, "tree_pressure_max": 0.4}, 1.0)
    assert (healthy.low, healthy.high) == pytest.approx((-0.4, 0.8))
    attrs = {"tree_pressure_min": -0.2, "tree_pressure_max": 0.4, "tree_inflow_factor": 3.0}
    tripled = PressureBounds.of(attrs, 0.5)
    assert (tripled.low, tripled.high) == pytest.approx((-0.2 - 0.9, 0.4 + 0.9))
    assert PressureBounds.of({"av_radius": 1.0}, 1.0) is None      # hand-made coefficients: nothing to check


def test_the_pull_back_is_J_F_inverse_K_F_inverse_transpose_under_shear():
    """F = I + gamma e1 (x) e2 (not symmetric, so F^-1 K F^-T and F^-T K F^-1 differ) against numpy."""
    from liverstudy.perfuse.forms import pulled_back
    mesh = dolfinx.mesh.create_unit_cube(MPI.COMM_WORLD, 2, 2, 2)
    F = np.eye(3)
    F[0, 1] = 0.45
    F[2, 0] = -0.2
    K = np.array([[2.0, 0.3, 0.1], [0.3, 1.5, -0.2], [0.1, -0.2, 0.7]])
    want = np.linalg.det(F) * np.linalg.inv(F) @ K @ np.linalg.inv(F).T
    expr = pulled_back(ufl.as_matrix(K.tolist()), ufl.as_matrix(F.tolist()))
    got = np.array([[cellwise.integral(mesh, expr[i, j], 2) for j in range(3)] for i in range(3)])
    assert np.abs(got - want).max() < 1e-13
    wrong = np.linalg.det(F) * np.linalg.inv(F).T @ K @ np.linalg.inv(F)
    assert np.abs(wrong - want).max() > 0.1           # the test can tell the two orders apart


def test_a_truncated_mesh_h5_is_named_and_nothing_is_written(cli, tmp_path):
    mesh_np = generate.disk(5.0, 1.0)
    mesh = tmp_path / "mesh.msh"
    write_mesh(mesh_np, mesh, {})
    coeff = tmp_path / "homogenized.nc"
    _coefficients_file(coeff, mesh_np, _random(mesh_np))
    h5 = mesh.with_suffix(".h5")
    h5.write_bytes(h5.read_bytes()[:300])
    out = tmp_path / "p" / "perfusion.nc"
    proc = cli("perfuse", "--mesh", mesh, "--coefficients", coeff, "--out", out)
    assert proc.returncode == 1 and f"--mesh {mesh}: cannot read mesh.xdmf / mesh.h5" in proc.stderr, proc.stderr
    assert not out.parent.exists()


def test_velocities_in_the_current_configuration_are_the_piola_push_forward():
    """w = J^-1 F w_0, w_0 = -K grad_0 p, for a constant non-symmetric F and linear p, against numpy."""
    mesh = dolfinx.mesh.create_unit_cube(MPI.COMM_WORLD, 2, 2, 2)
    x = ufl.SpatialCoordinate(mesh)
    grads = np.array([[0.3, -1.2, 0.5], [1.1, 0.4, -0.2], [-0.6, 0.9, 1.4]])
    p = ufl.as_vector([sum(g[k] * x[k] for k in range(3)) for g in grads])
    K = np.array([[2.0, 0.3, 0.1], [0.3, 1.5, -0.2], [0.1, -0.2, 0.7]])
    c = UFLCoefficients(K=(ufl.as_matrix(K.tolist()),) * 3, beta_supply=(1.0,), beta_drain=(1.0,),
                        beta_out=(1.0,), p_out=(0.0,), source_in=(0.0,))
    F = np.array([[1.1, 0.4, 0.0], [-0.2, 0.9, 0.3], [0.1, 0.0, 1.2]])
    w = darcy_velocities(p, c, ufl.as_matrix(F.tolist()))
    for i, name in enumerate(("supply", "micro", "drain")):
        want = F @ (-K @ grads[i]) / np.linalg.det(F)
        got = np.array([cellwise.integral(mesh, w[f"w_{name}"][k], 2) for k in range(3)])
        assert np.allclose(got, want, rtol=1e-12, atol=1e-14)


def test_the_reference_configuration_solve_equals_the_solve_on_the_mapped_mesh():
    """x = F X (constant, non-symmetric F): the reference-configuration problem (K_micro pulled back, supply/drain
    coefficients of the reference) has the same nodal pressures as the current-configuration problem on the mapped
    mesh with K_i = J^-1 F K_i0 F^T, beta = beta_0 / J, theta = theta_0 / J (paper, eqs. pullbackpermeability,
    updatepermeability, updateperfusioncoeff)."""
    F = np.array([[1.2, 0.3, 0.0], [-0.1, 0.9, 0.25], [0.05, 0.0, 1.1]])
    J = np.linalg.det(F)
    ref = dolfinx.mesh.create_unit_cube(MPI.COMM_WORLD, 3, 3, 3)
    cur = dolfinx.mesh.create_unit_cube(MPI.COMM_WORLD, 3, 3, 3)
    cur.geometry.x[:] = cur.geometry.x @ F.T
    m = ref.topology.index_map(3).size_global
    rng = np.random.default_rng(11)
    A = rng.normal(size=(m, 3, 3))
    K0 = np.einsum("mij,mkj->mik", A, A) + 0.1 * np.eye(3)
    c0 = Coefficients(K_supply=K0, K_drain=0.6 * K0, beta_supply=rng.uniform(1, 5, m),
                      beta_drain=rng.uniform(1, 5, m), beta_out=np.where(np.arange(m) % 4 == 0, 3.0, 0.0),
                      p_out=np.full(m, 0.05), source_in=rng.uniform(0.1, 1.0, m))
    push = lambda K: np.einsum("ij,mjk,lk->mil", F, K, F) / J
    c = Coefficients(K_supply=push(c0.K_supply), K_drain=push(c0.K_drain), beta_supply=c0.beta_supply / J,
                     beta_drain=c0.beta_drain / J, beta_out=c0.beta_out / J, p_out=c0.p_out,
                     source_in=c0.source_in / J)
    a = PerfusionProblem(ref, c0, 0.4, degree=1, solver="direct", F=ufl.as_matrix(F.tolist()))
    b = PerfusionProblem(cur, c, 0.4, degree=1, solver="direct")
    a.solve()
    b.solve()
    assert np.abs(a.p.x.array - b.p.x.array).max() < 1e-10 * np.abs(b.p.x.array).max()
