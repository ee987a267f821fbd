"""Per-tree compartments (homogenization.compartments: per_tree): every tree its own Darcy compartment.

The three-compartment tests of test_perfuse.py and test_homogenize.py run the same code with one
compartment per side; here: manufactured solutions with four and five compartments, the exact uniform
state of two supplying and two draining compartments by hand, mass balance, per-tree coefficients that
sum to the lumped ones where two supplying trees coincide (and then the same pressures), a split of
lumped coefficients that must leave pressures and growth unchanged, files and errors.
"""
from __future__ import annotations

import subprocess
from dataclasses import replace

import dolfinx
import dolfinx.fem.petsc
import numpy as np
import pytest
import scipy.sparse
import ufl
import xarray as xr
from mpi4py import MPI
from petsc4py import PETSc

from conftest import BIN, clean_mpi_env
from liverstudy import config as lsconfig
from liverstudy.fem import cellwise, compat
from liverstudy.homogenize.coefficients import Coefficients, supplied_cells, validate, with_beta_floor
from liverstudy.homogenize.compute import homogenize
from liverstudy.io.coefficients_files import from_dataset, to_dataset, write_coefficients
from liverstudy.io.mesh_files import write_mesh
from liverstudy.mesh import generate as meshgen
from liverstudy.perfuse.forms import UFLCoefficients, bilinear_form, linear_form
from liverstudy.perfuse.problem import PerfusionProblem
from liverstudy.perfuse.solver import LinearSolver
from liverstudy.trees.forest import Forest
from liverstudy.trees.generate import build_forest

ETA = 3.6e-6
K_MICRO = 1 / 180


# --------------------------------------------------------------------------- manufactured solutions

def _exact(x, d, n_supply, n_drain):
    """Smooth pressures, anisotropic varying K and varying beta for n_supply + 1 + n_drain compartments."""
    z = x[2] if d == 3 else 0
    pool = [1 + ufl.sin(ufl.pi * x[0]) * ufl.cos(ufl.pi * x[1]) + 0.5 * z, 0.4 + x[0] * x[1] ** 2 - 0.3 * z,
            ufl.cos(x[0] + 2 * x[1] - z), ufl.exp(0.5 * x[0] * x[1]) - z * z, ufl.sin(2 * x[1] - x[0]) + 0.2 * z]
    n = n_supply + 1 + n_drain
    p = tuple(pool[:n])
    K = []
    for i in range(n):
        a = 0.2 + 0.3 * i
        if d == 2:
            off = 0.1 * (i - 1.5)
            K.append(ufl.as_matrix([[1 + a + ufl.sin(x[0]), off], [off, 1 + a * x[1] ** 2]]))
        else:
            K.append(ufl.as_matrix([[1 + a + x[0], 0.1 * i, 0.05], [0.1 * i, 1.2 + a * x[1], 0.02 * i],
                                    [0.05, 0.02 * i, 0.8 + x[2]]]))
    beta_s = tuple(1 + 0.7 * k + x[0] * (k + 1) for k in range(n_supply))
    beta_d = tuple(2 + x[1] + 0.5 * k for k in range(n_drain))
    beta_out = tuple(0.5 + x[0] * x[1] + 0.3 * k for k in range(n_drain))
    return p, K, beta_s, beta_d, beta_out


