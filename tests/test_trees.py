"""Vascular trees: optimality of the pieces, hydraulic invariants, non-intersection, files."""
import math
import re

import numpy as np
import pytest
from segment_oracles import closest_distance
import xarray as xr
from scipy.optimize import minimize

from liverstudy import config as lsconfig
from liverstudy.io.forest_files import ForestFileError, read_forest, write_forest
from liverstudy.mesh import generate as meshgen
from liverstudy.mesh.locate import MeshLocator
from liverstudy.trees.annealing import anneal
from liverstudy.trees.forest import levels, subtree_terminal_counts
from liverstudy.trees.forest import TreeError
from liverstudy.trees.generate import build_forest
from liverstudy.trees.geometry import optimize_geometry, weighted_length
from liverstudy.trees.intersect import find_violations, segment_distance
from liverstudy.trees.power import murray_radius, segment_power, weight_coefficient
from liverstudy.trees.stats import strahler, tree_statistics
from liverstudy.trees.topology import hierarchical_tree

ETA, M_B = 3.6e-6, 0.6


def test_weight_is_the_power_at_the_murray_radius():
    Q = np.array([0.01, 1.0, 80.0])
    r = murray_radius(Q, ETA, M_B)
    w = weight_coefficient(ETA, M_B) * Q ** (2 / 3)
    assert np.allclose(segment_power(1.0, r, Q, ETA, M_B), w, rtol=1e-14)
    # and the Murray radius minimises the power of a segment
    for q in Q:
        res = minimize(lambda rr: segment_power(1.0, rr[0], q, ETA, M_B), [0.5 * murray_radius(q, ETA, M_B)],
                       method="Nelder-Mead", options={"xatol": 1e-12, "fatol": 1e-16})
        assert res.x[0] == pytest.approx(murray_radius(q, ETA, M_B), rel=1e-5)


def test_geometry_of_one_branch_node_is_the_weighted_fermat_point():
    x = np.array([[0, 10, 0], [1, 1, 0], [-5, -3, 0], [6, -4, 0]], float)
    parent = np.array([-1, 0, 1, 1])
    w = np.array([0, 2.0, 1.2, 1.0])
    fixed = np.array([1, 0, 1, 1], bool)
    res = optimize_geometry(x, parent, w, fixed, tol=1e-15, max_iter=20000, min_length=1e-12)
    ref = minimize(lambda p: sum(wi * np.linalg.norm(p - x[i, :2]) for i, wi in ((0, 2.0), (2, 1.2), (3, 1.0))),
                   [0.0, 0.0], method="Nelder-Mead", options={"xatol": 1e-12, "fatol": 1e-15, "maxiter": 5000})
    assert res.converged
    assert res.f_after == pytest.approx(ref.fun, rel=1e-10)
    assert np.allclose(res.position[1, :2], ref.x, atol=1e-4)
    assert res.position[1, 2] == 0.0


def test_geometry_is_the_global_optimum_of_a_small_tree():
    rng = np.random.default_rng(3)
    terms = rng.uniform(-5, 5, (12, 3))
    x, parent, fixed = hierarchical_tree(np.array([0.0, 8.0, 0.0]), terms)
    nt = subtree_terminal_counts(parent)
    w = nt ** (2 / 3)
    delta = 1e-3
    res = optimize_geometry(x, parent, w, fixed, tol=1e-14, max_iter=20000, min_length=delta)
    free = np.flatnonzero(~fixed)

    def f(v):
        y = x.copy()
        y[free] = v.reshape(-1, 3)
        return weighted_length(y, parent, w, delta)
    ref = minimize(f, x[free].ravel(), method="L-BFGS-B", options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 20000})
    assert res.f_after <= ref.fun * (1 + 1e-9)
    assert res.f_after < res.f_before


def _f(x, parent, scale):
    nt = subtree_terminal_counts(parent)
    return weighted_length(x, parent, scale * nt ** (2 / 3))


@pytest.mark.parametrize("relocate", [0, 2])
def test_annealing_delta_f_is_exact(relocate):
    rng = np.random.default_rng(4)
    terminals = np.pad(rng.uniform(-7, 7, (300, 2)), ((0, 0), (0, 1)))
    x, parent, fixed = hierarchical_tree(np.array([0.0, 10.0, 0.0]), terminals)
    nt = subtree_terminal_counts(parent)
    f0 = _f(x, parent, 1.0)
    res = anneal(x, parent, nt, ~fixed, 1.0, 20000, 1e-2, 1e-5, 8, seed=5, relocate=relocate)
    assert res.accepted > 0
    f1 = _f(res.position, res.parent, 1.0)
    assert f1 - f0 == pytest.approx(res.delta_f, rel=1e-9, abs=1e-9 * f0)
    assert np.array_equal(res.nterm, subtree_terminal_counts(res.parent))
    levels(res.parent)                                   # still one connected, acyclic tree
    assert np.all(res.position[fixed] == x[fixed])       # roots and terminals never move


def test_segment_distance_against_brute_force():
    rng = np.random.default_rng(0)
    p0, p1, q0, q1 = (rng.normal(size=(300, 3)) for _ in range(4))
    p1[:5] = p0[:5] + (q1[:5] - q0[:5])          # parallel
    q1[5:10] = q0[5:10]                            # a point
    d, s, t = segment_distance(p0, p1, q0, q1)
    u = np.linspace(0, 1, 401)
    brute = np.empty(len(d))
    for i in range(len(d)):
        P = p0[i] + u[:, None] * (p1[i] - p0[i])
        Q = q0[i] + u[:, None] * (q1[i] - q0[i])
        brute[i] = np.min(np.linalg.norm(P[:, None] - Q[None, :], axis=2))
    assert np.all(d <= brute + 1e-12) and np.all(brute - d < 1e-2)
    cp, cq = p0 + s[:, None] * (p1 - p0), q0 + t[:, None] * (q1 - q0)
    assert np.allclose(np.linalg.norm(cp - cq, axis=1), d)


def test_strahler_orders():
    assert strahler(np.array([-1, 0, 1, 1, 2, 2])).tolist() == [0, 2, 2, 1, 1, 1]
    assert strahler(np.array([-1, 0, 1, 1, 2, 2, 3, 3])).tolist() == [0, 3, 2, 2, 1, 1, 1, 1]


def _cfg(domain, n=150, **trees):
    cfg = lsconfig.resolve({"domain": domain, "trees": dict({"annealing": {"rounds": 2}}, **trees)})
    for net in cfg["trees"]["networks"].values():
        net["terminals"] = n
    return cfg


@pytest.fixture(scope="module")
def disk_case():
    cfg = _cfg({"kind": "disk", "radius": 10.0, "mesh_size": 1.0}, n=400)
    mesh = meshgen.disk(10.0, 1.0)
    return mesh, cfg, build_forest(mesh, cfg["domain"], cfg["trees"])


@pytest.fixture(scope="module")
def ellipsoid_case():
    cfg = _cfg({"kind": "ellipsoid", "semi_axes": [10.0, 8.0, 6.0], "mesh_size": 1.5}, n=300)
    mesh = meshgen.ellipsoid((10.0, 8.0, 6.0), 1.5)
    return mesh, cfg, build_forest(mesh, cfg["domain"], cfg["trees"])


@pytest.fixture(scope="module")
def liver_case():
    cfg = _cfg({"kind": "liver", "liver_scale": 0.5, "mesh_size": 6.0}, n=300,
               networks={"hepatic_artery": {"kind": "supply", "terminals": 300, "flow": 40.0,
                                            "root_pressure": 1.2, "pressure_drop": 0.9},
                         "portal_vein": {"kind": "supply", "terminals": 300, "flow": 160.0,
                                         "root_pressure": 0.5, "pressure_drop": 0.2},
                         "hepatic_vein": {"kind": "drain", "terminals": 300, "flow": 200.0,
                                          "root_pressure": 0.0, "pressure_drop": 0.3}})
    mesh = meshgen.liver(0.5, 6.0)
    return mesh, cfg, build_forest(mesh, cfg["domain"], cfg["trees"])


