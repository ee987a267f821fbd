"""Trees stay inside non-convex organs: two shapes where straight chords leave the domain.

The oracle of containment is each shape's exact analytic form, sampled densely along every
segment (0.05 mm), not the mesh tests the tree code uses. The C-shape has planar faces, so its
mesh is the shape; the torus sector's mesh is inscribed in the curved surface, and the tolerance
is the mesh's own largest deviation from the analytic surface, measured on its boundary faces.
"""
from __future__ import annotations

import math

import gmsh
import numpy as np
import pytest
from scipy.spatial import cKDTree
from segment_oracles import closest_distance

from liverstudy import config as lsconfig
from liverstudy.mesh.cell_grid import CellGrid, boundary_faces
from liverstudy.mesh.generate import occ_solid
from liverstudy.mesh.locate import MeshLocator
from liverstudy.trees.forest import levels
from liverstudy.trees.generate import build_forest, optimise_tree
from liverstudy.trees.geodesic import hull_ratio, organ_coordinates

# C-shape: the square [-40, 40]^2 x [-10, 10] minus the slot x > -20, |y| < 20 (mm)
OUTER, SLOT, HALF_H = 40.0, 20.0, 10.0
# torus sector: centre-line radius 40, tube radius 12, 270 degrees from the +x axis
R_TORUS, R_TUBE, SECTOR = 40.0, 12.0, math.radians(270)
MESH_SIZE = 3.0


def c_shape():
    def build(occ):
        outer = occ.addBox(-OUTER, -OUTER, -HALF_H, 2 * OUTER, 2 * OUTER, 2 * HALF_H)
        slot = occ.addBox(-SLOT, -SLOT, -2 * HALF_H, 2 * OUTER, 2 * SLOT, 4 * HALF_H)
        out, _ = occ.cut([(3, outer)], [(3, slot)])
        return out[0][1]
    return occ_solid("c-shape", build, MESH_SIZE)


def torus_sector():
    def build(occ):
        gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 36)
        return occ.addTorus(0, 0, 0, R_TORUS, R_TUBE, angle=SECTOR)
    return occ_solid("torus-sector", build, MESH_SIZE)


def depth_c(p):
    """How far points lie outside the C-shape (0 inside) [mm]."""
    box = np.max(np.abs(p) - [OUTER, OUTER, HALF_H], axis=1)
    in_slot = np.minimum(p[:, 0] + SLOT, SLOT - np.abs(p[:, 1]))
    return np.maximum(box, in_slot).clip(0)


def depth_torus(p):
    """How far points lie outside the torus sector (0 inside; exact near the surface) [mm]."""
    rho = np.hypot(p[:, 0], p[:, 1])
    phi = np.arctan2(p[:, 1], p[:, 0])
    phi = np.where(phi < -0.5 * (2 * np.pi - SECTOR), phi + 2 * np.pi, phi)      # the gap is centred on -45 deg
    ang = np.maximum(-phi, phi - SECTOR) * rho
    return np.maximum(np.hypot(rho - R_TORUS, p[:, 2]) - R_TUBE, ang).clip(0)


SHAPES = {
    # mesh, depth, roots on the surface (two supply ends, drain in the middle), trees 3 and 4 reuse them
    "c-shape": (c_shape, depth_c, [[30.0, 40.0, 0.0], [30.0, -40.0, 0.0], [-40.0, 0.0, 0.0]]),
    "torus": (torus_sector, depth_torus, [[0.0, 40.0, R_TUBE], [-36.77, 36.77, 0.0], [-40.0, 0.0, R_TUBE]]),
}
KINDS = ["supply", "drain", "supply"]


@pytest.fixture(scope="module")
def meshes():
    return {name: make() for name, (make, _, _) in SHAPES.items()}


def _trees_cfg(shape, n_trees, n):
    roots = SHAPES[shape][2]
    nets = {f"tree{i}": {"kind": KINDS[i], "terminals": n, "flow": 300.0 + 100 * i, "root": roots[i],
                         "root_pressure": 1.3 if KINDS[i] == "supply" else 0.1, "pressure_drop": 0.4 + 0.1 * i}
            for i in range(n_trees)}
    return lsconfig.resolve({"domain": {"kind": "ellipsoid"}, "trees": {"networks": nets}})["trees"]


def _dense_samples(x, parent, step=0.05):
    seg = np.flatnonzero(parent >= 0)
    a, b = x[parent[seg]], x[seg]
    n = np.maximum(2, np.ceil(np.linalg.norm(b - a, axis=1) / step).astype(int) + 1)
    owner = np.repeat(np.arange(len(seg)), n)
    t = (np.arange(len(owner)) - np.repeat(np.cumsum(n) - n, n)) / (n[owner] - 1)
    return a[owner] + t[:, None] * (b - a)[owner], seg[owner]