def _mms_errors(d, n, degree, n_supply, n_drain):
    mesh = (dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, n, n) if d == 2
            else dolfinx.mesh.create_unit_cube(MPI.COMM_WORLD, n, n, n))
    x = ufl.SpatialCoordinate(mesh)
    p, K, bs, bd, bo = _exact(x, d, n_supply, n_drain)
    m = n_supply
    N = len(p)
    names = (*(f"s{k}" for k in range(n_supply)), "micro", *(f"d{k}" for k in range(n_drain)))
    c = UFLCoefficients(K=tuple(K), beta_supply=bs, beta_drain=bd, beta_out=bo, p_out=(0.0,) * n_drain,
                        source_in=(0.0,) * n_supply, names=names)
    # the strong form by hand: -div K_i grad p_i + exchange with the microcirculation (+ outflow)
    f = [-ufl.div(K[i] * ufl.grad(p[i])) for i in range(N)]
    for k in range(n_supply):
        f[k] += bs[k] * (p[k] - p[m])
        f[m] += bs[k] * (p[m] - p[k])
    for k in range(n_drain):
        j = m + 1 + k
        f[j] += bd[k] * (p[j] - p[m]) + bo[k] * p[j]
        f[m] += bd[k] * (p[m] - p[j])
    nrm = ufl.FacetNormal(mesh)
    g = tuple(ufl.dot(K[i] * ufl.grad(p[i]), nrm) for i in range(N))
    qd = 2 * degree + 4
    dx = compat.ufl_mesh_measure(mesh, qd)
    ds = ufl.Measure("ds", domain=mesh, metadata={"quadrature_degree": qd})
    P = compat.pressure_space(mesh, degree, N)
    A = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(bilinear_form(P, c, dx)))
    A.assemble()
    b = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(linear_form(P, c, dx, f=f, g=g, ds=ds)))
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    ph = dolfinx.fem.Function(P)
    LinearSolver(mesh.comm, "direct", block_size=N).solve(A, b, compat.petsc_vec(ph))
    ph.x.scatter_forward()
    e = [ph[i] - p[i] for i in range(N)]
    l2 = np.sqrt(sum(cellwise.integral(mesh, ei * ei, 2 * degree + 6) for ei in e))
    h1 = np.sqrt(sum(cellwise.integral(mesh, ufl.inner(ufl.grad(ei), ufl.grad(ei)), 2 * degree + 6) for ei in e))
    return l2, h1


@pytest.mark.parametrize("d, degree, sizes, n_supply, n_drain",
                         [(2, 2, (4, 8, 16), 2, 1), (2, 1, (4, 8, 16), 2, 2), (3, 1, (3, 6, 12), 2, 1)],
                         ids=["P2-triangles-4", "P1-triangles-5", "P1-tetrahedra-4"])
def test_manufactured_solution_with_per_tree_compartments_converges_at_the_optimal_rates(d, degree, sizes,
                                                                                         n_supply, n_drain):
    """Two supplying (artery, portal), micro and one or two draining compartments: L2 rate p+1, H1 rate p."""
    errs = np.array([_mms_errors(d, n, degree, n_supply, n_drain) for n in sizes])
    rates = np.log(errs[:-1] / errs[1:]) / np.log(np.array(sizes[1:]) / np.array(sizes[:-1]))[:, None]
    print(f"d={d} P{degree} {n_supply}+1+{n_drain} compartments: L2, H1 rates {rates.round(3).tolist()}")
    assert abs(rates[-1, 0] - (degree + 1)) < 0.2, rates
    assert abs(rates[-1, 1] - degree) < 0.2, rates


# --------------------------------------------------------------------------- hand-made coefficients

@pytest.fixture(scope="module")
def disk(tmp_path_factory):
    d = tmp_path_factory.mktemp("ptdisk")
    mesh = meshgen.disk(5.0, 0.6)
    write_mesh(mesh, d / "mesh.msh", {})
    return mesh, d / "mesh.xdmf", d


def _four_uniform(m, dim, theta=(0.3, 0.8), bs=(2.0, 5.0), bd=(3.0, 1.5), bo=(4.0, 0.7), p_out=(0.1, 0.02)):
    """Constant coefficients of two supplying and two draining compartments."""
    I = np.broadcast_to(0.7 * np.eye(dim), (2, m, dim, dim)).copy()
    col = lambda v: np.repeat(np.asarray(v, float)[:, None], m, axis=1)
    return Coefficients(K_supply=I, K_drain=1.3 * I, beta_supply=col(bs), beta_drain=col(bd), beta_out=col(bo),
                        p_out=col(p_out), source_in=col(theta), supply_trees=("artery", "portal"),
                        drain_trees=("left_vein", "right_vein"))