@pytest.mark.parametrize("case", ["disk_case", "ellipsoid_case", "liver_case"])
def test_tree_invariants(case, request):
    mesh, cfg, forest = request.getfixturevalue(case)
    x, parent = forest.position, forest.parent
    n = forest.n_nodes
    lv = levels(parent)                                             # connected and acyclic
    assert sum(len(v) for v in lv) == n
    seg = forest.segments()
    nchild = np.bincount(parent[seg], minlength=n)
    for i, info in enumerate(forest.trees):
        mine = forest.tree == i
        term = np.flatnonzero(mine & (nchild == 0) & (parent >= 0))
        assert len(term) == info.n_terminals
        # equal terminal flow and Kirchhoff
        assert np.allclose(forest.flow[term], info.flow / len(term), rtol=1e-13)
        root = np.flatnonzero(mine & (parent < 0))
        assert len(root) == 1
        top = np.flatnonzero(parent == root[0])
        assert forest.flow[top].sum() == pytest.approx(info.flow, rel=1e-12)
        # equal pressure drop from the root to every terminal
        dp = forest.pressure[term] - info.root_pressure
        assert np.allclose(np.abs(dp), info.pressure_drop, rtol=0, atol=1e-12 * info.pressure_drop)
        assert np.all(np.sign(dp) == (-1 if info.kind == "supply" else 1))
    inner = seg[nchild[seg] > 0]
    inflow = np.zeros(n)
    np.add.at(inflow, parent[seg], forest.flow[seg])
    assert np.allclose(inflow[inner], forest.flow[inner], rtol=1e-12)
    # Poiseuille on every segment, Murray at every bifurcation
    ell = np.linalg.norm(x[seg] - x[parent[seg]], axis=1)
    pois = 8 * 3.6e-6 * ell * forest.flow[seg] / (math.pi * forest.radius[seg] ** 4)
    assert np.allclose(np.abs(forest.pressure[seg] - forest.pressure[parent[seg]]), pois, rtol=1e-9, atol=1e-13)
    r3 = np.zeros(n)
    np.add.at(r3, parent[seg], forest.radius[seg] ** 3)
    bif = seg[nchild[seg] >= 2]
    assert np.allclose(r3[bif], forest.radius[bif] ** 3, rtol=1e-12)
    # terminals in the domain, no two trees closer than r_a + r_b + eps
    locator = MeshLocator(mesh)
    leaves = forest.terminals()
    assert locator.contains(x[leaves]).all()
    if mesh.dim == 3:
        assert locator.segments_inside(x[parent[seg]], x[seg], 0.5 * cfg["domain"]["mesh_size"]).all()
    v = find_violations(x, parent, forest.radius, forest.tree, cfg["trees"]["clearance"])
    assert len(v) == 0
    assert forest.attrs["kirchhoff_max_rel"] < 1e-12 and forest.attrs["murray_max_rel"] < 1e-12


def _pairs(v):
    return set(zip(v.a.tolist(), v.b.tolist()))


def test_incremental_violation_check_equals_the_full_check(ellipsoid_case):
    _, cfg, forest = ellipsoid_case
    x, parent, radius, tree = forest.position.copy(), forest.parent, forest.radius, forest.tree
    eps = cfg["trees"]["clearance"]
    rng = np.random.default_rng(4)
    x[rng.choice(len(x), 200, replace=False)] += rng.normal(scale=0.5, size=(200, 3))
    before = find_violations(x, parent, radius, tree, eps)
    assert len(before) > 10
    moved = rng.choice(len(x), 100, replace=False)
    x[moved] += rng.normal(scale=0.5, size=(100, 3))
    changed = np.zeros(len(x), bool)
    changed[moved] = True
    changed[np.isin(parent, moved)] = True          # the segments starting at a moved node
    keep = ~changed[before.a] & ~changed[before.b]
    incremental = find_violations(x, parent, radius, tree, eps, changed=changed,
                                  also=(before.a[keep], before.b[keep]))
    full = find_violations(x, parent, radius, tree, eps)
    assert _pairs(incremental) == _pairs(full)
    # padded radii: every pair closer than pad_a + pad_b + eps, the violations among them
    pad = 1.5 * radius
    near = find_violations(x, parent, radius, tree, eps, pad=pad)
    assert _pairs(near.violated()) == _pairs(full) and len(near) > len(full)
    assert np.all(near.distance <= pad[near.a] + pad[near.b] + eps)
    assert np.allclose(near.required, radius[near.a] + radius[near.b] + eps)


def test_repair_frees_a_thin_vessel_between_two_thicker_ones():
    from liverstudy.trees.forest import TreeInfo
    from liverstudy.trees.repair import repair_intersections
    from liverstudy.trees.hydraulics import forest_hydraulics

    # two parallel supply vessels 1 mm apart; a thin draining vessel through the gap
    x = np.array([[0, 0, -10], [0, 0, -5], [-0.5, 0, -1.5], [-0.5, 0, 1.5], [0.5, 0, -1.5],
                  [0.5, 0, 1.5], [0, -10, 0], [0, 0, 0], [-1, 10, 0], [1, 10, 0]], float)
    parent = np.array([-1, 0, 1, 2, 1, 4, -1, 6, 7, 7])
    tree = np.array([0, 0, 0, 0, 0, 0, 1, 1, 1, 1])
    fixed = np.array([1, 0, 0, 1, 0, 1, 1, 0, 1, 1], bool)
    infos = [TreeInfo("supply", "supply", 1.0, 0.5, 1000.0, 2),
             TreeInfo("drain", "drain", 0.0, 0.5, 1.0, 2)]
    _, radius, _ = forest_hydraulics(x, parent, tree, infos, ETA)
    assert len(find_violations(x, parent, radius, tree, 0.01)) >= 4
    locator = MeshLocator(meshgen.ellipsoid((30.0, 30.0, 30.0), 6.0))
    r = repair_intersections(x, parent, tree, fixed, infos, ETA, 0.01, False, locator, 60,
                             np.random.default_rng(12345))
    assert r.history[-1] == 0 and r.n_repaired >= 1
    assert len(find_violations(r.x, r.parent, r.radius, r.tree, 0.01)) == 0
    assert np.allclose(r.pressure[[3, 5]], 0.5) and np.allclose(r.pressure[[8, 9]], 0.5)
    assert np.allclose(r.flow[[3, 5, 8, 9]], [500, 500, 0.5, 0.5])


def _along(end, spot, r, eps, n_min):
    """Where IndexView.margin samples the vessel from ``end`` to ``spot``: t = 1/n ... 1, at least n_min points
    and at most r + eps apart."""
    n = max(n_min, math.ceil(np.linalg.norm(spot - end) / (r + eps)))
    return np.arange(1, n + 1) / n


def _wall_clearance(points, a, b, r):
    """Exact distance of each point (k, 3) from the nearest wall of the vessels a[j] -> b[j] of radii r[j]."""
    d = b - a
    t = np.clip(np.einsum("kjc,jc->kj", points[:, None] - a[None], d) / np.einsum("jc,jc->j", d, d), 0.0, 1.0)
    foot = a[None] + t[..., None] * d[None]
    return np.min(np.linalg.norm(points[:, None] - foot, axis=2) - r[None], axis=1)


def test_margin_of_a_spot_is_the_least_wall_clearance_along_the_moved_vessels():
    """IndexView.margin against exact point-vessel distances: vessels from fixed ends to candidate spots, sampled
    at most r + eps apart, clearance of the other trees' walls minus the vessel's radius and epsilon, +inf where
    no wall is within reach."""
    from liverstudy.trees.intersect import OtherTrees

    rng = np.random.default_rng(8)
    x, parent, tree = _chains(rng, 24, 20, 8.0, 0.25)
    radius = rng.uniform(0.02, 0.2, len(parent))
    view = OtherTrees().view(0, x, parent, radius, tree)
    centre = rng.uniform(2, 6, 3)
    ends, radii, eps, reach = centre + rng.normal(scale=0.3, size=(3, 3)), np.array([0.05, 0.12, 0.08]), 0.01, 0.5
    spots = np.vstack([rng.uniform(0, 8, (30, 3)), centre + rng.normal(scale=0.4, size=(30, 3))])
    got = np.array([view.margin(ends, radii, spot, 5, reach, eps) for spot in spots])
    segs = np.flatnonzero((parent >= 0) & (tree != 0))
    want = np.full(len(spots), np.inf)
    for k, spot in enumerate(spots):
        for end, r in zip(ends, radii):
            t = _along(end, spot, r, eps, 5)
            assert len(t) > 5 or np.linalg.norm(spot - end) <= 5 * (r + eps)
            clear = _wall_clearance(end + t[:, None] * (spot - end), x[parent[segs]], x[segs], radius[segs])
            if np.any(clear < reach):
                want[k] = min(want[k], np.min(clear[clear < reach]) - r - eps)
    finite = np.isfinite(want)
    assert 15 < finite.sum() < len(spots) - 15
    assert np.array_equal(np.isfinite(got), finite)
    assert np.allclose(got[finite], want[finite], rtol=0, atol=1e-9)


