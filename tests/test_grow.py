"""Growth: the evolution law (closed forms), calibration, mechanics (stress-free growth, springs,
manufactured solution) and the coupled loop (linearity at t = 0, monotone relief of hyperperfusion)."""
import math
import time

import numpy as np
import pytest
import ufl
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx
import dolfinx.fem
import dolfinx.mesh
from liverstudy import config as lsconfig
from liverstudy.fem import cellwise, compat
from liverstudy.grow import law
from liverstudy.grow.calibrate import RegenerationData, fit, read_data, shipped_data_path
from liverstudy.grow.loop import run_growth
from liverstudy.grow.mechanics import Mechanics, MechanicsError, spring_force, zeta
from liverstudy.io.mesh_files import write_mesh
from liverstudy.mesh import generate
from liverstudy.homogenize.coefficients import Coefficients


# --------------------------------------------------------------------------- law

def euler_closed_form(n, k_plus, dt_h, theta_plus):
    """gamma = 1, m+ = 1: theta+ - theta_n shrinks by (1 - k+ dt / (theta+ - 1)) per step, from theta+ - 1."""
    return theta_plus - (theta_plus - 1.0) * (1.0 - k_plus * dt_h / (theta_plus - 1.0)) ** np.asarray(n, float)


def continuous_closed_form(t_h, k_plus, theta_plus):
    """gamma = 1, m+ = 1: theta(t) = theta+ - (theta+ - 1) exp(-k+ t / (theta+ - 1))."""
    return theta_plus - (theta_plus - 1.0) * np.exp(-k_plus * np.asarray(t_h, float) / (theta_plus - 1.0))


@pytest.mark.parametrize("theta_plus", [1.5, 2.0, 3.0])
def test_forward_euler_matches_its_closed_form_exactly(theta_plus):
    """gamma = 1, m+ = 1, dt = 2 h: theta_n = theta+ - (theta+ - 1)(1 - k+ dt / (theta+ - 1))^n."""
    th = np.ones(3)
    for n in range(1, 151):
        th = law.euler_step(th, 1.0, 2.0, 0.01, 1.0, theta_plus)
        assert np.abs(th - euler_closed_form(n, 0.01, 2.0, theta_plus)).max() < 1e-14


@pytest.mark.parametrize("theta_plus", [1.5, 2.0, 3.0])
def test_euler_converges_to_the_continuous_solution_at_first_order(theta_plus):
    t = np.array([50.0, 150.0, 300.0])
    exact = continuous_closed_form(t, 0.01, theta_plus)
    errs = [np.abs(law.integrate(t, 1.0, 0.01, 1.0, theta_plus, dt) - exact).max() for dt in (2.0, 1.0, 0.5)]
    assert errs[0] < 0.01                        # the Euler error at dt = 2 h
    assert errs[0] / errs[1] == pytest.approx(2.0, rel=0.05) and errs[1] / errs[2] == pytest.approx(2.0, rel=0.05)


def test_no_growth_without_hyperperfusion_and_theta_bounded():
    th = np.array([1.0, 1.5, 1.99])
    assert np.array_equal(law.euler_step(th, np.array([-0.5, 0.0, -1.0]), 2.0, 0.01, 1.0, 2.0), th)
    big = law.euler_step(th, 50.0, 10.0, 1.0, 0.5, 2.0)           # k dt gamma far too large
    assert np.all(big <= 2.0) and np.all(big >= th)
    assert law.k_theta(2.0, 0.01, 1.0, 2.0) == 0.0
    assert law.gamma([2.0, 1.0, 0.5], [1.0, 1.0, 1.0]).tolist() == [1.0, 0.0, -0.5]


def test_law_at_its_edges():
    """No reference flux means no stimulus (gamma = -1, not +1 or nan); theta never leaves [1, theta+]."""
    g = law.gamma([0.3, -2.6, 0.0], [0.0, 1.3, 0.0])
    assert g.dtype == float and g.tolist() == [-1.0, 1.0, -1.0]
    want = [0.0, 0.02 * (1.3 / 1.5) ** 1.5 * 0.4]
    assert law.rate([1.2, 1.2], [0.0, 0.4], 0.02, 1.5, 2.5) == pytest.approx(want)
    assert law.euler_step(np.array([0.93]), -0.2, 2.0, 0.01, 1.0, 1.8).tolist() == [1.0]
    assert law.euler_step(np.array([1.79]), 9.0, 2.0, 0.5, 1.0, 1.8).tolist() == [1.8]
    assert law.k_theta(2.1, 0.01, 1.0, 1.8) == 0.0


def test_integrate_is_the_euler_loop_interpolated_in_time():
    """Hand loop of euler_step (dt 2 h, m+ 1.3); t = 5 h lies halfway between steps 2 and 3; no times, no steps."""
    th, steps = 1.0, [1.0]
    for _ in range(4):
        th = float(law.euler_step(th, 0.6, 2.0, 0.03, 1.3, 2.2))
        steps.append(th)
    got = law.integrate([8.0, 5.0, 0.0], 0.6, 0.03, 1.3, 2.2, 2.0)
    assert got.tolist() == pytest.approx([steps[4], 0.5 * (steps[2] + steps[3]), 1.0], abs=1e-15)
    from_1_4 = law.euler_step(law.euler_step(1.4, 0.6, 2.0, 0.03, 1.3, 2.2), 0.6, 2.0, 0.03, 1.3, 2.2)
    assert law.integrate([4.0], 0.6, 0.03, 1.3, 2.2, 2.0, theta0=1.4)[0] == pytest.approx(from_1_4, abs=1e-15)
    assert law.integrate([], 0.6, 0.03, 1.3, 2.2, 2.0).size == 0


# --------------------------------------------------------------------------- calibration

def test_calibration_recovers_known_parameters():
    t = np.array([24.0, 48, 96, 168, 240, 336])
    truth = 0.3 * law.integrate(t, 1.0, 0.012, 1.6, 2.0, 2.0)
    f = fit(RegenerationData(t, truth, "synthetic", "test"), theta_plus=2.0)
    assert f.k_plus == pytest.approx(0.012, rel=1e-4) and f.m_plus == pytest.approx(1.6, rel=1e-4)
    assert f.f0 == pytest.approx(0.3, rel=1e-5) and f.rms_residual < 1e-8
    g = fit(RegenerationData(t, truth, "synthetic", "test"), theta_plus=2.0, f0=0.3)
    assert g.k_plus == pytest.approx(0.012, rel=1e-4) and not g.f0_fitted


def test_shipped_data_cites_its_source_and_fits():
    text = shipped_data_path().read_text()
    assert "Aoki" in text and "J Gastrointest Surg 2011" in text
    d = read_data(group="right-lobe")
    assert d.time_h.tolist() == [168, 336, 720, 2160, 4320, 8760]
    assert d.relative_mass.tolist() == [0.51, 0.57, 0.64, 0.74, 0.77, 0.81]
    f = fit(d, theta_plus=2.0)
    assert f.rms_residual < 0.01 and 0.0 < f.k_plus and f.f0 * 2.0 >= 0.81 - 0.01
    with pytest.raises(ValueError, match="no group 'mouse'"):
        read_data(group="mouse")