@pytest.mark.parametrize("lumping", [False, True], ids=["consistent", "lumped"])
def test_uniform_sources_give_the_pressures_of_the_hand_solved_point_balance(disk, lumping):
    """theta_s, beta constant, two draining compartments: with gamma_d = beta_d beta_out,d / (beta_d + beta_out,d)
    p_m = (sum theta + sum gamma_d p_out,d) / sum gamma_d, p_d = (beta_d p_m + beta_out,d p_out,d) /
    (beta_d + beta_out,d), p_s = p_m + theta_s / beta_s."""
    mesh_np, xdmf, _ = disk
    mesh = compat.read_mesh(xdmf)
    theta, bs, bd, bo, p_out = (0.3, 0.8), (2.0, 5.0), (3.0, 1.5), (4.0, 0.7), (0.1, 0.02)
    prob = PerfusionProblem(mesh, _four_uniform(len(mesh_np.cells), 2), 0.01, degree=2, solver="direct",
                            mass_lumping=lumping)
    assert prob.names == ("artery", "portal", "micro", "left_vein", "right_vein")
    prob.solve()
    gamma = [bd[k] * bo[k] / (bd[k] + bo[k]) for k in range(2)]
    p_m = (sum(theta) + sum(g * po for g, po in zip(gamma, p_out))) / sum(gamma)
    want = {"p_artery": p_m + theta[0] / bs[0], "p_portal": p_m + theta[1] / bs[1], "p_micro": p_m,
            **{f"p_{n}": (bd[k] * p_m + bo[k] * p_out[k]) / (bd[k] + bo[k])
               for k, n in enumerate(("left_vein", "right_vein"))}}
    cells = prob.cell_results()
    for name, value in want.items():
        assert np.abs(cells[name] - value).max() < 1e-12, name
    assert np.abs(cells["q_artery"] - 0.3).max() < 1e-12 and np.abs(cells["q_portal"] - 0.8).max() < 1e-12
    assert np.abs(cells["q_supply"] - 1.1).max() < 1e-12 and np.abs(cells["q_micro"]).max() < 1e-12
    assert np.abs(cells["q_drain"] + 1.1).max() < 1e-12
    assert np.abs(cells["w_portal_magnitude"]).max() < 1e-11


def _random_four(mesh, seed=2):
    rng = np.random.default_rng(seed)
    m, d = len(mesh.cells), mesh.dim
    A = rng.normal(size=(3, m, d, d))
    K = np.einsum("smij,smkj->smik", A, A) + 0.05 * np.eye(d)
    xc = mesh.centroids()
    out_region = (xc[:, 1] < -2.0).astype(float)
    return Coefficients(K_supply=K[:2], K_drain=0.5 * K[2:], beta_supply=rng.uniform(1, 20, (2, m)),
                        beta_drain=rng.uniform(1, 20, (1, m)), beta_out=50.0 * out_region[None],
                        p_out=0.05 * out_region[None],
                        source_in=np.stack([np.exp(-(xc ** 2).sum(1)), 0.3 * np.exp(-((xc - 1.0) ** 2).sum(1))]),
                        supply_trees=("hepatic_artery", "portal_vein"), drain_trees=("hepatic_vein",))


@pytest.mark.parametrize("lumping", [False, True], ids=["consistent", "lumped"])
@pytest.mark.parametrize("solver", ["direct", "iterative"])
def test_per_tree_mass_balance_and_pointwise_exchange_balance(disk, solver, lumping):
    mesh_np, xdmf, _ = disk
    mesh = compat.read_mesh(xdmf)
    c = _random_four(mesh_np)
    prob = PerfusionProblem(mesh, c, K_MICRO, degree=2, solver=solver, rtol=1e-11, mass_lumping=lumping)
    info = prob.solve()
    mb = prob.mass_balance()
    assert info.method == solver and info.n_dofs == 4 * prob.P.dofmap.index_map.size_global
    assert mb["inflow"] == pytest.approx(float(np.sum(c.source_in.sum(0) * mesh_np.cell_volumes())), rel=1e-12)
    assert abs(mb["mass_balance_relative"]) < (1e-12 if solver == "direct" else 1e-9)
    q = prob.cell_results()
    scale = np.abs(q["q_supply"]).max()
    assert np.abs(q["q_hepatic_artery"] + q["q_portal_vein"] - q["q_supply"]).max() < 1e-13 * scale
    assert np.abs(q["q_supply"] + q["q_micro"] + q["q_hepatic_vein"]).max() < 1e-12 * scale
    assert np.array_equal(q["q_drain"], q["q_hepatic_vein"])