def _mesh_deviation(mesh, depth):
    """Largest distance of the mesh's boundary faces outside the analytic shape (12 x 12 samples per face)."""
    tri = mesh.points[boundary_faces(mesh.cells)]
    u, v = np.meshgrid(np.linspace(0, 1, 12), np.linspace(0, 1, 12))
    keep = u + v <= 1
    lam = np.stack([1 - u[keep] - v[keep], u[keep], v[keep]], axis=1)
    return float(depth(np.einsum("sk,fkd->fsd", lam, tri).reshape(-1, 3)).max())


def _inter_tree_violations(f, eps, piece=2.0):
    """Pairs of segments of different trees closer than r_a + r_b + eps.

    Broad phase: a KD-tree of the midpoints of pieces at most ``piece`` long; then the exact distance.
    """
    seg = f.segments()
    a, b = f.position[f.parent[seg]], f.position[seg]
    n = np.ceil(np.linalg.norm(b - a, axis=1) / piece).astype(int).clip(1)
    owner = np.repeat(np.arange(len(seg)), n)
    t = (np.arange(len(owner)) - np.repeat(np.cumsum(n) - n, n) + 0.5) / n[owner]
    mid = a[owner] + t[:, None] * (b - a)[owner]
    reach = piece + 2 * np.nanmax(f.radius[seg]) + eps
    pi, pj = cKDTree(mid).query_pairs(reach, output_type="ndarray").T
    pairs = np.unique(np.sort(np.stack([owner[pi], owner[pj]], axis=1), axis=1), axis=0)
    i, j = pairs[f.tree[seg[pairs[:, 0]]] != f.tree[seg[pairs[:, 1]]]].T
    d = closest_distance(a[i], b[i], a[j], b[j])
    return int(np.sum(d <= f.radius[seg[i]] + f.radius[seg[j]] + eps))


CASES = [("c-shape", 2, 1000), ("c-shape", 3, 1000), ("torus", 2, 1000), ("torus", 3, 1000),
         pytest.param("c-shape", 2, 16000, marks=pytest.mark.slow),
         pytest.param("torus", 3, 16000, marks=pytest.mark.slow)]


@pytest.mark.parametrize("shape, n_trees, n", CASES)
def test_forests_in_non_convex_shapes_stay_inside_and_keep_their_invariants(meshes, shape, n_trees, n):
    mesh, depth = meshes[shape], SHAPES[shape][1]
    assert hull_ratio(mesh) > 1.15                   # straight chords between the arms leave the shape
    cfg = _trees_cfg(shape, n_trees, n)
    f = build_forest(mesh, {"kind": "surface", "mesh_size": MESH_SIZE}, cfg)
    x, parent = f.position, f.parent
    # containment against the analytic shape, within the mesh's own deviation from it
    tol = _mesh_deviation(mesh, depth)
    assert tol < (1e-9 if shape == "c-shape" else 0.08)
    samples, owner = _dense_samples(x, parent)
    outside = depth(samples) > tol + 1e-9
    assert np.unique(owner[outside]).size == 0
    # some segments had to bend: the chord from a root to its subtree leaves the shape
    assert sum(t.attrs["segments_routed"] for t in f.trees) + sum(
        sum(t.attrs["geometry_nodes_held"]) for t in f.trees) > 0
    # Kirchhoff, equal terminal flow and pressure, Murray at bifurcations, to round-off
    seg = f.segments()
    nchild = np.bincount(parent[seg], minlength=f.n_nodes)
    assert sum(len(v) for v in levels(parent)) == f.n_nodes
    inflow = np.zeros(f.n_nodes)
    np.add.at(inflow, parent[seg], f.flow[seg])
    inner = seg[nchild[seg] > 0]
    assert np.allclose(inflow[inner], f.flow[inner], rtol=1e-12)
    for i, info in enumerate(f.trees):
        term = np.flatnonzero((f.tree == i) & (nchild == 0) & (parent >= 0))
        assert len(term) == n
        assert np.allclose(f.flow[term], info.flow / n, rtol=1e-13)
        assert np.allclose(f.pressure[term], info.terminal_pressure, rtol=0, atol=1e-12 * info.pressure_drop)
    r3 = np.zeros(f.n_nodes)
    np.add.at(r3, parent[seg], f.radius[seg] ** 3)
    bif = seg[nchild[seg] >= 2]
    assert np.allclose(r3[bif], f.radius[bif] ** 3, rtol=1e-12)
    assert _inter_tree_violations(f, cfg["clearance"]) == 0


def test_staying_inside_costs_less_than_ten_percent_power_over_the_convex_hull(meshes):
    """The same terminals and root, optimised once without the organ (in its convex hull) and once inside."""
    mesh = meshes["c-shape"]
    cfg = _trees_cfg("c-shape", 1, 1000)
    net = cfg["networks"]["tree0"]
    locator = MeshLocator(mesh)
    terminals = locator.sample(1000, np.random.default_rng(7))
    grid = CellGrid.from_mesh(mesh)
    args = (np.array(net["root"]), terminals, net["flow"], cfg["eta"], cfg["m_b"], cfg)
    hull = optimise_tree(*args, seed=1, name="hull")
    inside = optimise_tree(*args, seed=1, name="inside", grid=grid,
                           split_coords=organ_coordinates(mesh, grid, terminals))
    seg = np.flatnonzero(hull.parent >= 0)
    assert not grid.segments_inside(hull.x[hull.parent[seg]], hull.x[seg]).all()    # the hull tree crosses
    cost = inside.report["f_annealed"] / hull.report["f_annealed"] - 1
    assert 0 < cost < 0.10