# --------------------------------------------------------------------------- mechanics

@pytest.fixture(scope="module")
def disk(tmp_path_factory):
    d = tmp_path_factory.mktemp("gdisk")
    mesh = generate.disk(5.0, 0.7)
    write_mesh(mesh, d / "mesh.msh", {})
    return mesh, compat.read_mesh(d / "mesh.xdmf")


@pytest.fixture(scope="module")
def ball(tmp_path_factory):
    d = tmp_path_factory.mktemp("gball")
    mesh = generate.ellipsoid((3.0, 2.5, 2.0), 0.8)
    write_mesh(mesh, d / "mesh.msh", {})
    return mesh, compat.read_mesh(d / "mesh.xdmf")


@pytest.mark.parametrize("which", ["disk", "ball"])
def test_uniform_growth_without_springs_is_stress_free_with_J_equal_theta(which, request):
    mesh_np, mesh = request.getfixturevalue(which)
    mech = Mechanics(mesh, 5.0, 0.35, alpha=0.0, u0=1.0)
    mech.set_theta(np.full(len(mesh_np.cells), 1.6))
    info = mech.solve(0)
    assert info.null_modes == (3 if which == "disk" else 6)
    J = mech.J_cells()
    assert np.abs(J - 1.6).max() < 1e-10
    assert mech.current_volume() == pytest.approx(1.6 * mesh_np.volume(), rel=1e-10)
    # stress free: Fe is a rotation, so the first Piola stress vanishes
    P = mech.first_piola(mech.F(), mech.theta, 0.0)
    assert np.sqrt(cellwise.integral(mesh, ufl.inner(P, P), 4)) < 1e-9


def test_spring_reaction_balances_the_interior_stress(disk):
    """Discrete equilibrium tested with v = X (in the P1 space): int tr(P) dX = -int f(u_N) X.N dA."""
    mesh_np, mesh = disk
    mech = Mechanics(mesh, 5.0, 0.35, alpha=0.5, u0=0.35, k_tangential=0.0)
    mech.set_theta(np.full(len(mesh_np.cells), 1.5))
    mech.solve(0)
    X = ufl.SpatialCoordinate(mesh)
    N = ufl.FacetNormal(mesh)
    P = mech.first_piola(mech.F(), mech.theta, 0.0)
    interior = cellwise.integral(mesh, ufl.tr(P), 4)
    ds = ufl.Measure("ds", domain=mesh, metadata={"quadrature_degree": 4})
    reaction = mesh.comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(
        spring_force(ufl.dot(mech.u, N), 0.5, 0.35) * ufl.dot(X, N) * ds)), op=MPI.SUM)
    assert interior < -0.1                      # the springs hold the growth back (compression) ...
    assert abs(interior + reaction) < 1e-8 * abs(interior)
    assert mech.current_volume() < 1.5 * mesh_np.volume()      # ... so J < theta


def test_spring_law_is_the_derivative_of_alpha_tanh_u_over_u0_times_u(disk):
    """zeta = alpha tanh(u_N / u0) (paper, eq. stiffnesscontact); the force dW_c/du_N of W_c = zeta u_N against
    a central difference of that closed form, for numbers and for the UFL expression the weak form uses."""
    _, mesh = disk
    alpha, u0 = 0.7, 0.35
    u = np.array([-1.3, -0.2, -0.05, 0.0, 0.03, 0.4, 2.1])
    assert np.allclose(zeta(u, alpha, u0), alpha * np.tanh(u / u0), rtol=1e-13, atol=1e-15)
    h = 1e-6
    W = lambda x: alpha * np.tanh(x / u0) * x                           # noqa: E731
    expected = (W(u + h) - W(u - h)) / (2 * h)
    assert np.allclose(spring_force(u, alpha, u0), expected, rtol=1e-7, atol=1e-9)
    assert spring_force(0.1, alpha, u0) == pytest.approx((W(0.1 + h) - W(0.1 - h)) / (2 * h), rel=1e-7)
    ds = ufl.Measure("ds", domain=mesh, metadata={"quadrature_degree": 2})
    perimeter = mesh.comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(
        dolfinx.fem.Constant(mesh, 1.0) * ds)), op=MPI.SUM)
    for value, want in zip(u, expected):
        uN = dolfinx.fem.Constant(mesh, float(value))
        got = mesh.comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(
            spring_force(uN, alpha, u0) * ds)), op=MPI.SUM) / perimeter
        assert got == pytest.approx(want, rel=1e-7, abs=1e-9)


def test_the_springs_soften_where_the_surface_has_moved_out_beyond_about_1_2_u0():
    """The spring stiffness d(force)/du_N, a central difference of spring_force, is positive below and negative
    above the root of x tanh x = 1 (x = u_N / u0 = 1.19968, bisection here): W_c = zeta u_N is concave there,
    so only the tangential springs hold the rigid modes of a surface that has grown out that far."""
    alpha, u0, h = 0.7, 0.35, 1e-6
    lo, hi = 1.0, 1.5
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mid * math.tanh(mid) < 1 else (lo, mid)
    assert lo == pytest.approx(1.19968, abs=1e-5)
    x = np.array([-3.0, -1.25, -1.15, 0.0, 0.8, 1.15, 1.25, 3.0])
    stiffness = (spring_force(x * u0 + h, alpha, u0) - spring_force(x * u0 - h, alpha, u0)) / (2 * h)
    assert np.array_equal(stiffness > 0, np.abs(x) < lo)
    assert stiffness[3] == pytest.approx(2 * alpha / u0, rel=1e-6)


def _nonuniform_theta(mesh_np):
    x = mesh_np.centroids()
    return 1.0 + 0.45 * np.exp(-((x[:, 0] - 1.3) ** 2 + 2 * (x[:, 1] + 0.7) ** 2) / 4.0)


def test_boundary_springs_on_a_translated_disk_by_hand(disk):
    """A rigid translation c (stress free: theta = 1, p = 0) loads only the springs. Their force on the test
    function v = e_x, by hand over the straight boundary edges: sum_e |e| [f(c . n) n_x + k_t (c - (c . n) n)_x]
    with f the closed-form spring force and k_t = growth.tangential_stiffness x 2 alpha / u0."""
    import dolfinx.fem.petsc
    mesh_np, mesh = disk
    alpha, u0, k_rel, c = 0.7, 0.35, 0.3, np.array([0.21, -0.13])
    mech = Mechanics(mesh, 5.0, 0.35, alpha=alpha, u0=u0, k_tangential=k_rel)
    mech.u.x.array.reshape(-1, 2)[:] = c
    b = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(mech.R_ufl))
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    got = b.getArray().reshape(-1, 2).sum(axis=0)               # v = e_x and v = e_y (partition of unity)
    a_, b_ = mesh_np.points[mesh_np.facets[:, 0], :2], mesh_np.points[mesh_np.facets[:, 1], :2]
    length = np.linalg.norm(b_ - a_, axis=1)
    n = np.stack([(b_ - a_)[:, 1], -(b_ - a_)[:, 0]], axis=1) / length[:, None]
    n *= np.sign(np.sum(n * (a_ + b_), axis=1))[:, None]      # outward: away from the disk's centre
    uN = n @ c
    t = np.tanh(uN / u0)
    f = alpha * (t + (1 - t ** 2) * uN / u0)
    k_t = k_rel * 2 * alpha / u0
    want = np.sum(length[:, None] * (f[:, None] * n + k_t * (c - uN[:, None] * n)), axis=0)
    assert np.allclose(got, want, rtol=1e-10, atol=1e-14)
    assert np.abs(want).min() > 1e-3                            # both components are loaded