def test_lumped_matrix_of_four_compartments_is_the_stiffness_plus_the_hand_built_nodal_couplings(disk):
    """Per node, order (artery, portal, micro, vein): [[wa, 0, -wa, 0], [0, wp, -wp, 0],
    [-wa, -wp, wa + wp + wd, -wd], [0, 0, -wd, wd + wo]]."""
    mesh_np, xdmf, _ = disk
    mesh = compat.read_mesh(xdmf)
    c = _random_four(mesh_np, seed=5)
    lumped = PerfusionProblem(mesh, c, K_MICRO, degree=2, solver="direct", mass_lumping=True)
    consistent = PerfusionProblem(mesh, c, K_MICRO, degree=2, solver="direct")
    lumped.assemble()
    uc = consistent.coefficients
    no_zeroth_order = replace(uc, beta_supply=(0.0, 0.0), beta_drain=(0.0,), beta_out=(0.0,))
    stiff = dolfinx.fem.form(bilinear_form(consistent.P, no_zeroth_order, compat.ufl_mesh_measure(mesh, 4)))
    S = dolfinx.fem.petsc.assemble_matrix(stiff)
    S.assemble()
    to_scipy = lambda M: scipy.sparse.csr_matrix(M.getValuesCSR()[::-1], shape=M.getSize())
    D = (to_scipy(lumped.A) - to_scipy(S)).toarray()
    w = lumped.lumped.w
    wa, wp, wd, wo = w["supply"][0], w["supply"][1], w["drain"][0], w["out"][0]
    want = np.zeros_like(D)
    r = 4 * np.arange(len(wa))
    for (i, j), val in {(0, 0): wa, (0, 2): -wa, (2, 0): -wa, (1, 1): wp, (1, 2): -wp, (2, 1): -wp,
                        (2, 2): wa + wp + wd, (2, 3): -wd, (3, 2): -wd, (3, 3): wd + wo}.items():
        want[r + i, r + j] = val
    assert np.abs(D - want).max() < 1e-12 * np.abs(want).max()
    assert np.isclose(wp.sum(), np.sum(c.beta_supply[1] * mesh_np.cell_volumes()), rtol=1e-12)


def _split(c: Coefficients, share: float) -> Coefficients:
    """The lumped supply compartment as two per-tree compartments carrying share and 1 - share of it."""
    two = lambda a: np.stack([share * a, (1 - share) * a])
    return replace(c, K_supply=two(c.K_supply), beta_supply=two(c.beta_supply), source_in=two(c.source_in),
                   K_drain=c.K_drain[None], beta_drain=c.beta_drain[None], beta_out=c.beta_out[None],
                   p_out=c.p_out[None], supply_trees=("a", "b"), drain_trees=("v",))


def test_a_supply_split_in_unequal_shares_has_the_lumped_pressures_in_both_parts(disk):
    """K, beta, theta of the supply split 0.3 / 0.7: p_a = p_b = p_supply of the lumped solve is the exact
    solution of the four equations, so both pressures, p_micro, p_v and q_supply equal the lumped ones."""
    from test_perfuse import _random
    mesh_np, xdmf, _ = disk
    mesh = compat.read_mesh(xdmf)
    c = _random(mesh_np, seed=7)
    one = PerfusionProblem(mesh, c, K_MICRO, degree=2, solver="direct")
    one.solve()
    lumped = one.cell_results()
    two = PerfusionProblem(mesh, _split(c, 0.3), K_MICRO, degree=2, solver="direct")
    two.solve()
    split = two.cell_results()
    scale = np.abs(lumped["p_supply"]).max()
    for got, want in (("p_a", "p_supply"), ("p_b", "p_supply"), ("p_micro", "p_micro"), ("p_v", "p_drain")):
        assert np.abs(split[got] - lumped[want]).max() < 1e-10 * scale, got
    assert np.abs(split["q_a"] - 0.3 * lumped["q_supply"]).max() < 1e-9 * np.abs(lumped["q_supply"]).max()
    assert np.abs(split["q_supply"] - lumped["q_supply"]).max() < 1e-9 * np.abs(lumped["q_supply"]).max()