def test_a_long_moved_vessel_sees_a_thin_one_it_would_cross_between_the_minimum_samples():
    """A vessel 13 mm long (8 samples: 1.6 mm apart) that would cross a vessel of another tree 0.9 mm from its
    end: the margin is negative and within half a sample spacing of the exact least clearance (the clearance
    changes by at most the distance moved along the vessel)."""
    from liverstudy.trees.intersect import OtherTrees

    x = np.array([[0.9, -4.0, 0.3], [0.9, 4.0, -0.2], [5.0, 5.0, 5.0], [5.2, 5.1, 5.0]])
    parent, tree = np.array([-1, 0, -1, 2]), np.array([1, 1, 0, 0])
    radius = np.array([0.0, 0.04, 0.0, 0.05])
    view = OtherTrees().view(0, x, parent, radius, tree)
    end, spot, r, eps = np.zeros((1, 3)), np.array([13.0, 0.5, 0.0]), np.array([0.07]), 0.02
    got = view.margin(end, r, spot, 8, 0.5, eps)
    u = np.linspace(0.0, 1.0, 20001)[1:]
    exact = np.min(_wall_clearance(u[:, None] * spot, x[[0]], x[[1]], radius[[1]])) - r[0] - eps
    assert exact < -0.05
    assert exact <= got <= exact + 0.5 * (r[0] + eps) and got < 0