def test_rigid_modes_are_orthonormal_rigid_motions_on_an_asymmetric_mesh():
    """The near-null space handed to GAMG (and the null space removed from the residual) must be orthonormal
    rigid motions: Gram matrix I and a zero symmetric gradient, on a skewed box where no symmetry helps."""
    mesh = dolfinx.mesh.create_box(MPI.COMM_WORLD, [[0.0, 0.0, 0.0], [2.0, 1.0, 0.7]], [4, 3, 2])
    x = mesh.geometry.x
    x[:, 0] += 0.4 * x[:, 1] ** 2 + 0.3 * x[:, 2]
    x[:, 1] += 0.2 * x[:, 0] * x[:, 2]
    mech = Mechanics(mesh, 5.0, 0.35, alpha=0.0, u0=1.0)
    modes = mech.rigid_modes()
    assert len(modes) == 6
    gram = np.array([[v.dot(w) for w in modes] for v in modes])
    assert np.allclose(gram, np.eye(6), atol=1e-12)
    w = dolfinx.fem.Function(mech.V)
    for v in modes:
        w.x.array[:] = v.getArray()
        eps = ufl.sym(ufl.grad(w))
        assert cellwise.integral(mesh, ufl.inner(eps, eps), 2) < 1e-24
    assert (mech.u.name, mech.theta.name) == ("displacement", "theta")    # the field names of growth.xdmf


def test_newton_reports_its_iterations_and_the_true_residual(disk):
    """iterations = the linear solves Newton made, krylov_iterations their GMRES iterations (both counted here);
    residual = ||R(u)|| assembled anew at the
    solution, below the stopping test; a converged state takes no iteration; max_it bounds the loop."""
    import dolfinx.fem.petsc
    mesh_np, mesh = disk
    theta = _nonuniform_theta(mesh_np)
    mech = Mechanics(mesh, 5.0, 0.35, alpha=0.02, u0=0.35)
    solves = []

    class CountingKSP:                                   # petsc4py's KSP.solve cannot be patched in place
        def __init__(self, ksp):
            self._ksp = ksp

        def solve(self, b, x):
            out = self._ksp.solve(b, x)
            solves.append(self._ksp.getIterationNumber())
            return out

        def __getattr__(self, name):
            return getattr(self._ksp, name)
    mech.ksp = CountingKSP(mech.ksp)
    mech.set_theta(theta)

    def residual_norm():
        b = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(mech.R_ufl))
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        return b.norm()
    r0 = residual_norm()
    info = mech.solve(0)
    assert info.iterations == len(solves) >= 2 and info.null_modes == 0
    assert info.krylov_iterations == sum(solves) > len(solves)            # GMRES iterations of all solves
    assert info.residual == pytest.approx(residual_norm(), rel=1e-9)
    assert info.residual <= max(mech.atol, mech.rtol * max(r0, 1.0)) and r0 > 1e3 * info.residual
    again = mech.solve(1)
    assert again.iterations == 0 and again.residual == pytest.approx(info.residual, rel=1e-12)
    short = Mechanics(mesh, 5.0, 0.35, alpha=0.02, u0=0.35, max_it=1)
    short.set_theta(theta)
    with pytest.raises(MechanicsError, match=r"did not converge at time step 5: .* after 1 iterations"):
        short.solve(5)