def test_growth_driven_by_the_total_supply_inflow_is_unchanged_by_splitting_the_supply(tmp_path):
    """The growth stimulus with per-tree compartments is the total supply inflow into the microcirculation:
    a 0.35 / 0.65 split of the doubled-inflow disk grows exactly like the lumped one."""
    from test_grow import _fields
    from liverstudy.grow.loop import run_growth
    mesh_np = meshgen.disk(5.0, 1.0)
    write_mesh(mesh_np, tmp_path / "mesh.msh", {})
    mesh = compat.read_mesh(tmp_path / "mesh.xdmf")
    cfg = lsconfig.load(None, ["perfusion.degree=1", "growth.t_end_h=20", "growth.output_times_h=[0, 20]"])
    vol = mesh_np.cell_volumes()
    healthy = PerfusionProblem(mesh, _fields(mesh_np), K_MICRO, degree=1, solver="direct")
    healthy.solve()
    ref = healthy.cell_results()
    runs = [run_growth(mesh, c, ref["q_supply"], ref["p_micro"], cfg["growth"], cfg["perfusion"], vol)
            for c in (_fields(mesh_np, 2.0), _split(_fields(mesh_np, 2.0), 0.35))]
    assert runs[0].volume[-1] > 1.01 * runs[0].volume[0]
    assert np.allclose(runs[1].volume, runs[0].volume, rtol=1e-9, atol=0)
    assert np.allclose(runs[1].snapshots[20.0]["q_supply"], runs[0].snapshots[20.0]["q_supply"], rtol=1e-7,
                       atol=1e-9 * np.abs(runs[0].snapshots[20.0]["q_supply"]).max())


# --------------------------------------------------------------------------- homogenization of a forest

def _with_copy_of_supply_tree(f: Forest, name: str, first: str = "portal") -> Forest:
    """The forest plus a second supplying tree ``name`` that coincides with the first (renamed ``first``), node
    for node."""
    k = next(i for i, t in enumerate(f.trees) if t.kind == "supply")
    nodes = np.flatnonzero(f.tree == k)
    new = np.full(f.n_nodes, -1)
    new[nodes] = f.n_nodes + np.arange(len(nodes))
    parent = np.where(f.parent[nodes] >= 0, new[np.maximum(f.parent[nodes], 0)], -1)
    cat = lambda a, b: np.concatenate([a, b])
    return f.replace(position=cat(f.position, f.position[nodes]), parent=cat(f.parent, parent),
                     tree=cat(f.tree, np.full(len(nodes), len(f.trees))), radius=cat(f.radius, f.radius[nodes]),
                     flow=cat(f.flow, f.flow[nodes]), pressure=cat(f.pressure, f.pressure[nodes]),
                     active=cat(f.active, f.active[nodes]),
                     trees=(*(replace(t, name=first) if i == k else t for i, t in enumerate(f.trees)),
                            replace(f.trees[k], name=name)))


@pytest.fixture(scope="module")
def disk_forest():
    cfg = lsconfig.resolve({"domain": {"kind": "disk", "radius": 8.0, "mesh_size": 0.8},
                            "trees": {"annealing": {"rounds": 1}}})
    for net in cfg["trees"]["networks"].values():
        net["terminals"] = 300
    mesh = meshgen.disk(8.0, 0.8)
    return mesh, build_forest(mesh, cfg["domain"], cfg["trees"])