def test_exact_segment_test_agrees_with_dense_sampling_of_the_analytic_shape(meshes):
    mesh = meshes["c-shape"]
    grid = CellGrid.from_mesh(mesh)
    rng = np.random.default_rng(11)
    a = MeshLocator(mesh).sample(4000, rng)
    b = a + rng.normal(scale=15.0, size=a.shape)
    samples, owner = _dense_samples(np.vstack([a, b]), np.concatenate([np.full(len(a), -1), np.arange(len(a))]),
                                    step=0.01)
    dense = np.bincount(owner - len(a), weights=depth_c(samples) > 0, minlength=len(a)) == 0
    exact = grid.segments_inside(a, b)
    assert 0.15 < exact.mean() < 0.9
    assert np.array_equal(exact, dense)


@pytest.mark.parametrize("shape", ["c-shape", "torus"])
def test_points_decided_by_their_voxel_agree_with_the_cells_and_the_analytic_shape(meshes, shape):
    """Voxels no boundary triangle meets answer "inside?" from their centre: the same answers as the cell
    search, the locator and (C-shape: the mesh is the shape) the analytic shape, for points in every state."""
    from liverstudy.mesh.cell_grid import INSIDE, MIXED, OUTSIDE
    mesh = meshes[shape]
    grid = CellGrid.from_mesh(mesh)
    lo, hi = mesh.points.min(axis=0), mesh.points.max(axis=0)
    p = np.random.default_rng(3).uniform(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo), (40000, 3))
    inside = grid.contains(p)
    assert 0.1 < inside.mean() < 0.8
    assert np.array_equal(inside, grid.locate(p) >= 0)
    assert np.array_equal(inside, MeshLocator(mesh).contains(p))
    if shape == "c-shape":
        assert np.array_equal(inside, depth_c(p) == 0)
    g = grid.arrays
    ijk = np.floor((p - g[0]) / g[1]).astype(int)
    in_grid = np.all((ijk >= 0) & (ijk < g[2]), axis=1)
    state = g[10][(ijk[in_grid, 0] * g[2][1] + ijk[in_grid, 1]) * g[2][2] + ijk[in_grid, 2]]
    assert np.all(inside[in_grid][state == INSIDE]) and not np.any(inside[in_grid][state == OUTSIDE])
    assert min(np.sum(state == s) for s in (INSIDE, OUTSIDE, MIXED)) > 1000


def test_segments_found_inside_from_the_roots_down_match_the_exact_test_where_paths_leave_and_come_back(meshes):
    """A random tree over the C-shape's bounding box (root inside): its paths leave through the slot and
    come back; from-the-roots-down inside flags equal the exact per-segment test and the analytic shape."""
    from liverstudy.trees.containment import tree_segments_inside
    mesh = meshes["c-shape"]
    grid = CellGrid.from_mesh(mesh)
    rng = np.random.default_rng(5)
    n = 1500
    x = rng.uniform([-OUTER, -OUTER, -HALF_H], [OUTER, OUTER, HALF_H], (n, 3)) * 1.05
    x[0] = [-30.0, 3.0, 1.0]
    parent = np.concatenate([[-1], rng.integers(0, np.arange(1, n))])      # each node hangs off an earlier one
    seg = np.flatnonzero(parent >= 0)
    exact = grid.segments_inside(x[parent[seg]], x[seg])
    node_out = depth_c(x) > 0
    assert 0.1 < exact.mean() < 0.9 and node_out[parent[seg][~exact]].mean() > 0.2
    assert np.array_equal(tree_segments_inside(x, parent, grid), exact)
    samples, owner = _dense_samples(x, parent, step=0.01)
    dense = (np.bincount(owner, weights=depth_c(samples) > 0, minlength=n) == 0)[seg]
    assert np.array_equal(tree_segments_inside(x, parent, grid, levels(parent)), dense)


def test_trees_optimised_on_several_threads_give_the_same_forest(meshes):
    """Three trees in the C-shape optimised one after the other and on three threads at once: the same
    positions, topology, radii, flows and pressures bit for bit (the kernels share the mesh, not state)."""
    mesh = meshes["c-shape"]
    cfg = _trees_cfg("c-shape", 3, 400)
    domain = {"kind": "surface", "mesh_size": MESH_SIZE}
    serial, threaded = (build_forest(mesh, domain, cfg, workers=w) for w in (1, 3))
    assert threaded.attrs["optimise_workers"] == 3 and serial.attrs["optimise_workers"] == 1
    assert serial.n_nodes > 3 * 2 * 400 - 3
    for k in ("position", "parent", "tree", "radius", "flow", "pressure"):
        assert np.array_equal(getattr(serial, k), getattr(threaded, k), equal_nan=k in ("radius", "flow")), k