def test_cellwise_quadrature_assembles_the_uniform_high_degree_forms(ball):
    """P1 on affine tetrahedra with a cell-wise theta: R and its tangent with the strain energy at one point and
    the pressure term at p's degree equal the forms integrated at degree 6 throughout (random u, theta, P2 p)."""
    import dolfinx.fem.petsc
    mesh_np, mesh = ball
    rng = np.random.default_rng(11)
    p = dolfinx.fem.Function(compat.function_space(mesh, "Lagrange", 2))
    p.x.array[:] = 0.03 * rng.standard_normal(p.x.array.size)
    mech = Mechanics(mesh, 5.0, 0.35, alpha=0.02, u0=0.35, quadrature_degree=6)
    mech.set_pressure(p, degree=2)
    mech.set_theta(1.0 + 0.8 * rng.random(len(mesh_np.cells)))
    mech.u.x.array[:] = 0.05 * rng.standard_normal(mech.u.x.array.size)
    v, du = ufl.TestFunction(mech.V), ufl.TrialFunction(mech.V)
    N = ufl.FacetNormal(mesh)
    dx6 = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": 6})
    ds6 = ufl.Measure("ds", domain=mesh, metadata={"quadrature_degree": 6})
    k_t = 1e-2 * 2 * 0.02 / 0.35
    u_T = mech.u - ufl.dot(mech.u, N) * N
    R6 = (ufl.inner(mech.first_piola(mech.F(), mech.theta, p), ufl.grad(v)) * dx6
          + spring_force(ufl.dot(mech.u, N), 0.02, 0.35) * ufl.dot(v, N) * ds6
          + k_t * ufl.dot(u_T, v - ufl.dot(v, N) * N) * ds6)

    def assembled(R):
        b = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(R))
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        A = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(ufl.derivative(R, mech.u, du)))
        A.assemble()
        return b.array.copy(), A
    b_ref, A_ref = assembled(R6)
    b, A = assembled(mech.R_ufl)
    assert np.abs(b - b_ref).max() < 1e-12 * np.abs(b_ref).max()
    A.axpy(-1.0, A_ref, structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
    assert A.norm() < 1e-12 * A_ref.norm() and A_ref.norm() > 1.0
    degrees = {itg.metadata()["quadrature_degree"] for itg in mech.R_ufl.integrals_by_type("cell")}
    assert degrees == {0, 2}
    mech.set_pressure(p)                             # degree unknown: quadrature_degree
    assert {itg.metadata()["quadrature_degree"] for itg in mech.R_ufl.integrals_by_type("cell")} == {0, 6}


def test_inexact_newton_reaches_the_tight_solution_with_fewer_krylov_iterations(disk, monkeypatch):
    """Eisenstat-Walker linear tolerances: the same equilibrium (to Newton's tolerance) as linear solves to
    1e-12, in fewer GMRES iterations; the forcing term by hand."""
    mesh_np, mesh = disk
    theta = _nonuniform_theta(mesh_np)

    def solved():
        mech = Mechanics(mesh, 5.0, 0.35, alpha=0.02, u0=0.35)
        mech.set_theta(theta)
        return mech, mech.solve(0)
    loose, info = solved()
    monkeypatch.setattr(Mechanics, "_forcing", staticmethod(lambda *args: 1e-12))
    tight, tight_info = solved()
    assert np.abs(loose.u.x.array - tight.u.x.array).max() < 1e-7 * np.abs(tight.u.x.array).max()
    assert info.krylov_iterations < 0.7 * tight_info.krylov_iterations
    monkeypatch.undo()
    forcing = Mechanics._forcing
    assert forcing(5.0, None, 1e-6) == 0.1                              # first step: the loosest
    assert forcing(0.2, 0.9, 1e-9) == pytest.approx(0.9 * (0.2 / 0.9) ** 2)     # gamma (r / r_last)^alpha
    assert forcing(0.9, 1.0, 1e-9) == 0.1                               # at most 0.1
    assert forcing(1e-6, 0.2, 1e-7) == pytest.approx(0.05)              # no tighter than the target needs


def test_a_growth_increment_newton_cannot_take_whole_is_applied_in_pieces_to_the_same_equilibrium(
        disk, monkeypatch, caplog):
    """Newton made to fail on any piece larger than 0.3 of the increment: the pieces halve after a failure and
    grow after a success, and the equilibrium reached is the one a direct solve finds (it is unique)."""
    import logging
    mesh_np, mesh = disk
    theta = _nonuniform_theta(mesh_np)
    full = float(theta.max() - 1.0)
    direct = Mechanics(mesh, 5.0, 0.35, alpha=0.02, u0=1.0)
    direct.set_theta(theta)
    direct.solve(0)
    mech = Mechanics(mesh, 5.0, 0.35, alpha=0.02, u0=1.0)
    real, tried = Mechanics.solve, []

    def fussy(self, step="-"):
        jump = float(np.abs(self.theta.x.array - self._last_theta).max()) / full
        tried.append(round(jump, 6))
        if jump > 0.3 + 1e-9:
            self.u.x.array[:] += 0.1                  # a failed Newton leaves u somewhere else
            raise MechanicsError(f"mechanics Newton did not converge at time step {step}")
        info = real(self, step)
        self._last_theta = self.theta.x.array.copy()
        passed.append(info)
        return info

    passed = []
    mech._last_theta = mech.theta.x.array.copy()
    monkeypatch.setattr(Mechanics, "solve", fussy)
    t0 = time.perf_counter()
    with caplog.at_level(logging.WARNING):
        info = mech.solve_growth(theta, step=7)
    wall = time.perf_counter() - t0
    # 1 and 0.5 fail, 0.25 passes; 0.5 more fails, 0.25 passes; then 0.5 (fails), 0.25, and the last 0.25
    assert tried == [1.0, 0.5, 0.25, 0.5, 0.25, 0.5, 0.25, 0.25]
    assert info.increments == len(passed) == 4
    assert info.iterations == sum(p.iterations for p in passed) > 4       # Newton steps of all four pieces
    assert info.krylov_iterations == sum(p.krylov_iterations for p in passed) > info.iterations
    assert (info.residual, info.null_modes) == (passed[-1].residual, passed[-1].null_modes)
    assert sum(p.seconds for p in passed) <= info.seconds <= wall
    assert "time step 7: Newton failed from 0 to 1 of the growth increment" in caplog.text
    assert np.abs(mech.u.x.array - direct.u.x.array).max() < 1e-8
    assert np.array_equal(mech.theta.x.array, direct.theta.x.array)


def test_a_failed_piece_is_halved_and_never_tried_again(disk, monkeypatch):
    """Newton made to fail on every piece that ends the increment and is longer than 0.25: 0 -> 1 fails, 0 -> 0.5
    passes, the short last piece 0.5 -> 1 fails and is halved (not retried at the doubled width)."""
    mesh_np, mesh = disk
    theta = _nonuniform_theta(mesh_np)
    full = float(theta.max() - 1.0)
    mech = Mechanics(mesh, 5.0, 0.35, alpha=0.02, u0=1.0)
    real, tried = Mechanics.solve, []

    def fussy(self, step="-"):
        start = float(np.abs(self._last_theta - 1.0).max()) / full
        end = float(np.abs(self.theta.x.array - 1.0).max()) / full
        tried.append((round(start, 6), round(end, 6)))
        if end > 1 - 1e-9 and end - start > 0.25 + 1e-9:
            raise MechanicsError(f"mechanics Newton stalled at time step {step}")
        info = real(self, step)
        self._last_theta = self.theta.x.array.copy()
        return info

    mech._last_theta = mech.theta.x.array.copy()
    monkeypatch.setattr(Mechanics, "solve", fussy)
    info = mech.solve_growth(theta, step=2)
    assert tried == [(0, 1), (0, 0.5), (0.5, 1), (0.5, 0.75), (0.75, 1)]
    assert info.increments == 3


def test_newton_stops_as_stalled_when_its_step_does_not_decrease_the_residual(disk, monkeypatch):
    """A residual that grows along every Newton step (patched): MechanicsError 'stalled' after the line search's
    halvings, at the first iteration, with u left where the caller can reset it."""
    mesh_np, mesh = disk
    mech = Mechanics(mesh, 5.0, 0.35, alpha=0.02, u0=0.35)
    mech.set_theta(_nonuniform_theta(mesh_np))
    real, calls = Mechanics._residual, []

    def growing(self):
        r = real(self)
        calls.append(r)
        return r if len(calls) == 1 else 2 * calls[0]
    monkeypatch.setattr(Mechanics, "_residual", growing)
    with pytest.raises(MechanicsError, match=r"stalled at time step 4: no decrease of the residual .* along "
                                             r"Newton step 1, down to 0.0078"):
        mech.solve(4)
    assert len(calls) == 1 + 8                    # the start, then 8 halvings of the step


def test_a_growth_increment_that_fails_even_in_tiny_pieces_is_an_error_naming_the_step(disk, monkeypatch):
    mesh_np, mesh = disk
    mech = Mechanics(mesh, 5.0, 0.35, alpha=0.02, u0=1.0)

    def hopeless(self, step="-"):
        self.u.x.array[:] += 0.1
        raise MechanicsError(f"mechanics Newton did not converge at time step {step}: residual 1e-3")

    monkeypatch.setattr(Mechanics, "solve", hopeless)
    with pytest.raises(MechanicsError, match=r"time step 3: .*split into pieces of 0.0156"):
        mech.solve_growth(_nonuniform_theta(mesh_np), step=3)
    assert np.all(mech.u.x.array == 0.0)                 # left at the last equilibrium


def test_hyperelastic_operator_converges_on_a_manufactured_solution():
    """Dirichlet data and body force from u = 0.1 (sin(pi y), x y) with theta = 1 + x/2, p = x y / 10."""
    errs = []
    for n in (4, 8, 16):
        mesh = dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, n, n)
        x = ufl.SpatialCoordinate(mesh)
        u_ex = ufl.as_vector([0.1 * ufl.sin(ufl.pi * x[1]), 0.1 * x[0] * x[1]])
        theta = 1 + 0.5 * x[0]
        p = x[0] * x[1] / 10
        probe = Mechanics(mesh, 5.0, 0.35, 0.0, 1.0)
        P_ex = probe.first_piola(ufl.Identity(2) + ufl.grad(u_ex), theta, p)
        mech = Mechanics(mesh, 5.0, 0.35, 0.0, 1.0, body_force=-ufl.div(P_ex), dirichlet=u_ex,
                         quadrature_degree=6, theta=theta)
        mech.set_pressure(p)
        mech.solve(0)
        e = mech.u - u_ex
        errs.append((np.sqrt(cellwise.integral(mesh, ufl.inner(e, e), 6)),
                     np.sqrt(cellwise.integral(mesh, ufl.inner(ufl.grad(e), ufl.grad(e)), 6))))
    errs = np.array(errs)
    rates = np.log2(errs[:-1] / errs[1:])
    assert abs(rates[-1, 0] - 2) < 0.2 and abs(rates[-1, 1] - 1) < 0.2, rates