def test_two_coinciding_supplying_trees_have_per_tree_coefficients_that_sum_to_the_lumped_ones(disk_forest,
                                                                                               tmp_path):
    mesh_np, forest = disk_forest
    f = _with_copy_of_supply_tree(forest, "copy")
    thresh = float(np.nanquantile(f.radius, 0.6))
    lumped = homogenize(mesh_np, f, 2.0, thresh, None, ETA)
    per_tree = homogenize(mesh_np, f, 2.0, thresh, None, ETA, "per_tree")
    assert per_tree.supply_names == ("portal", "copy") and per_tree.drain_names == ("drain",)
    assert per_tree.K_supply.shape == (2, *lumped.K_supply.shape)
    for name in ("K_supply", "beta_supply", "source_in"):
        a, b = per_tree.stacked(name)
        assert np.array_equal(a, b), name                   # the two trees coincide
        assert np.allclose(a + b, getattr(lumped, name), rtol=1e-12, atol=1e-14 * np.abs(a).max()), name
    for name in ("K_drain", "beta_drain", "beta_out", "p_out", "sink_rate"):
        assert np.array_equal(per_tree.stacked(name)[0], getattr(lumped, name)), name
    attrs = per_tree.attrs
    assert attrs["compartments"] == "per_tree" and attrs["supply_compartments"] == "portal copy"
    assert attrs["Q_perf_copy"] == attrs["Q_perf_portal"] == pytest.approx(0.5 * lumped.attrs["Q_perf_supply"])
    assert abs(attrs["mass_balance_in_relative"]) < 1e-12 and abs(attrs["mass_balance_out_relative"]) < 1e-12
    assert attrs["inflow"] == pytest.approx(lumped.attrs["inflow"], rel=1e-12)
    # and the perfusion: both supplying pressures are the lumped p_supply
    write_mesh(mesh_np, tmp_path / "mesh.msh", {})
    mesh = compat.read_mesh(tmp_path / "mesh.xdmf")
    results = []
    for c in (lumped, per_tree):
        prob = PerfusionProblem(mesh, with_beta_floor(c, 1e-3)[0], K_MICRO, degree=1, solver="direct")
        prob.solve()
        results.append(prob.cell_results())
    one, two = results
    scale = np.abs(one["p_supply"]).max()
    for name in ("p_portal", "p_copy"):
        assert np.abs(two[name] - one["p_supply"]).max() < 1e-9 * scale, name
    assert np.abs(two["p_micro"] - one["p_micro"]).max() < 1e-9 * scale
    assert np.abs(two["q_supply"] - one["q_supply"]).max() < 1e-8 * np.abs(one["q_supply"]).max()


def test_an_artery_and_a_portal_vein_of_their_own_keep_their_own_pressure_levels(disk_forest):
    """Two different supplying trees (the copy at 1.6 x the pressures): per tree, each compartment's mean
    pressure lies at its own tree's level; lumped averages them into one."""
    mesh_np, forest = disk_forest
    f = _with_copy_of_supply_tree(forest, "artery")
    hi = f.tree == len(f.trees) - 1
    f = f.replace(pressure=np.where(hi, 1.6 * f.pressure, f.pressure),
                  trees=(*f.trees[:-1], replace(f.trees[-1], root_pressure=1.6 * f.trees[-1].root_pressure,
                                                 pressure_drop=1.6 * f.trees[-1].pressure_drop)))
    thresh = float(np.nanquantile(f.radius, 0.6))
    c = homogenize(mesh_np, f, 2.0, thresh, None, ETA, "per_tree")
    p_bar = c.p_supply_bar
    both = np.isfinite(p_bar).all(axis=0)
    assert both.sum() > 0.5 * len(mesh_np.cells)
    assert np.allclose(p_bar[1, both], 1.6 * p_bar[0, both], rtol=1e-12)
    assert c.attrs["p_micro_ref_artery"] == pytest.approx(1.6 * c.attrs["p_micro_ref_portal"], rel=1e-12)
    # beta per tree from its own pressure difference: the same flows over 1.6 x the drop
    assert np.allclose(c.beta_supply[1, both], c.beta_supply[0, both] / 1.6, rtol=1e-10)


def test_per_tree_names_that_clash_with_the_compartments_are_refused(disk_forest):
    mesh_np, forest = disk_forest
    f = _with_copy_of_supply_tree(forest, "micro")
    with pytest.raises(ValueError, match="trees.networks.micro: with homogenization.compartments: per_tree"):
        homogenize(mesh_np, f, 2.0, 0.05, None, ETA, "per_tree")
    g = _with_copy_of_supply_tree(forest, "artery", first="supply")    # two supplying trees, one called 'supply'
    with pytest.raises(ValueError, match="trees.networks.supply: .*rename the tree"):
        homogenize(mesh_np, g, 2.0, 0.05, None, ETA, "per_tree")
    with pytest.raises(ValueError, match="homogenization.compartments must be lumped or per_tree, got 'two'"):
        homogenize(mesh_np, forest, 2.0, 0.05, None, ETA, "two")
    with pytest.raises(ValueError, match="homogenization.compartments"):
        lsconfig.resolve({"homogenization": {"compartments": "two"}})


# --------------------------------------------------------------------------- files