def test_the_repair_restarts_its_escalations_after_20_rounds_without_a_new_least_count():
    """repair.stalled on violation histories: falling counts never stall; a history whose last 20 rounds all
    lie above its earlier least does, and again only 20 rounds after a restart."""
    from liverstudy.trees.repair import STALL_ROUNDS, stalled

    assert STALL_ROUNDS == 20
    falling = [5000 // (k + 1) + 3 for k in range(60)]
    assert not any(stalled(falling[:n]) for n in range(1, 61))
    tail = [900, 700, 41] + [57, 44, 63, 90, 120, 48, 52, 77, 60, 45, 43, 58, 66, 71, 49, 42, 50, 63, 80, 95]
    assert [n for n in range(1, len(tail) + 1) if stalled(tail[:n])] == [23]
    assert not stalled(tail[:22]) and not stalled(tail[:23] + [40])
    again = tail + [60] * 25
    assert [n for n in range(24, len(again) + 1) if stalled(again[:n], restarted=23)] == list(range(43, 49))
    assert not stalled([9] * 20) and stalled([9] * 21) is False and stalled([8] + [9] * 20)


def test_compiled_pushes_repair_exactly_as_the_python_loop(monkeypatch):
    """The repair of a liver forest (three trees, voxel grid) with the pushes compiled and in Python: the same
    rounds, moves and forest (to rounding)."""
    import copy
    from liverstudy.trees import generate

    runs = []

    def both(x, parent, tree, fixed, *args, **kwargs):
        for compiled in (False, True):
            rng_args = list(args)
            rng_args[-1] = copy.deepcopy(args[-1])              # the same random stream for both
            runs.append(original(x.copy(), parent.copy(), tree.copy(), fixed.copy(), *rng_args, **kwargs,
                                 compiled=compiled))
        return runs[-1]

    original = generate.repair_intersections
    monkeypatch.setattr(generate, "repair_intersections", both)
    cfg = _cfg({"kind": "liver", "liver_scale": 0.5, "mesh_size": 6.0}, n=4000,
               networks={"hepatic_artery": {"kind": "supply", "terminals": 1, "flow": 40.0, "root_pressure": 1.2,
                                            "pressure_drop": 0.9},
                         "portal_vein": {"kind": "supply", "terminals": 1, "flow": 160.0, "root_pressure": 0.5,
                                         "pressure_drop": 0.2},
                         "hepatic_vein": {"kind": "drain", "terminals": 1, "flow": 200.0, "root_pressure": 0.0,
                                          "pressure_drop": 0.3}})
    build_forest(meshgen.liver(0.5, 6.0), cfg["domain"], cfg["trees"])
    python, compiled = runs[:2]
    assert python.history[0] > 1000 and len(python.history) > 5 and python.timing["stuck_steps"] > 0
    assert compiled.history == python.history
    assert compiled.timing["pushes"] > 100 and compiled.timing["splits"] > 100
    for key in ("pushes", "splits", "relocations", "stuck_steps"):
        assert compiled.timing[key] == python.timing[key], key
    assert (compiled.n_repaired, compiled.n_terminals_moved) == (python.n_repaired, python.n_terminals_moved)
    assert np.array_equal(compiled.parent, python.parent) and np.array_equal(compiled.tree, python.tree)
    assert np.allclose(compiled.x, python.x, rtol=0, atol=1e-12)


def test_best_spot_is_the_first_largest_margin_above_the_floor():
    """IndexView.best_spot (which leaves a spot once it cannot win) against the margins of all spots one by one,
    on a kept index with moved segments (base and delta) and on a fresh one."""
    from liverstudy.trees.intersect import OtherTrees

    rng = np.random.default_rng(13)
    x, parent, tree = _chains(rng, 24, 20, 8.0, 0.25)
    radius = rng.uniform(0.02, 0.2, len(parent))
    others = OtherTrees()
    fresh = others.view(1, x, parent, radius, tree)
    x[rng.choice(len(x), 8, replace=False)] += rng.normal(scale=0.4, size=(8, 3))
    kept = others.view(1, x, parent, radius, tree)
    assert kept.delta is not None and fresh.delta is None
    for view in (fresh, kept):
        for trial in range(20):
            ends, radii = rng.uniform(0, 8, (3, 3)), rng.uniform(0.02, 0.15, 3)
            spots = ends[0] + rng.normal(scale=0.8, size=(12, 3))
            margins = np.array([view.margin(ends, radii, spot, 8, 0.6, 0.01) for spot in spots])
            finite = margins[np.isfinite(margins)]
            for floor in (-1.0, float(np.median(finite)) if len(finite) else 0.0, 10.0):
                want = int(np.argmax(margins)) if margins.max() > floor else -1
                k, gain = view.best_spot(ends, radii, spots, 8, 0.6, 0.01, floor)
                assert k == want
                assert gain == (margins[want] if want >= 0 else floor)


def test_annealing_and_geometry_improve_the_power(disk_case):
    _, _, forest = disk_case
    for t in forest.trees:
        a = t.attrs
        assert a["f_annealed"] <= a["f_initial_topology_optimal_geometry"] < a["f_initial"]


def test_statistics(disk_case):
    _, _, forest = disk_case
    s = tree_statistics(forest, 0)
    assert s["n_terminals"] == 400 and s["n_bifurcations"] == 399
    assert s["murray_exponent_median"] == pytest.approx(3.0, abs=1e-6)
    assert 0 < s["radius_ratio_mean"] < 1 and s["strahler_max"] >= 5
    seg = forest.segments(0)
    ell = forest.lengths(seg)
    assert s["blood_volume_mm3"] == pytest.approx(np.sum(np.pi * forest.radius[seg] ** 2 * ell))


def test_forest_file_roundtrip_and_vtp(disk_case, tmp_path):
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy

    _, _, forest = disk_case
    paths = write_forest(forest, tmp_path / "trees.nc", {"liverstudy_step": "trees"})
    back = read_forest(paths[0])
    for name in ("position", "parent", "tree", "radius", "flow", "pressure", "active"):
        assert np.array_equal(getattr(back, name), getattr(forest, name), equal_nan=True)
    assert [t.name for t in back.trees] == ["supply", "drain"]
    assert back.trees[0].attrs["eta"] == ETA
    with xr.open_dataset(paths[0]) as ds:
        assert ds["radius"].attrs["units"] == "mm" and ds.attrs["supply_n_terminals"] == 400
    reader = vtk.vtkXMLPolyDataReader()
    reader.SetFileName(str(paths[1]))
    reader.Update()
    poly = reader.GetOutput()
    assert poly.GetNumberOfLines() == len(forest.segments())
    r = vtk_to_numpy(poly.GetCellData().GetArray("radius"))
    assert np.array_equal(r, forest.radius[forest.segments()])
    assert poly.GetCellData().GetArray("strahler") is not None


def test_forest_file_errors(tmp_path):
    with pytest.raises(ForestFileError, match="not found"):
        read_forest(tmp_path / "none.nc")
    xr.Dataset({"position": (("node", "xyz"), np.zeros((2, 3)))}).to_netcdf(tmp_path / "bad.nc")
    with pytest.raises(ForestFileError, match="missing variables parent"):
        read_forest(tmp_path / "bad.nc")


def test_root_outside_the_domain_is_refused_naming_the_nearest_boundary_point():
    """The message gives the distance to the boundary and a point on it (disk of radius 10: closed forms)."""
    cfg = _cfg({"kind": "disk", "radius": 10.0, "mesh_size": 1.0}, n=10)
    cfg["trees"]["networks"]["supply"]["root"] = [3.0, 14.0, 0.0]
    with pytest.raises(TreeError, match=r"trees.networks.supply.root = \[3.0, 14.0, 0.0\] lies outside") as err:
        build_forest(meshgen.disk(10.0, 1.0), cfg["domain"], cfg["trees"])
    m = re.search(r"outside the domain, ([\d.]+) mm from the mesh's nearest boundary node \[([^\]]+)\]",
                  str(err.value))
    exact = np.hypot(3.0, 14.0) - 10.0              # to the circle; boundary nodes are 1 mm apart on it
    assert exact - 0.005 <= float(m.group(1)) <= exact + 0.03
    near = np.array([float(v) for v in m.group(2).split(",")])
    assert np.linalg.norm(near - 10.0 * np.array([3.0, 14.0, 0.0]) / np.hypot(3.0, 14.0)) < 0.6
    assert "domain.mesh_size = 1 mm" in str(err.value)


def test_two_trees_of_one_kind_on_a_2d_domain_are_refused_naming_them():
    """On the disk the supplying trees are lifted above the plane and the draining ones below: a second
    supplying tree would cross the first with no way around it."""
    nets = {"artery": {"kind": "supply", "flow": 20.0, "root_pressure": 0.8, "pressure_drop": 0.6},
            "portal": {"kind": "supply", "flow": 60.0, "root_pressure": 0.4, "pressure_drop": 0.2},
            "vein": {"kind": "drain", "flow": 80.0}}
    for net in nets.values():
        net["terminals"] = 40
    cfg = _cfg({"kind": "disk", "radius": 10.0, "mesh_size": 1.0}, n=40, networks=nets)
    with pytest.raises(TreeError, match="^trees.networks: artery, portal are all supply trees, but on a 2D "):
        build_forest(meshgen.disk(10.0, 1.0), cfg["domain"], cfg["trees"])


def test_roots_closer_than_their_vessels_are_refused_at_once_naming_both_keys():
    """Two supply roots 0.8 mm apart whose root vessels need r_a + r_b + eps > 0.8 mm: no repair can part
    them (both ends are fixed), so the build stops in its first repair round with the radii it found."""
    nets = {"artery": {"kind": "supply", "flow": 40.0, "root_pressure": 1.0, "pressure_drop": 0.9,
                       "root": [0.0, 7.0, 0.0]},
            "portal": {"kind": "supply", "flow": 160.0, "root_pressure": 1.0, "pressure_drop": 0.2,
                       "root": [0.8, 7.0, 0.0]},
            "vein": {"kind": "drain", "flow": 200.0, "root_pressure": 0.0, "pressure_drop": 0.05}}
    for net in nets.values():
        net["terminals"] = 60
    cfg = _cfg({"kind": "ellipsoid", "semi_axes": [10.0, 8.0, 6.0], "mesh_size": 1.5}, n=60, networks=nets)
    with pytest.raises(TreeError) as err:
        build_forest(meshgen.ellipsoid((10.0, 8.0, 6.0), 1.5), cfg["domain"], cfg["trees"])
    msg = str(err.value)
    assert "roots of trees artery and portal are 0.80 mm apart" in msg
    assert "trees.networks.portal.root" in msg and "trees.networks.artery.root" in msg
    r_a, r_b = (float(v) for v in re.search(r"radii ([\d.]+) and ([\d.]+) mm", msg).groups())
    need = float(re.search(r"need ([\d.]+) mm", msg).group(1))
    assert need == pytest.approx(r_a + r_b + cfg["trees"]["clearance"], abs=0.011) and need > 0.8


def test_same_seed_same_forest_other_seed_other_forest():
    mesh = meshgen.disk(5.0, 1.0)
    cfg = _cfg({"kind": "disk", "radius": 5.0, "mesh_size": 1.0}, n=60)
    a = build_forest(mesh, cfg["domain"], cfg["trees"])
    b = build_forest(mesh, cfg["domain"], cfg["trees"])
    assert np.array_equal(a.position, b.position) and np.array_equal(a.parent, b.parent)
    cfg["trees"]["seed"] = 2
    c = build_forest(mesh, cfg["domain"], cfg["trees"])
    assert not np.array_equal(a.position[: len(c.position)], c.position[: len(a.position)])


def test_min_length_is_enforced():
    from liverstudy.trees.generate import enforce_min_length

    rng = np.random.default_rng(8)
    x, parent, fixed = hierarchical_tree(np.array([0.0, 5.0, 0.0]), rng.uniform(-3, 3, (40, 3)))
    branch = np.flatnonzero(~fixed)
    x[branch[5]] = x[np.flatnonzero(parent == branch[5])[0]]       # collapse onto a child
    x[branch[9]] = x[parent[branch[9]]]                             # and onto a parent
    assert enforce_min_length(x, parent, fixed, 0.05) == 0
    seg = np.flatnonzero(parent >= 0)
    assert np.linalg.norm(x[seg] - x[parent[seg]], axis=1).min() >= 0.05 - 1e-12


@pytest.mark.parametrize("chunk", [None, 7])
def test_no_intersections_by_brute_force_over_all_pairs(disk_case, chunk, monkeypatch):
    """Every pair of segments of different trees (~1,600 x 1,600), exact distances: the forest has no violation,
    and a perturbed copy's violations are exactly the pairs find_violations reports (also when it measures the
    candidate pairs' distances in blocks of 7)."""
    if chunk:
        monkeypatch.setattr("liverstudy.trees.intersect.DISTANCE_CHUNK", chunk)
    _, cfg, f = disk_case
    eps = cfg["trees"]["clearance"]

    def brute(x):
        sa, sb = f.segments(0), f.segments(1)
        d = closest_distance(x[f.parent[sa]][:, None], x[sa][:, None], x[f.parent[sb]][None], x[sb][None])
        bad = d <= f.radius[sa][:, None] + f.radius[sb][None] + eps
        return {(int(sa[i]), int(sb[j])) for i, j in zip(*np.nonzero(bad))}

    def found(x):
        v = find_violations(x, f.parent, f.radius, f.tree, eps)
        return {(int(min(a, b, key=lambda n: f.tree[n])), int(max(a, b, key=lambda n: f.tree[n])))
                for a, b in zip(v.a, v.b)}

    assert brute(f.position) == set() == found(f.position)
    x = f.position.copy()
    rng = np.random.default_rng(3)
    moved = rng.choice(np.flatnonzero(f.parent >= 0), 60, replace=False)
    x[moved, :2] += rng.normal(scale=0.5, size=(60, 2))
    x[moved, 2] = 0.0                                   # back into the plane: crossings
    assert len(brute(x)) > 10 and brute(x) == found(x)


# --------------------------------------------------------------------------- hand-sized trees

ETA = 3.6e-6
X4 = np.array([[0.0, 0.0, 0.0], [1.3, 0.4, 0.0], [2.1, 1.5, 0.2], [2.4, -0.6, -0.1]])


def _poiseuille(a, b, q, r):
    return 8 * ETA * np.linalg.norm(X4[b] - X4[a]) * q / (math.pi * r**4)


def test_segment_power_by_hand():
    """l 2.3 mm, r 0.4 mm, Q 1.7 mm^3/s, m_b 0.6e-3: m_b pi l r^2 + 8 eta l Q^2 / (pi r^4)."""
    want = 0.6e-3 * math.pi * 2.3 * 0.16 + 8 * ETA * 2.3 * 1.7**2 / (math.pi * 0.4**4)
    assert segment_power(np.array([2.3]), np.array([0.4]), np.array([1.7]), ETA, 0.6e-3)[0] == \
        pytest.approx(want, rel=1e-14)


def test_check_hydraulics_reports_each_broken_law_by_its_hand_residual():
    from liverstudy.trees.hydraulics import Hydraulics, check_hydraulics
    parent = np.array([-1, 0, 1, 1])
    q = np.array([np.nan, 0.7, 0.3, 0.4])
    r = np.array([np.nan, np.cbrt(0.11**3 + 0.13**3), 0.11, 0.13])
    p = np.zeros(4)
    p[0] = 1.1
    p[1] = p[0] - _poiseuille(0, 1, 0.7, r[1])
    p[2], p[3] = p[1] - _poiseuille(1, 2, 0.3, 0.11), p[1] - _poiseuille(1, 3, 0.4, 0.13)
    ok = check_hydraulics(X4, parent, Hydraulics(q, r, p), ETA)
    assert max(ok.values()) < 1e-13 and set(ok) == {"kirchhoff_max_rel", "poiseuille_max_rel", "murray_max_rel"}
    q_bad = q.copy()
    q_bad[1] = 0.77
    res = check_hydraulics(X4, parent, Hydraulics(q_bad, r, p), ETA)
    assert res["kirchhoff_max_rel"] == pytest.approx(0.07 / 0.77, rel=1e-12)
    assert res["poiseuille_max_rel"] == pytest.approx(0.07 / 0.77, rel=1e-12)   # dp(0.7) against dp(0.77)
    r_bad = r.copy()
    r_bad[1] *= 1.1
    res = check_hydraulics(X4, parent, Hydraulics(q, r_bad, p), ETA)
    assert res["murray_max_rel"] == pytest.approx(abs(1 - 1.1**3) / 1.1**3, rel=1e-12)
    p_bad = p.copy()
    p_bad[2] = p[1] - 1.05 * _poiseuille(1, 2, 0.3, 0.11)
    res = check_hydraulics(X4, parent, Hydraulics(q, r, p_bad), ETA)
    assert res["poiseuille_max_rel"] == pytest.approx(0.05, rel=1e-9) and res["kirchhoff_max_rel"] < 1e-13


def test_fixed_radius_pressures_fall_along_supply_and_rise_along_drain_trees():
    """Two copies of the hand tree, supply (root 1.1) and drain (root 0.05); the drain's branch 3 is sealed."""
    from liverstudy.trees.forest import TreeInfo
    from liverstudy.trees.hydraulics import fixed_radius_pressures
    x = np.concatenate([X4, X4])
    parent = np.array([-1, 0, 1, 1, -1, 4, 5, 5])
    tree = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    flow = np.array([np.nan, 0.7, 0.3, 0.4, np.nan, 0.3, 0.3, 0.0])
    radius = np.array([np.nan, 0.15, 0.11, 0.13, np.nan, 0.14, 0.1, 0.12])
    infos = (TreeInfo("s", "supply", 1.1, 0.3, 0.7, 2), TreeInfo("d", "drain", 0.05, 0.02, 0.3, 2))
    p = fixed_radius_pressures(x, parent, flow, radius, tree, infos, ETA)
    p1 = 1.1 - _poiseuille(0, 1, 0.7, 0.15)
    d1 = 0.05 + _poiseuille(0, 1, 0.3, 0.14)
    want = [1.1, p1, p1 - _poiseuille(1, 2, 0.3, 0.11), p1 - _poiseuille(1, 3, 0.4, 0.13),
            0.05, d1, d1 + _poiseuille(1, 2, 0.3, 0.1), d1]
    assert p == pytest.approx(want, rel=1e-13)


def test_weighted_length_smoothing_and_the_geometry_iteration_record():
    """f_delta = sum w sqrt(l^2 + delta^2) by hand; the result records f before/after, the iteration count and
    the relative decrease of the last iteration; the caller's positions are not touched."""
    x = np.array([[0.0, 0, 0], [1.9, 0.7, 0], [3.1, 1.6, 0], [3.4, -0.8, 0.2]])
    parent = np.array([-1, 0, 1, 1])
    w = np.array([0.0, 0.09, 0.05, 0.06])                       # small: f below 1
    ell = np.linalg.norm(x[1:] - x[parent[1:]], axis=1)
    assert weighted_length(x, parent, w, 0.3) == pytest.approx(np.sum(w[1:] * np.sqrt(ell**2 + 0.09)), rel=1e-14)
    fixed = np.array([True, False, True, True])
    x0 = x.copy()
    three = optimize_geometry(x, parent, w, fixed, tol=0.0, max_iter=3, min_length=0.3)
    assert np.array_equal(x, x0)
    assert three.iterations == 3 and not three.converged
    assert three.f_before == weighted_length(x0, parent, w, 0.3)
    two = optimize_geometry(x, parent, w, fixed, tol=0.0, max_iter=2, min_length=0.3)
    assert three.rel_change == pytest.approx((two.f_after - three.f_after) / two.f_after, rel=1e-9)
    assert 0 < three.f_after < two.f_after < three.f_before < 1
    y, f = x0, None
    for _ in range(3):                                  # three single iterations are three iterations
        one = optimize_geometry(y, parent, w, fixed, tol=0.0, max_iter=1, min_length=0.3)
        y, f = one.position, one.f_after
        assert one.iterations == 1
    assert f == pytest.approx(three.f_after, rel=1e-12) and np.allclose(y, three.position, atol=1e-12)
    none = optimize_geometry(x, parent, w, fixed, tol=0.0, max_iter=0, min_length=0.3)
    assert none.iterations == 0 and np.array_equal(none.position, x0) and none.f_after == none.f_before
    done = optimize_geometry(x, parent, w, fixed, tol=1e-3, max_iter=300, min_length=0.3)
    assert done.converged and 0 <= done.rel_change < 1e-3 and isinstance(done.iterations, int)


def test_solve_hydraulics_gives_a_flowless_branch_no_radius_and_its_parent_s_pressure():
    """Terminal 3 draws nothing: its segment gets radius 0 and node 3 the pressure of node 1; the rest is the
    two-segment tree 0 -> 1 -> 2 (Poiseuille with the Murray radius of the root segment from the pressure drop)."""
    from liverstudy.trees.hydraulics import solve_hydraulics
    parent = np.array([-1, 0, 1, 1])
    q = np.array([0.0, 0.0, 0.45, 0.0])
    for kind, sign in (("supply", -1.0), ("drain", 1.0)):
        h = solve_hydraulics(X4, parent, q, ETA, 0.9, 0.25, kind)
        assert h.flow[1:].tolist() == [0.45, 0.45, 0.0] and np.isnan(h.flow[0]) and np.isnan(h.radius[0])
        assert h.radius[3] == 0.0 and h.pressure[3] == h.pressure[1]
        assert h.radius[2] == pytest.approx(h.radius[1], rel=1e-14)        # one child: Murray r_c = r_p
        assert h.pressure[2] == pytest.approx(0.9 + sign * 0.25, rel=1e-12)
        assert h.pressure[1] == pytest.approx(0.9 + sign * _poiseuille(0, 1, 0.45, h.radius[1]), rel=1e-12)
    # a whole branch without flow: 0 -> 1 -> {2, 3}, 3 -> {4, 5}, only 2 draws
    x6 = np.vstack([X4, [[3.0, -1.5, 0.3], [3.2, 0.1, -0.4]]])
    h = solve_hydraulics(x6, np.array([-1, 0, 1, 1, 3, 3]), np.array([0, 0, 0.45, 0, 0, 0.0]), ETA, 0.9, 0.25,
                         "supply")
    assert h.radius[3:].tolist() == [0.0, 0.0, 0.0] and h.pressure[3:].tolist() == [h.pressure[1]] * 3
    with pytest.raises(ValueError, match="unknown tree kind 'artery'"):
        solve_hydraulics(X4, parent, q, ETA, 0.9, 0.25, "artery")
    with pytest.raises(ValueError, match=r"positions must be an \(n, 3\) array .*\(4, 2\)"):
        solve_hydraulics(X4[:, :2], parent, q, ETA, 0.9, 0.25, "supply")


def test_forest_hydraulics_shares_the_flow_among_the_active_terminals_of_each_tree():
    """Two trees; tree 0's terminal 3 is inactive, tree 1 (root 4, not node 0) has a terminal right at its root."""
    from liverstudy.trees.forest import TreeInfo
    from liverstudy.trees.hydraulics import forest_hydraulics
    x = np.concatenate([X4, X4 + [0.0, 5.0, 0.0]])
    parent = np.array([-1, 0, 1, 1, -1, 4, 4, 6])
    tree = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    infos = (TreeInfo("s", "supply", 1.1, 0.3, 0.7, 2), TreeInfo("d", "drain", 0.05, 0.02, 0.3, 2))
    active = np.ones(8, bool)
    active[3] = False
    flow, radius, pressure = forest_hydraulics(x, parent, tree, infos, ETA, active)
    assert np.allclose(flow, [np.nan, 0.7, 0.7, 0.0, np.nan, 0.15, 0.15, 0.15], equal_nan=True)
    assert pressure[2] == pytest.approx(1.1 - 0.3) and pressure[5] == pytest.approx(0.07)
    assert pressure[7] == pytest.approx(0.07) and radius[3] == 0.0
    all_on = forest_hydraulics(x, parent, tree, infos, ETA)[0]
    assert np.allclose(all_on[1:4], [0.7, 0.35, 0.35])
    with pytest.raises(IndexError):         # a node of a third tree, with two trees described
        forest_hydraulics(x, parent, np.array([0, 0, 0, 0, 1, 1, 1, 2]), infos, ETA)


def test_check_hydraulics_on_single_children_flowless_branches_and_a_lone_segment():
    from liverstudy.trees.hydraulics import Hydraulics, check_hydraulics
    # 0 -> 1 -> 2 -> {3, 4}; 4 carries nothing (radius 0); node 1 has one child
    x = np.vstack([X4, [[2.6, 2.2, 0.0]]])
    x[3] = [3.3, 2.0, 0.4]
    parent = np.array([-1, 0, 1, 2, 2])
    q = np.array([np.nan, 0.5, 0.5, 0.5, 0.0])
    r = np.array([np.nan, 0.14, 0.14, 0.14, 0.0])
    p = np.zeros(5)
    p[0] = 1.0
    for child in (1, 2, 3):
        p[child] = p[parent[child]] - 8 * ETA * np.linalg.norm(x[child] - x[parent[child]]) * q[child] / (
            math.pi * r[child] ** 4)
    p[4] = p[2]
    ok = check_hydraulics(x, parent, Hydraulics(q, r, p), ETA)
    assert all(v < 1e-13 for v in ok.values())          # the radius-0 branch is left out of Poiseuille
    q_bad = q.copy()
    q_bad[1] = 0.55                                      # node 1 has a single child: Kirchhoff broken there
    assert check_hydraulics(x, parent, Hydraulics(q_bad, r, p), ETA)["kirchhoff_max_rel"] == \
        pytest.approx(0.05 / 0.55, rel=1e-12)
    r_bad = r.copy()
    r_bad[2] = 0.15                                      # single child at node 1: Murray is not asked there
    res = check_hydraulics(x, parent, Hydraulics(q, r_bad, p), ETA)
    assert res["murray_max_rel"] == pytest.approx(abs(0.14**3 - 0.15**3) / 0.15**3, rel=1e-12)
    one = Hydraulics(np.array([np.nan, 0.3]), np.array([np.nan, 0.1]),
                     np.array([1.0, 1.0 - _poiseuille(0, 1, 0.3, 0.1)]))
    lone = check_hydraulics(X4[:2], np.array([-1, 0]), one, ETA)
    assert lone == {"kirchhoff_max_rel": 0.0, "poiseuille_max_rel": pytest.approx(0.0, abs=1e-13),
                    "murray_max_rel": 0.0}
    dry = Hydraulics(np.array([np.nan, 0.0]), np.array([np.nan, 0.0]), np.array([1.0, 1.0]))
    assert check_hydraulics(X4[:2], np.array([-1, 0]), dry, ETA)["poiseuille_max_rel"] == 0.0


def test_one_active_terminal_draws_the_whole_flow():
    from liverstudy.trees.forest import TreeInfo
    from liverstudy.trees.hydraulics import forest_hydraulics
    parent = np.array([-1, 0, 1, 1])
    active = np.array([True, True, True, False])
    flow = forest_hydraulics(X4, parent, np.zeros(4, np.int64), (TreeInfo("s", "supply", 1.1, 0.3, 0.7, 1),), ETA,
                             active)[0]
    assert flow[1:].tolist() == [0.7, 0.7, 0.0]
    fork = forest_hydraulics(X4[:3], np.array([-1, 0, 0]), np.zeros(3, np.int64),
                             (TreeInfo("s", "supply", 1.1, 0.3, 0.7, 2),), ETA)[0]
    assert fork[1:].tolist() == [0.35, 0.35]                 # both terminals hang on the root


def test_paper_trees_in_the_full_size_organ_stay_inside_and_reach_every_segment():
    """Hepatic artery, portal vein and hepatic vein (the paper's flows and pressure drops), 1,000 terminals each,
    in the anatomical organ at scale 1: no segment leaves the mesh (the mesh locator every 0.1 mm, independent
    of the grid the build uses), no two trees touch, and every Couinaud segment holds terminals of every tree."""
    from liverstudy.mesh.liver import couinaud_segments
    nets = {"hepatic_artery": {"kind": "supply", "flow": 4000.0, "root_pressure": 1.276, "pressure_drop": 1.176},
            "portal_vein": {"kind": "supply", "flow": 16000.0, "root_pressure": 0.317, "pressure_drop": 0.217},
            "hepatic_vein": {"kind": "drain", "flow": 20000.0, "root_pressure": 0.0, "pressure_drop": 0.045}}
    for net in nets.values():
        net["terminals"] = 1000
    cfg = _cfg({"kind": "liver", "mesh_size": 8.0}, n=1000, networks=nets)
    mesh = meshgen.liver(1.0, 8.0)
    f = build_forest(mesh, cfg["domain"], cfg["trees"])
    seg = f.segments()
    assert MeshLocator(mesh).segments_inside(f.position[f.parent[seg]], f.position[seg], 0.1).all()
    assert len(find_violations(f.position, f.parent, f.radius, f.tree, cfg["trees"]["clearance"])) == 0
    label = couinaud_segments(f.position[f.terminals()])
    for i in range(3):
        mine = f.tree[f.terminals()] == i
        assert np.all(np.bincount(label[mine], minlength=9)[2:] > 0)      # II..VIII (I, the caudate, is 1 %)


@pytest.mark.slow
def test_the_liver_study_s_own_forest_builds_intersection_free():
    """config/liver.yaml as shipped (three trees of 32,000 terminals, seed 1): the repair clears every
    intersection well within trees.repair_rounds, and a full check of all pairs finds none. A relocation
    reach that stayed fixed for vessels stuck long left this forest with 5 violations after 150 rounds."""
    from pathlib import Path
    from liverstudy.mesh.build import build_mesh

    cfg = lsconfig.load(Path(__file__).resolve().parents[1] / "config" / "liver.yaml")
    assert [net["terminals"] for net in cfg["trees"]["networks"].values()] == [32000] * 3
    mesh = build_mesh(cfg["domain"])
    f = build_forest(mesh, cfg["domain"], cfg["trees"], workers=2)
    assert f.attrs["violation_history"][-1] == 0
    assert f.attrs["repair_rounds"] <= cfg["trees"]["repair_rounds"] // 2
    assert len(find_violations(f.position, f.parent, f.radius, f.tree, cfg["trees"]["clearance"])) == 0
    assert f.attrs["intersections_repaired"] > 10_000


def test_the_initial_topology_halves_every_group_across_its_widest_direction():
    """Every branch node sits at the centroid of its terminals, and its two subtrees hold halves (sizes differing
    by at most one) that lie on either side of a plane normal to the group's first principal axis (by SVD)."""
    rng = np.random.default_rng(11)
    terms = rng.normal(size=(37, 3)) * np.array([4.0, 1.5, 0.7]) + np.array([1.0, -2.0, 0.5])
    x, parent, fixed = hierarchical_tree(np.array([0.0, 9.0, 0.0]), terms)
    n = len(terms)
    assert len(parent) == 2 * n and np.all(fixed[: n + 1]) and not fixed[n + 1:].any()
    kids = {int(b): np.flatnonzero(parent == b) for b in range(n + 1, 2 * n)}

    def leaves(v):
        return [v - 1] if 1 <= v <= n else [t for k in kids[v] for t in leaves(k)]
    assert np.array_equal(np.flatnonzero(parent == 0), [n + 1])
    assert sorted(leaves(n + 1)) == list(range(n))
    for b, (k1, k2) in kids.items():
        lo, hi = terms[leaves(k1)], terms[leaves(k2)]
        assert abs(len(lo) - len(hi)) <= 1
        group = np.vstack([lo, hi])
        assert np.allclose(x[b], group.mean(axis=0), atol=1e-12)
        if len(group) > 2:
            axis = np.linalg.svd(group - group.mean(axis=0))[2][0]
            a, c = (lo - group.mean(axis=0)) @ axis, (hi - group.mean(axis=0)) @ axis
            assert a.max() <= c.min() + 1e-12 or c.max() <= a.min() + 1e-12


@pytest.mark.parametrize("where", ["scattered", "clustered"])
def test_clearance_is_the_distance_to_the_nearest_vessel_wall_within_reach(where):
    """SegmentIndex.clearance against a dense sampling of every vessel axis: exact (to the sampling's resolution)
    wherever a wall is within reach, and above reach wherever none is; thick vessels sit in their own octaves.
    Points over the whole box, and points close together (as the spots of one relocation, queried at once)."""
    from liverstudy.trees.intersect import SegmentIndex

    rng = np.random.default_rng(21)
    x0 = rng.uniform(0, 8, (200, 3))
    x1 = x0 + rng.normal(size=(200, 3)) * 0.6
    radius = rng.uniform(0.01, 0.15, 200)
    radius[:3] = [1.4, 0.8, 0.45]
    reach = 0.35
    index = SegmentIndex(x0, x1, radius)
    if where == "scattered":
        pts = rng.uniform(0, 8, (200, 3))
    else:
        pts = rng.uniform(3.2, 4.8, (200, 3))
    got = index.clearance(pts, reach)
    u = np.linspace(0.0, 1.0, 2001)
    axis = (x0[:, None] + u[None, :, None] * (x1 - x0)[:, None]).reshape(-1, 3)
    wall_r = np.repeat(radius, len(u))
    want = np.array([np.min(np.sqrt(np.einsum("ij,ij->i", axis - p, axis - p)) - wall_r) for p in pts])
    tol = 1e-3
    near = want <= reach - tol
    assert 30 < near.sum() < len(pts) - 30
    assert np.allclose(got[near], want[near], atol=tol)
    assert np.all(got[want > reach + tol] > reach)
    assert np.all(got >= want - tol)


def _chains(rng, n_chains, length, spread, step):
    """Positions, parents and trees of n_chains chains of ``length`` short segments, a chain in one of 3 trees."""
    n = n_chains * length
    k = np.arange(n) % length
    parent = np.where(k == 0, -1, np.arange(n) - 1)
    steps = np.where(k[:, None] == 0, rng.uniform(0, spread, (n, 3)), rng.normal(scale=step, size=(n, 3)))
    x = np.cumsum(steps.reshape(n_chains, length, 3), axis=1).reshape(n, 3)
    return x, parent, np.repeat(rng.integers(0, 3, n_chains), length)


def _split(rng, x, parent, tree, radius, n_split):
    """Excursion nodes on n_split random segments (as the repair inserts them); returns the split segments."""
    split = rng.choice(np.flatnonzero(parent >= 0), n_split, replace=False)
    new = len(parent) + np.arange(n_split)
    x = np.vstack([x, 0.5 * (x[split] + x[parent[split]]) + rng.normal(scale=0.2, size=(n_split, 3))])
    parent = np.concatenate([parent, parent[split]])
    parent[split] = new
    return x, parent, np.concatenate([tree, tree[split]]), np.concatenate([radius, radius[split]]), split, new


def test_the_other_trees_index_kept_between_rounds_answers_as_one_built_afresh():
    """OtherTrees after nodes moved, radii grew past their padding, segments were split and a rebuild: the
    clearance of every query point equals that of a SegmentIndex over the current segments, bit for bit."""
    from liverstudy.trees.intersect import OtherTrees, SegmentIndex

    rng = np.random.default_rng(5)
    n = 900
    x, parent, tree = _chains(rng, 30, 30, 6.0, 0.15)
    radius = rng.uniform(0.02, 0.3, n)
    others = OtherTrees(slack=0.05, rebuild=0.2)
    pts = x[rng.choice(n, 400)] + rng.normal(scale=0.5, size=(400, 3))

    def check(i):
        segs = np.flatnonzero((parent >= 0) & (tree != i))
        index, view = SegmentIndex(x[parent[segs]], x[segs], radius[segs]), others.view(i, x, parent, radius, tree)
        fresh = index.clearance(pts, 0.6)
        assert np.isfinite(fresh).sum() > 100
        assert np.array_equal(view.clearance(pts, 0.6), fresh)
        # vessels from three ends to 40 spots: the least clearance of their sample points (at least 3 per vessel)
        radii = np.array([0.05, 0.1, 0.02])
        margins = np.array([view.margin(pts[:3], radii, spot, 3, 0.6, 0.01) for spot in pts[3:43]])
        want = []
        for spot in pts[3:43]:
            per_end = []
            for end, r in zip(pts[:3], radii):
                clear = index.clearance(end + _along(end, spot, r, 0.01, 3)[:, None] * (spot - end), 0.6)
                per_end.append(np.min(clear) - r - 0.01)
            want.append(min(per_end))
        assert np.isfinite(margins).sum() > 10
        assert np.array_equal(margins, np.array(want))

    for i in range(3):
        check(i)
    assert others.rebuilt == 3
    moved = rng.choice(n, 40, replace=False)
    x[moved] += rng.normal(scale=0.2, size=(40, 3))
    radius[rng.choice(n, 30, replace=False)] *= 2.5                 # beyond the 5 % padding
    radius[rng.choice(n, 30, replace=False)] *= 0.9
    x, parent, tree, radius, _, _ = _split(rng, x, parent, tree, radius, 20)
    for i in range(3):
        check(i)
    assert others.rebuilt == 3                                      # under 20 % changed: kept
    x[: n // 2] += 0.01
    check(0)
    assert others.rebuilt == 4                                      # half of them moved: built again


def test_position_of_earlier_nodes_among_the_current_ones():
    """Where the segments of a snapshot are now: new nodes appended after them (no search), or some gone."""
    from liverstudy.trees.intersect import _position

    then = np.array([2, 3, 7, 9, 12])
    where, there = _position(np.array([2, 3, 7, 9, 12, 20, 21]), then)
    assert where.tolist() == [0, 1, 2, 3, 4] and there.all()
    now = np.array([2, 7, 8, 9, 15])
    where, there = _position(now, then)
    assert there.tolist() == [True, False, True, True, False]
    assert np.array_equal(now[where[there]], then[there])


def test_changed_pairs_kept_between_rounds_find_the_violations_of_a_fresh_search():
    """find_violations of the changed segments with ChangedPairs (the others' pieces indexed once) against
    the search from scratch, over rounds of moves, radius changes and splits and one rebuild: the same pairs,
    distances and closest points."""
    from liverstudy.trees.intersect import ChangedPairs, find_violations

    rng = np.random.default_rng(8)
    n = 1200
    x, parent, tree = _chains(rng, 30, 40, 5.0, 0.2)
    radius = rng.uniform(0.02, 0.12, n)
    radius[::97] = 0.6                                                    # a few thick vessels
    cache = ChangedPairs(rebuild=0.15)
    found = []                                       # builds of the kept index after each round
    for rnd in range(5):
        changed = np.zeros(len(parent), bool)
        if rnd == 0:
            changed[:] = True
        else:
            moved = rng.choice(len(parent), 25 if rnd < 4 else 400, replace=False)
            x[moved] += rng.normal(scale=0.25, size=(len(moved), 3))
            grown = rng.choice(len(parent), 15, replace=False)
            radius[grown] *= rng.uniform(0.8, 1.6, 15)
            radius[rng.choice(len(parent), 15, replace=False)] *= 3.0     # not flagged: found all the same
            x, parent, tree, radius, split, new = _split(rng, x, parent, tree, radius, 10)
            changed = np.zeros(len(parent), bool)
            changed[moved], changed[grown], changed[split], changed[new] = True, True, True, True
            kids = np.isin(parent, moved)
            changed |= kids
        got = find_violations(x, parent, radius, tree, 0.05, changed=changed, cache=cache)
        want = find_violations(x, parent, radius, tree, 0.05, changed=changed)
        assert len(want) > 5
        for field in ("a", "b", "distance", "required", "s", "t"):
            assert np.array_equal(getattr(got, field), getattr(want, field)), (rnd, field)
        found.append(cache.rebuilt)
    # built at the start, again once the changes since add up to 15 % of the segments and after 400 moves
    assert found == [1, 1, 2, 2, 3]


def test_level_order_and_children_table_of_a_random_forest_follow_the_parent_array():
    """The numba level order is levels() flattened (roots first, then children level by level in increasing
    index order) and every row of the children table lists exactly the children of its node, ascending."""
    from liverstudy.trees.annealing import children_table
    from liverstudy.trees.forest import levels
    from liverstudy.trees.hydraulics import _level_order

    rng = np.random.default_rng(31)
    n = 3000
    perm = rng.permutation(n)                    # node ids shuffled, parents created before children
    parent = np.full(n, -1)
    for k in range(4, n):
        parent[perm[k]] = perm[rng.integers(0, k)]
    order, ptr = _level_order(parent)
    lv = levels(parent)
    assert len(lv) > 5 and np.array_equal(order, np.concatenate(lv))
    assert np.array_equal(ptr, np.cumsum([0] + [len(nodes) for nodes in lv]))
    table = children_table(parent)
    for v in rng.choice(n, 200, replace=False):
        kids = table[v][table[v] >= 0]
        assert np.array_equal(kids, np.flatnonzero(parent == v))
    parent[perm[10]], parent[perm[11]] = perm[11], perm[10]          # a cycle, cut off from the roots
    assert _level_order(parent)[1][-1] < n


def test_tree_steps_share_the_workers_in_turn_so_that_no_tree_runs_alone_at_the_end():
    """3 trees x 6 steps on 2 slots: never more than 2 at once, and while all trees have steps left, a tree
    that finishes a step waits behind the others (no tree gets two in a row). Each tree's accounted wait is its
    lifetime less the time it held a slot; while all three run one always waits (>= 7 rounds of 20 ms)."""
    import threading
    import time
    from concurrent.futures import ThreadPoolExecutor

    from liverstudy.trees.generate import Slots
    slots, lock = Slots(2), threading.Lock()
    grants, running, peak = [], [0], [0]
    accounts = [{} for _ in range(3)]

    lifetime, held = [0.0] * 3, [0.0] * 3

    def tree(i):
        t0 = time.perf_counter()
        for _ in range(6):
            with slots(accounts[i]):
                t_grant = time.perf_counter()
                with lock:
                    grants.append(i)
                    running[0] += 1
                    peak[0] = max(peak[0], running[0])
                time.sleep(0.02)
                with lock:
                    running[0] -= 1
                held[i] += time.perf_counter() - t_grant
        lifetime[i] = time.perf_counter() - t0

    with ThreadPoolExecutor(3) as pool:
        list(pool.map(tree, range(3)))
    assert peak[0] == 2 and sorted(grants) == [0] * 6 + [1] * 6 + [2] * 6
    started = max(grants.index(i) for i in range(3))
    first_done = min(len(grants) - 1 - grants[::-1].index(i) for i in range(3))
    while_all_run = grants[started:first_done + 1]
    assert len(while_all_run) >= 10 and all(a != b for a, b in zip(while_all_run, while_all_run[1:]))
    for i, a in enumerate(accounts):
        assert a["time_waiting_s"] == pytest.approx(lifetime[i] - held[i], abs=0.01)
    assert sum(a["time_waiting_s"] for a in accounts) > 0.1


def test_annealing_candidates_are_each_node_s_nearest_other_nodes_by_brute_force():
    """k nearest among the given nodes (a clustered set, queried in grid order), -1 for the nodes left out."""
    from liverstudy.trees.annealing import neighbour_candidates
    rng = np.random.default_rng(8)
    x = np.vstack([rng.normal(size=(300, 3)) * [4.0, 1.0, 0.3], rng.uniform(10, 12, (200, 3))])
    nodes = np.sort(rng.choice(len(x), 420, replace=False))
    cand = neighbour_candidates(x, nodes, 6)
    d = np.linalg.norm(x[nodes][:, None] - x[nodes][None], axis=2)
    np.fill_diagonal(d, np.inf)
    expect = nodes[np.argsort(d, axis=1, kind="stable")[:, :6]]
    assert np.array_equal(cand[nodes], expect)
    left_out = np.setdiff1d(np.arange(len(x)), nodes)
    assert (cand[left_out] == -1).all()


def test_swap_paths_end_below_the_lowest_common_ancestor_found_from_the_ancestor_lists():
    """The annealing's two walks up from the old parents stop just below their lowest common ancestor and
    refuse a swap where one segment lies above the other: checked against ancestor lists from the parent
    array, on a deep random tree and on one pair per kind."""
    from liverstudy.trees.annealing import _paths_to_lca

    rng = np.random.default_rng(8)
    n = 2000
    parent = np.full(n, -1)
    for k in range(1, n):
        parent[k] = rng.integers(max(0, k - 30), k)          # deep: ~150 levels
    parent = np.asarray(parent, np.int64)

    def up(w):
        out = []
        while w >= 0:
            out.append(w)
            w = parent[w]
        return out

    mark = np.zeros(n, np.int64)
    path1, path2 = np.empty(n, np.int64), np.empty(n, np.int64)
    pairs = [tuple(rng.integers(1, n, 2)) for _ in range(3000)] + [(up(500)[5], 500), (500, up(500)[5])]
    kinds = set()
    for stamp, (u, v) in enumerate(pairs, start=1):
        pu, pv = parent[u], parent[v]
        if u == v or pu == pv:
            continue
        n1, n2 = _paths_to_lca(parent, mark, stamp, pu, pv, u, v, path1, path2)
        a, b = up(pu), up(pv)
        if v in a or u in b:
            kinds.add("refused")
            assert (n1, n2) == (-1, -1)
            continue
        lca = next(w for w in a if w in set(b))
        kinds.add("lca is a parent" if lca in (pu, pv) else "lca above both")
        assert path1[:n1].tolist() == a[:a.index(lca)] and path2[:n2].tolist() == b[:b.index(lca)]
    assert kinds == {"refused", "lca is a parent", "lca above both"}


def test_grid_pairs_are_all_point_pairs_within_the_distance_by_brute_force():
    """The grid broad phase gives exactly the pairs a brute-force distance matrix gives: points over a box, a
    flat (planar) set whose grid is coarsened, one lone point, and queries outside the grid."""
    from liverstudy.trees.piece_grid import build_grid, pairs_within

    rng = np.random.default_rng(12)
    cases = {"box": rng.uniform(0, 10, (3000, 3)),
             "plane": np.pad(rng.uniform(0, 10, (3000, 2)), ((0, 0), (0, 1))),
             "one point": np.array([[4.0, 5.0, 6.0]])}
    for name, points in cases.items():
        grid = build_grid(points, 0.37)
        assert np.prod(grid.dims) <= 4 * len(points) + 64, name
        queries = np.vstack([rng.uniform(-1, 11, (700, 3)) * [1, 1, 0 if name == "plane" else 1], points[:1]])
        for r in (0.2, 0.83, 2.9):
            i, j = pairs_within(queries, grid, r)
            d = np.linalg.norm(queries[:, None] - points[None], axis=2)
            want = set(zip(*np.nonzero(d <= r)))
            assert len(want) > (0 if name == "one point" else 20), name
            assert len(set(zip(i.tolist(), j.tolist()))) == len(i) and set(zip(i.tolist(), j.tolist())) == want
            assert np.all(np.diff(i) >= 0)


def test_statistics_of_a_hand_built_tree_with_two_bifurcations():
    """Radius ratios, Murray exponents (2 and 2.5 by construction) and bifurcation angles (by hand) of a small
    tree; murray_exponent against scipy's brentq on random radii."""
    from scipy.optimize import brentq

    from liverstudy.trees.forest import Forest, TreeInfo
    from liverstudy.trees.stats import murray_exponent

    r5 = (0.8**2.5 - 0.6**2.5) ** 0.4
    pos = np.array([[0, 5, 0], [0, 0, 0], [3, 0, 0], [1, 2, 0], [5, 1, 0], [5, -1, 1]], float)
    parent = np.array([-1, 0, 1, 1, 2, 2])
    radius = np.array([np.nan, 1.0, 0.8, 0.6, 0.6, r5])
    info = TreeInfo("t", "supply", 1.0, 0.5, 10.0, 3)
    f = Forest(pos, parent, np.zeros(6, np.int64), radius, np.r_[np.nan, np.ones(5)], np.ones(6),
               np.ones(6, bool), (info,))
    s = tree_statistics(f, 0)
    assert (s["n_bifurcations"], s["n_terminals"], s["n_segments"]) == (2, 3, 5)
    assert s["murray_exponent_median"] == pytest.approx(2.25, abs=1e-9)
    assert s["radius_ratio_mean"] == pytest.approx((0.8 + 0.6 + 0.6 / 0.8 + r5 / 0.8) / 4, rel=1e-12)
    a1, a2 = math.degrees(math.acos(1 / math.sqrt(5))), math.degrees(math.acos(3 / math.sqrt(30)))
    assert s["bifurcation_angle_mean_deg"] == pytest.approx((a1 + a2) / 2, rel=1e-12)
    assert s["bifurcation_angle_std_deg"] == pytest.approx(abs(a1 - a2) / 2, rel=1e-9)
    rng = np.random.default_rng(5)
    rp = rng.uniform(0.5, 2.0, 50)
    r1, r2 = rp * rng.uniform(0.3, 0.95, 50), rp * rng.uniform(0.3, 0.95, 50)
    want = [brentq(lambda g: (a / p) ** g + (b / p) ** g - 1, 1.0, 20.0, xtol=1e-14)
            if ((a / p) + (b / p) - 1) * ((a / p) ** 20 + (b / p) ** 20 - 1) <= 0 else np.nan
            for p, a, b in zip(rp, r1, r2)]
    got = murray_exponent(rp, r1, r2)
    assert np.array_equal(np.isnan(got), np.isnan(want)) and np.isnan(want).sum() < 45
    assert np.allclose(got[~np.isnan(got)], np.array(want)[~np.isnan(want)], atol=1e-10)