# --------------------------------------------------------------------------- coupled loop

def _fields(mesh_np, scale=1.0):
    m, d = len(mesh_np.cells), mesh_np.dim
    xc = mesh_np.centroids()
    K = np.broadcast_to(0.5 * np.eye(d), (m, d, d)).copy()
    ring = (np.linalg.norm(xc, axis=1) > 4.0).astype(float)
    return Coefficients(K_supply=K, K_drain=K.copy(), beta_supply=np.full(m, 10.0), beta_drain=np.full(m, 10.0),
                        beta_out=50.0 * ring, p_out=np.zeros(m),
                        source_in=scale * (1 + 0.5 * np.cos(xc[:, 0])) * 0.1)


def test_doubled_inflow_doubles_q_at_t0_and_growth_relieves_it(disk):
    mesh_np, mesh = disk
    cfg = lsconfig.load(None, ["perfusion.degree=1", "growth.t_end_h=20", "growth.output_times_h=[0, 10, 20]"])
    vol = mesh_np.cell_volumes()
    from liverstudy.perfuse.problem import PerfusionProblem
    healthy = PerfusionProblem(mesh, _fields(mesh_np), 1 / 180, degree=1, solver="direct")
    healthy.solve()
    ref = healthy.cell_results()
    hist = run_growth(mesh, _fields(mesh_np, 2.0), ref["q_supply"], ref["p_micro"], cfg["growth"],
                      cfg["perfusion"], vol)
    s0 = hist.snapshots[0.0]
    assert np.abs(s0["q_supply"] * s0["J"] - 2 * ref["q_supply"]).max() < 1e-6 * ref["q_supply"].max()
    means = [np.average(hist.snapshots[t]["q_supply"], weights=vol) for t in (0.0, 10.0, 20.0)]
    assert means[0] > means[1] > means[2]
    assert np.all(np.diff(hist.volume) > 0) and hist.theta_stats[-1][1] > 1.05
    assert max(abs(m) for m in hist.mass_balance) < 1e-10


# --------------------------------------------------------------------------- command line

def test_calibrate_command_writes_the_fit_and_plot(cli, tmp_path):
    import json
    out = tmp_path / "calibration.json"
    cli("calibrate", "--f0", "0.42", "--out", out, check=True)
    fitres = json.loads(out.read_text())
    assert fitres["group"] == "right-lobe" and fitres["f0"] == 0.42 and not fitres["f0_fitted"]
    assert fitres["rms_residual"] < 0.02 and out.with_suffix(".png").exists()
    proc = cli("calibrate", "--data", tmp_path / "missing.csv", "--out", tmp_path / "x.json")
    assert proc.returncode == 1 and "missing.csv" in proc.stderr and not (tmp_path / "x.json").exists()


def test_output_times_move_to_the_nearest_step():
    from liverstudy.grow.loop import output_times
    assert output_times([0, 45, 150, 300, 400], 2.0, 300.0) == [0.0, 46.0, 150.0, 300.0]
    assert output_times([0.9, 1.1], 1.0, 5.0) == [1.0]


def test_the_explicit_staggering_converges_at_first_order_in_dt(disk):
    """One pass (perfusion, mechanics, theta) per step, not iterated: the end volume's error halves with dt."""
    mesh_np, mesh = disk
    vol = mesh_np.cell_volumes()
    from liverstudy.perfuse.problem import PerfusionProblem
    healthy = PerfusionProblem(mesh, _fields(mesh_np), 1 / 180, degree=1, solver="direct")
    healthy.solve()
    ref = healthy.cell_results()
    end = {}
    for dt in (4.0, 2.0, 1.0, 0.5):
        cfg = lsconfig.load(None, ["perfusion.degree=1", "growth.t_end_h=40", f"growth.dt_h={dt}",
                                   "growth.output_times_h=[40]", "growth.k_plus=0.02"])
        end[dt] = run_growth(mesh, _fields(mesh_np, 2.0), ref["q_supply"], ref["p_micro"], cfg["growth"],
                             cfg["perfusion"], vol).volume[-1]
    d1, d2 = end[4.0] - end[2.0], end[2.0] - end[1.0]
    d3 = end[1.0] - end[0.5]
    assert d2 / d3 == pytest.approx(2.0, rel=0.15) and d1 / d2 == pytest.approx(2.0, rel=0.25)
    assert abs(d2) < 5e-3 * end[0.5]        # first order: the error at dt = 2 h is about d2, 0.3 %


# --------------------------------------------------------------------------- independent oracles of the stress law

def _constant_value(mesh, expr, shape):
    """A spatially constant UFL tensor evaluated by integrating its components over the mesh."""
    vol = cellwise.integral(mesh, 1.0 + 0 * ufl.SpatialCoordinate(mesh)[0], 2)
    return np.array([[cellwise.integral(mesh, expr[i, j], 4) / vol for j in range(shape)] for i in range(shape)])


@pytest.mark.parametrize("which", ["disk", "ball"])
def test_first_piola_matches_the_hand_derived_stress_at_random_states(which, request):
    """P = theta^(-1/d) [mu (Fe - Fe^-T) + lambda ln Je Fe^-T] - J p F^-T with Fe = theta^(-1/d) F
    (from Psi = lambda/8 ln^2 I3 + mu/2 (I1 - d - ln I3)), at a non-symmetric F, theta != 1, p != 0."""
    _, mesh = request.getfixturevalue(which)
    d = mesh.geometry.dim
    E, nu = 5.0, 0.35
    lam, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    mech = Mechanics(mesh, E, nu, alpha=0.0, u0=1.0)
    rng = np.random.default_rng(7)
    for theta, p in ((1.37, 0.21), (1.8, -0.4)):
        F = np.eye(d) + 0.3 * rng.normal(size=(d, d))
        assert np.linalg.det(F) > 0.2
        Fe = theta ** (-1.0 / d) * F
        Fe_invT = np.linalg.inv(Fe).T
        want = theta ** (-1.0 / d) * (mu * (Fe - Fe_invT) + lam * np.log(np.linalg.det(Fe)) * Fe_invT) \
            - np.linalg.det(F) * p * np.linalg.inv(F).T
        got = _constant_value(mesh, mech.first_piola(ufl.as_matrix(F.tolist()), theta, p), d)
        assert np.abs(got - want).max() < 1e-12 * np.abs(want).max()