def test_per_tree_coefficients_round_trip_validate_and_floor_per_compartment(disk, tmp_path):
    mesh_np, _, _ = disk
    c = _random_four(mesh_np)
    ds = to_dataset(c)
    assert ds["K_supply"].dims == ("supply_compartment", "cell", "i", "j")
    assert ds["supply_compartment"].values.tolist() == ["hepatic_artery", "portal_vein"]
    back = from_dataset(ds)
    assert back.supply_trees == c.supply_trees and back.drain_trees == c.drain_trees
    for name, a in c.arrays().items():
        assert np.array_equal(getattr(back, name), a), name
    validate(back, len(mesh_np.cells), 2, mesh_np.centroids())
    write_coefficients(c, mesh_np, tmp_path / "h.nc", tmp_path / "h.xdmf")
    assert from_dataset(xr.open_dataset(tmp_path / "h.nc")).supply_trees == ("hepatic_artery", "portal_vein")
    assert "beta_supply_portal_vein" in (tmp_path / "h.xdmf").read_text()
    # the second compartment broken: named
    bad = c.beta_supply.copy()
    bad[1, 3] = -1.0
    with pytest.raises(ValueError, match="beta_supply of compartment portal_vein is negative in 1 cells"):
        validate(replace(c, beta_supply=bad), len(mesh_np.cells), 2)
    with pytest.raises(ValueError, match=r"K_supply has shape \(1, "):
        validate(replace(c, K_supply=c.K_supply[:1]), len(mesh_np.cells), 2)
    # the floor: each compartment against its own median
    low = c.beta_supply.copy()
    low[0, :5] = 0.0
    low[1] *= 100.0
    floored, counts = with_beta_floor(replace(c, beta_supply=low), 0.01)
    assert np.allclose(floored.beta_supply[0, :5], 0.01 * np.median(low[0][low[0] > 0]), rtol=1e-14)
    assert np.array_equal(floored.beta_supply[1], low[1])
    assert counts["beta_supply_floored_cells"] == 5
    assert (counts["floored_cells_hepatic_artery"], counts["floored_cells_portal_vein"]) == (5, 0)
    # supplied where either supplying tree has a vessel above its floor: unsupplied only where both have none
    both = low.copy()
    both[1, 3:8] = 0.0
    assert np.flatnonzero(~supplied_cells(replace(c, beta_supply=both), 0.01)).tolist() == [3, 4]


def test_cli_perfuse_writes_every_compartment_and_mpi_matches_serial(disk, cli, tmp_path):
    mesh_np, _, d = disk
    coeff = tmp_path / "homogenized.nc"
    to_dataset(_random_four(mesh_np)).to_netcdf(coeff)
    serial = tmp_path / "serial" / "perfusion.nc"
    opts = ["--set", "perfusion.solver=iterative", "--set", "perfusion.preconditioner=fieldsplit"]
    cli("perfuse", *opts, "--mesh", d / "mesh.msh", "--coefficients", coeff, "--out", serial, check=True)
    par = tmp_path / "mpi" / "perfusion.nc"
    proc = subprocess.run(["mpirun", "-n", "2", str(BIN / "liverstudy"), "perfuse", *opts,
                           "--mesh", str(d / "mesh.msh"), "--coefficients", str(coeff), "--out", str(par)],
                          capture_output=True, text=True, env=clean_mpi_env())
    assert proc.returncode == 0, proc.stderr
    a, b = xr.open_dataset(serial), xr.open_dataset(par)
    assert a.attrs["compartments"] == "hepatic_artery portal_vein micro hepatic_vein"
    assert a["compartment"].values.tolist() == ["hepatic_artery", "portal_vein", "micro", "hepatic_vein"]
    for v in ("p_hepatic_artery", "p_portal_vein", "p_micro", "p_hepatic_vein", "q_supply", "q_portal_vein",
              "q_drain", "w_hepatic_artery"):
        assert float(np.abs(a[v] - b[v]).max()) < 1e-7 * float(np.abs(a[v]).max()), v
    assert np.allclose(a["q_hepatic_artery"] + a["q_portal_vein"], a["q_supply"], rtol=1e-12, atol=1e-15)
    assert abs(a.attrs["mass_balance_relative"]) < 1e-8
    assert serial.with_suffix(".png").stat().st_size > 20_000