@pytest.mark.parametrize("theta_plus, m_plus", [(1.5, 2.0), (3.0, 2.0), (3.0, 1.0)])
def test_euler_of_the_law_converges_to_scipy_s_ode_solution(theta_plus, m_plus):
    """theta_dot = k+ ((theta+ - theta)/(theta+ - 1))^m+ gamma, gamma = 0.7, integrated by scipy (RK45, tight)."""
    from scipy.integrate import solve_ivp
    k_plus, g, t = 0.013, 0.7, np.array([40.0, 120.0, 300.0])
    ref = solve_ivp(lambda _, y: k_plus * ((theta_plus - y) / (theta_plus - 1)) ** m_plus * g, (0, 300), [1.0],
                    t_eval=t, rtol=1e-11, atol=1e-13).y[0]
    errs = [np.abs(law.integrate(t, g, k_plus, m_plus, theta_plus, dt) - ref).max() for dt in (2.0, 1.0, 0.5)]
    assert errs[-1] < 2e-3 and errs[0] / errs[1] == pytest.approx(2.0, rel=0.1)


def test_free_swelling_under_pressure_is_a_uniform_stretch_from_a_scalar_root_find(ball):
    """Springs off, uniform theta = 1.3, p = 0.2: F = l I with theta^(-1/3)[mu (le - 1/le) + lam 3 ln(le) / le]
    = l^2 p, le = l theta^(-1/3) (the hand-derived first Piola stress of a uniform stretch)."""
    from scipy.optimize import brentq
    mesh_np, mesh = ball
    E, nu, theta, p = 5.0, 0.35, 1.3, 0.2
    lam, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    c = theta ** (-1.0 / 3.0)

    def residual(stretch):
        le = stretch * c
        return c * (mu * (le - 1 / le) + lam * 3 * np.log(le) / le) - stretch**2 * p

    stretch = brentq(residual, 0.5, 3.0, xtol=1e-15)
    mech = Mechanics(mesh, E, nu, alpha=0.0, u0=1.0)
    mech.set_theta(np.full(len(mesh_np.cells), theta))
    V0 = compat.function_space(mesh, "DG", 0)
    mech.set_pressure(compat.cell_values_to_function(V0, np.full(len(mesh_np.cells), p)))
    mech.solve(0)
    assert stretch > theta ** (1 / 3) * 1.01                 # the pressure visibly swells beyond growth
    assert np.abs(mech.J_cells() - stretch**3).max() < 1e-9
    assert mech.current_volume() == pytest.approx(stretch**3 * mesh_np.volume(), rel=1e-9)


# --------------------------------------------------------------------------- the grow step's error paths

TINY = ["--set", "domain.mesh_size=1.0", "--set", "trees.networks.supply.terminals=60",
        "--set", "trees.networks.drain.terminals=60", "--set", "trees.annealing.rounds=1",
        "--set", "homogenization.av_radius=5", "--set", "homogenization.r_thresh=0.3",
        "--set", "perfusion.degree=1", "--set", "growth.t_end_h=4", "--set", "growth.output_times_h=[0, 4]",
        "--set", "resection.inflow_factor=2"]


@pytest.fixture(scope="module")
def grow_inputs(tmp_path_factory):
    from conftest import run_cli
    d = tmp_path_factory.mktemp("growcli")
    run_cli("mesh", *TINY, "--out", d / "mesh.msh", check=True)
    run_cli("trees", *TINY, "--mesh", d / "mesh.msh", "--out", d / "trees.nc", check=True)
    run_cli("homogenize", *TINY, "--mesh", d / "mesh.msh", "--trees", d / "trees.nc",
            "--out", d / "h/homogenized.nc", check=True)
    run_cli("perfuse", *TINY, "--mesh", d / "mesh.msh", "--coefficients", d / "h/homogenized.nc",
            "--out", d / "p/perfusion.nc", check=True)
    run_cli("resect", *TINY, "--mesh", d / "mesh.msh", "--trees", d / "trees.nc", "--out", d / "r/trees.nc",
            check=True)
    run_cli("homogenize", *TINY, "--mesh", d / "r/mesh.msh", "--trees", d / "r/trees.nc",
            "--out", d / "rh/homogenized.nc", check=True)
    return d


def _grow(cli, d, out, *extra, reference=None, mesh=None):
    return cli("grow", *TINY, *extra, "--mesh", mesh or d / "r/mesh.msh", "--trees", d / "r/trees.nc",
               "--coefficients", d / "rh/homogenized.nc", "--reference", reference or d / "p/perfusion.nc",
               "--out", out)


def test_grow_step_runs_and_its_bad_inputs_fail_naming_the_file(cli, tmp_path, grow_inputs):
    import json
    import shutil
    import xarray as xr
    d = grow_inputs
    ok = tmp_path / "ok" / "growth.nc"
    assert _grow(cli, d, ok).returncode == 0
    with xr.open_dataset(ok) as g:
        assert list(g.time_h.values) == [0.0, 4.0] and g["volume"].values[-1] > g["volume"].values[0]
    def trees_written(run):
        return sorted(p.name for p in (run.parent / "remodelled-trees").iterdir())
    assert trees_written(ok) == ["trees-t0h.nc", "trees-t0h.vtp", "trees-t4h.nc", "trees-t4h.vtp"]
    last = tmp_path / "last" / "growth.nc"             # 3.5 h is the time step 4 h
    assert _grow(cli, d, last, "--set", "growth.remodelled_trees_h=[3.5]").returncode == 0
    assert trees_written(last) == ["trees-t4h.nc", "trees-t4h.vtp"]
    with xr.open_dataset(last) as a, xr.open_dataset(ok) as b:
        assert np.array_equal(a["volume"].values, b["volume"].values)
    with xr.open_dataset(d / "p/perfusion.nc") as ref:
        ref.isel(cell=slice(0, 100)).to_netcdf(tmp_path / "short.nc")
        bigger = ref.copy()
        bigger["cell_volume"] = bigger["cell_volume"] * 1.1
        bigger.to_netcdf(tmp_path / "scaled.nc")
    cut_mesh = tmp_path / "cutmesh"
    shutil.copytree(d / "r", cut_mesh)
    meta = json.loads((cut_mesh / "mesh.json").read_text())
    meta["source_cells"] = meta["source_cells"][:-3]
    (cut_mesh / "mesh.json").write_text(json.dumps(meta))
    with xr.open_dataset(d / "p/perfusion.nc") as ref:
        n_ref, measure = ref.sizes["cell"], float(ref.cell_volume.sum())
    remeshed = {}                                  # a remeshed remnant: the healthy mesh's count and measure
    for name, changes in {"ok": {}, "measure": {"source_measure": 1.01 * measure},
                          "count": {"source_n_cells": n_ref + 1}}.items():
        remeshed[name] = tmp_path / f"remeshed-{name}"
        shutil.copytree(d / "r", remeshed[name])
        meta = json.loads((remeshed[name] / "mesh.json").read_text())
        meta.update({"remeshed": True, "source_n_cells": n_ref, "source_measure": measure, **changes})
        (remeshed[name] / "mesh.json").write_text(json.dumps(meta))
    from liverstudy.grow.step import healthy_reference
    from liverstudy.io.mesh_files import read_mesh
    vol = read_mesh(remeshed["ok"] / "mesh.msh").cell_volumes()
    src = meta["source_cells"]
    with xr.open_dataset(d / "p/perfusion.nc") as ref, xr.open_dataset(d / "h/homogenized.nc") as h:
        # supply_vessels: the healthy AV holds a supplying vessel, beta_supply above 1e-6 x its positive median
        b = h["beta_supply"].values
        assert np.array_equal(ref["supply_vessels"].values == 1, (b > 0) & (b >= 1e-6 * np.median(b[b > 0])))
        # where the healthy AV held none, its supply was only the floor's: no homeostatic reference, q_equi = 0
        unfed = ref.copy(deep=True)
        unfed["supply_vessels"].values[np.array(src[::7])] = 0
        q_equi, _ = healthy_reference(unfed, d / "p/perfusion.nc", remeshed["ok"] / "mesh.msh", vol * 1.5)
        fed = unfed["supply_vessels"].values[src] == 1
        assert 0 < fed.sum() < len(src) - len(src) // 8
        assert np.all(q_equi[~fed] == 0.0) and np.array_equal(q_equi[fed], ref.q_supply.values[src][fed])
    cases = [({"reference": tmp_path / "short.nc"}, (), "perfusion file of another mesh"),
             ({"reference": tmp_path / "scaled.nc"}, (), "cell volumes differ"),
             ({"mesh": remeshed["measure"] / "mesh.msh"}, (), "cell volumes differ"),
             ({"mesh": remeshed["count"] / "mesh.msh"}, (), "perfusion file of another mesh"),
             ({"mesh": cut_mesh / "mesh.msh"}, (), "source cells for"),
             ({}, ("--set", "perfusion.pressure_tolerance=0"), "perfusion at growth step 0 (t = 0 h)"),
             ({}, ("--set", "growth.remodelled_trees_h=[2, 6]"),
              "growth.remodelled_trees_h = [2, 6]: [6, 2.0] h (on the time steps) are not among")]
    for i, (paths, extra, message) in enumerate(cases):
        out = tmp_path / f"bad{i}" / "growth.nc"
        proc = _grow(cli, d, out, *extra, **paths)
        assert proc.returncode == 1 and message in proc.stderr, (message, proc.stderr[-1500:])
        assert not out.parent.exists() or not any(out.parent.iterdir())
    proc = _grow(cli, d, tmp_path / "bad" / "growth.nc", "--set", "growth.dt_h=3")
    assert proc.returncode == 2 and "'growth.t_end_h' = 4 is not a multiple of 'growth.dt_h' = 3" in proc.stderr


def test_grow_on_two_ranks_equals_serial(cli, tmp_path, grow_inputs):
    """`--ranks 2` (what the grow rule passes) restarts the step under mpirun."""
    import subprocess

    import xarray as xr

    from conftest import BIN, clean_mpi_env
    d = grow_inputs
    serial = tmp_path / "serial" / "growth.nc"
    assert _grow(cli, d, serial).returncode == 0
    par = tmp_path / "mpi" / "growth.nc"
    args = [str(BIN / "liverstudy"), "grow", "--ranks", "2", *TINY, "--set", "perfusion.min_cells_per_rank=100",
            "--mesh", str(d / "r/mesh.msh"),
            "--trees", str(d / "r/trees.nc"), "--coefficients", str(d / "rh/homogenized.nc"),
            "--reference", str(d / "p/perfusion.nc"), "--out", str(par)]
    proc = subprocess.run(args, capture_output=True, text=True, env=clean_mpi_env())
    assert proc.returncode == 0, proc.stderr[-3000:]
    with xr.open_dataset(serial) as a, xr.open_dataset(par) as b:
        assert a.attrs["mpi_ranks"] == 1 and b.attrs["mpi_ranks"] == 2
        for v in ("volume", "theta", "q_supply", "J", "step_theta_mean"):
            assert np.allclose(a[v].values, b[v].values, rtol=1e-7, atol=1e-9), v
    with xr.open_dataset(serial.parent / "remodelled-trees/trees-t4h.nc") as a, \
            xr.open_dataset(par.parent / "remodelled-trees/trees-t4h.nc") as b:
        assert np.allclose(a["position"].values, b["position"].values, atol=1e-8)
        assert np.allclose(a["radius"].values, b["radius"].values, rtol=1e-7, equal_nan=True)


@pytest.mark.parametrize("which", ["disk", "ball"])
def test_displacement_at_points_is_the_fe_field_inside_and_the_nearest_dof_outside(which, request):
    """u = A x + b (P1-exact, A not symmetric): displacement_at gives A x + b at interior points (z = 0 in
    2D) and, at points beyond the boundary, the value at the nearest mesh node (brute-force argmin)."""
    _, mesh = request.getfixturevalue(which)
    d = mesh.geometry.dim
    A = np.array([[0.11, -0.23, 0.05], [0.31, 0.07, -0.12], [-0.04, 0.19, 0.13]])[:d, :d]
    b = np.array([0.3, -0.7, 0.45])[:d]
    mech = Mechanics(mesh, 5.0, 0.35, alpha=0.0, u0=1.0)
    mech.u.interpolate(lambda x: A @ x[:d] + b[:, None])
    u_at = mech.displacement_at()
    rng = np.random.default_rng(2)
    inner = rng.uniform(-1.2, 1.2, (40, 3))
    if d == 2:
        inner[:, 2] = 0.4                               # off-plane coordinates are ignored
    got = u_at(inner)
    assert got.shape == (40, 3) and np.all(got[:, d:] == 0.0)
    assert np.abs(got[:, :d] - inner[:, :d] @ A.T - b).max() < 1e-12
    far = np.array([[9.0, 0.5, 0.0], [-0.3, -8.0, 0.0], [0.2, 0.1, 7.5]])[: (3 if d == 3 else 2)]
    nodes = mesh.geometry.x[:, :d]
    nearest = nodes[np.argmin(np.linalg.norm(nodes[None] - far[:, None, :d], axis=2), axis=1)]
    assert np.abs(u_at(far)[:, :d] - (nearest @ A.T + b)).max() < 1e-12


DISPLACEMENT_ON_RANKS = """
import sys
import numpy as np
import dolfinx
from mpi4py import MPI
from liverstudy.grow.mechanics import Mechanics
comm = MPI.COMM_WORLD
mesh = dolfinx.mesh.create_unit_cube(comm, 4, 4, 4)
A = np.array([[0.11, -0.23, 0.05], [0.31, 0.07, -0.12], [-0.04, 0.19, 0.13]])
b = np.array([0.3, -0.7, 0.45])
mech = Mechanics(mesh, 5.0, 0.35, alpha=0.0, u0=1.0)
mech.u.interpolate(lambda x: A @ x + b[:, None])
rng = np.random.default_rng(5)
inner = rng.uniform(0.05, 0.95, (30, 3))
far = np.array([[1.9, 0.41, 0.12], [-0.7, 0.66, 0.93], [0.29, 1.83, 0.58], [0.37, 0.14, -1.6], [2.2, 2.1, 0.8]])
u = mech.displacement_at()
got_in, got_far = u(inner), u(far)
nearest = np.clip(np.round(far * 4) / 4, 0.0, 1.0)            # the unit cube's nodes are the grid i / 4
err_in = np.abs(got_in - (inner @ A.T + b)).max()
err_far = np.abs(got_far - (nearest @ A.T + b)).max()
if comm.rank == 0:
    print("SIZE", comm.size, "ERR", err_in, err_far)
"""


def test_displacement_at_points_outside_is_collective_on_two_ranks(tmp_path):
    """Several points beyond the boundary on 2 ranks (the remodelled liver forest's vessels on the organ wall):
    every rank gets A x + b inside and the nearest node's value outside (a grid node of the unit cube)."""
    import re
    import subprocess
    import sys

    from conftest import clean_mpi_env
    script = tmp_path / "displacement.py"
    script.write_text(DISPLACEMENT_ON_RANKS)
    proc = subprocess.run(["mpirun", "-n", "2", "--oversubscribe", sys.executable, str(script)],
                          capture_output=True, text=True, timeout=120, env=clean_mpi_env())   # a hang: fail
    found = re.search(r"SIZE 2 ERR (\S+) (\S+)", proc.stdout)
    assert found, proc.stdout + proc.stderr[-3000:]
    assert float(found.group(1)) < 1e-12 and float(found.group(2)) < 1e-12


def test_the_regrowth_summary_by_hand():
    """Four cells (the last on the boundary), two output times: the full row over the healthy mesh, volume
    shares, interior volume-weighted q statistics, theta and the orphaned volume, all by hand; the paper's
    values in brackets only when asked for."""
    import xarray as xr

    from liverstudy.analysis.regrowth_summary import summary_rows, to_csv, to_markdown
    ref = xr.Dataset({"q_supply": ("cell", [2e-3, 4e-3, 7e-3, 9e-3, 50e-3]),
                      "cell_volume": ("cell", [1.0, 3.0, 2.0, 2.0, 2.0]),
                      "on_boundary": ("cell", [False, False, False, False, True])})
    v0 = np.array([1.5, 2.5, 2.0, 1.0])
    g = xr.Dataset({"q_supply": (("time_h", "cell"), [[0.1e-3, 6e-3, 9e-3, 1.0], [0.3e-3, 5e-3, 8e-3, 1.0]]),
                    "theta": (("time_h", "cell"), [[1.0, 1.0, 1.0, 1.0], [1.0, 1.3, 1.6, 1.9]]),
                    "J": (("time_h", "cell"), [[1.0, 1.0, 1.0, 1.0], [1.1, 1.3, 1.6, 1.9]]),
                    "volume": ("time_h", [7.0, 1.5 * 1.1 + 2.5 * 1.3 + 2.0 * 1.6 + 1.9]),
                    "cell_volume": ("cell", v0), "on_boundary": ("cell", [False, False, False, True]),
                    "q_equi": ("cell", [2e-3, 4e-3, 7e-3, 9e-3])}, coords={"time_h": [0.0, 300.0]})
    full, t0, t1 = summary_rows(g, ref)
    assert full["volume_mm3"] == 10.0
    mean = (2 * 1 + 4 * 3 + 7 * 2 + 9 * 2) / 8 * 1e-3
    assert full["q_mean"] == pytest.approx(mean)
    assert full["q_max"] == pytest.approx(9e-3)
    var = ((2e-3 - mean) ** 2 + 3 * (4e-3 - mean) ** 2 + 2 * (7e-3 - mean) ** 2 + 2 * (9e-3 - mean) ** 2) / 8
    assert full["q_std"] == pytest.approx(math.sqrt(var))
    assert t0["volume_percent"] == pytest.approx(70.0) and t0["q_max"] == pytest.approx(9e-3)
    assert t0["q_mean"] == pytest.approx((1.5 * 0.1 + 2.5 * 6 + 2.0 * 9) / 6.0 * 1e-3)
    assert t0["orphaned_volume_mm3"] == pytest.approx(1.5)               # 0.1e-3 < 0.1 x 2e-3
    assert t1["orphaned_volume_mm3"] == 0.0                               # 0.3e-3 > 0.2e-3
    assert t1["theta_mean"] == pytest.approx((1.5 + 2.5 * 1.3 + 2.0 * 1.6 + 1.9) / 7.0)
    assert (t1["theta_min"], t1["theta_max"]) == (1.0, 1.9)
    assert t1["volume_percent"] == pytest.approx(100 * 10.0 / 10.0)
    table = to_markdown([full, t0, t1], with_paper=True)
    assert "| full |  | 10 | 100.0 (100.0) | 9 (14.6) |" in table and "| resected | 300 |" in table
    assert "(14.6)" not in to_markdown([full, t0, t1], with_paper=False)
    assert to_csv([full, t0, t1]).splitlines()[2].startswith("resected,0,7,70,0.009,")


@pytest.mark.parametrize("z", [0.3, 0.5, 0.71])
def test_planar_sections_of_a_cube_tile_its_cross_section(z):
    """The unit cube in six Kuhn tetrahedra, skewed by x -> x + 0.4 z: each section z = c is the unit square
    shifted by 0.4 c, tiled without overlap by the tetrahedra's triangles and quadrilaterals."""
    from liverstudy.analysis.maps import section_polygons
    corners = np.array([[i & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], float)
    perms = [(0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)]
    cells = []
    for p in perms:
        path, v = [0], 0
        for axis in p:
            v |= 1 << axis
            path.append(v)
        cells.append(path)
    pts = corners.copy()
    pts[:, 0] += 0.4 * pts[:, 2]
    poly, cut = section_polygons(pts, np.array(cells), z)
    x, y = poly[..., 0], poly[..., 1]
    area = 0.5 * np.abs(np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1))
    assert len(cut) == 6 and area.sum() == pytest.approx(1.0, abs=1e-12)
    assert poly[..., 0].min() == pytest.approx(0.4 * z) and poly[..., 0].max() == pytest.approx(1 + 0.4 * z)
    assert {len(np.unique(q.round(12), axis=0)) for q in poly} == {3, 4}
