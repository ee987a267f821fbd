"""Resection and remodelling primitives on hand-built and generated forests."""
import functools
import math

import numpy as np
import pytest

from liverstudy.mesh import generate as meshgen
from liverstudy.resect.cut import (ResectionError, anatomical_cut, cut_mesh, nothing_removed, plane_indicator,
                                   resect_forest)
from liverstudy.trees.forest import Forest, TreeInfo
from liverstudy.trees.hydraulics import forest_hydraulics
from liverstudy.trees.remodel import remodel_forest

ETA = 3.6e-6


def _hand_forest():
    """root 0 -> 1 -> {2 (terminal), 3}; 3 -> {4, 5} (terminals)."""
    x = np.array([[0, 0, 0], [1, 0, 0], [2, 1, 0], [3, -1, 0], [2, -2, 0], [4, -1, 0]], float)
    parent = np.array([-1, 0, 1, 1, 3, 3])
    tree = np.zeros(6, dtype=np.int64)
    info = TreeInfo("supply", "supply", root_pressure=0.4, pressure_drop=0.2, flow=3.0, n_terminals=3,
                    attrs={"eta": ETA, "m_b": 0.6})
    flow, radius, pressure = forest_hydraulics(x, parent, tree, [info], ETA)
    return Forest(position=x, parent=parent, tree=tree, radius=radius, flow=flow, pressure=pressure,
                  active=np.ones(6, bool), trees=(info,))


def test_known_cut_gives_known_counts_and_flows():
    """x > 2.5 removes 3 and 5: vessel 1 -> 3 ends at (2.5, -0.75) (sealed), 3 -> 4 restarts at (2.5, -1.5)."""
    f = _hand_forest()
    out, rows = resect_forest(f, plane_indicator([2.5, 0, 0], [1, 0, 0]), inflow_factor=2.0, eta=ETA,
                              vessel_response="fixed_radius")
    (row,) = rows
    assert row == {"tree": "supply", "kind": "supply", "N_vessel_before": 5, "N_vessel": 3,
                   "N_term_before": 3, "N_term": 1, "N_orphan": 1, "N_removed": 2, "N_sealed": 1,
                   "Q_perf": 6.0}
    # kept nodes 0, 1, 2, 4 in order, then the sealed end 4 and the orphan top 5 on the plane
    assert out.parent.tolist() == [-1, 0, 1, 5, 1, -1]
    assert out.active.tolist() == [True, True, True, False, True, False]
    assert np.allclose(out.position[4:], [[2.5, -0.75, 0], [2.5, -1.5, 0]], rtol=0, atol=1e-14)
    assert np.allclose(out.flow, [np.nan, 6.0, 6.0, 0.0, 0.0, np.nan], rtol=1e-14, equal_nan=True)
    # fixed radii (the stump keeps the radius of the vessel it ends), Poiseuille with the new flow
    assert np.array_equal(out.radius, f.radius[[0, 1, 2, 4, 3, 0]], equal_nan=True)
    dp = 8 * ETA * 1.0 * 6.0 / (math.pi * f.radius[1] ** 4)
    assert out.pressure[1] == pytest.approx(0.4 - dp, rel=1e-12) and out.pressure[4] == out.pressure[1]
    assert np.isnan(out.pressure[[3, 5]]).all()


def test_vasodilation_brings_the_remaining_terminal_back_to_the_tree_pressure_drop():
    """The flowing path 0 -> 1 -> 2 takes Q = 6 with Delta p = 0.2: Poiseuille along it with one radius
    (Murray at node 1, whose other child is a flowless stump) gives r^4 = 6 (8 eta / pi) (1 + sqrt 2) / 0.2."""
    f = _hand_forest()
    out, _ = resect_forest(f, plane_indicator([2.5, 0, 0], [1, 0, 0]), inflow_factor=2.0, eta=ETA)
    r = (6.0 * 8 * ETA / math.pi * (1 + math.sqrt(2)) / 0.2) ** 0.25
    assert out.radius[1] == pytest.approx(r, rel=1e-12) and out.radius[2] == pytest.approx(r, rel=1e-12)
    assert out.radius[4] == f.radius[3]                          # the sealed stump keeps its radius
    assert out.pressure[2] == pytest.approx(0.4 - 0.2, rel=1e-12)
    assert out.pressure[1] == pytest.approx(0.4 - 0.2 / (1 + math.sqrt(2)), rel=1e-12)
    assert out.pressure[4] == out.pressure[1] and out.attrs["vessel_response"] == "vasodilation"
    with pytest.raises(ValueError, match="resection.vessel_response = 'dilate'"):
        resect_forest(f, plane_indicator([2.5, 0, 0], [1, 0, 0]), 2.0, ETA, vessel_response="dilate")


def test_sealed_end():
    f = _hand_forest()
    # removes 2 and 3 (and 5): node 1 keeps no child -> sealed; 4 orphan
    removed = lambda p: (np.asarray(p)[..., 0] > 1.5) & (np.asarray(p)[..., 1] > -1.5)
    with pytest.raises(ResectionError, match="without an active terminal"):
        resect_forest(f, removed, 1.0, ETA)
    with pytest.raises(ResectionError, match="removes the root of tree supply and everything it supplies"):
        resect_forest(f, plane_indicator([-1.0, 0, 0], [1, 0, 0]), 1.0, ETA)


def test_the_hilar_trunk_feeding_the_remnant_is_kept():
    """x < 2.5 and y > -0.5 removes the root 0, node 1 and terminal 2: 0 -> 1 lead to the kept subtree of 3
    (terminals 4, 5), so they stay, as a surgeon keeps the hilar vessels of the remnant; vessel 1 -> 2 is
    ligated at node 1 (no stump: node 1 lies in the removed region itself)."""
    f = _hand_forest()
    removed = lambda p: (np.asarray(p)[..., 0] < 2.5) & (np.asarray(p)[..., 1] > -0.5)       # noqa: E731
    out, (row,) = resect_forest(f, removed, 1.0, ETA, vessel_response="fixed_radius")
    assert row["N_removed"] == 1 and row["N_term"] == 2 and row["N_orphan"] == 0 and row["N_sealed"] == 0
    assert out.n_nodes == 5
    assert np.array_equal(out.position[:5], f.position[[0, 1, 3, 4, 5]])     # root and trunk in place
    assert out.parent[:5].tolist() == [-1, 0, 1, 2, 2] and out.active.all()
    assert np.allclose(out.flow[[2, 3, 4]], [3.0, 1.5, 1.5], rtol=1e-14)    # the tree's flow, two terminals
    # removing only the root's surroundings keeps the whole tree
    same, (row,) = resect_forest(f, plane_indicator([0.5, 0, 0], [-1, 0, 0]), 1.0, ETA)
    assert row["N_removed"] == 0 and row["N_term"] == 3 and same.n_nodes == f.n_nodes


def _through_the_cut_forest():
    """root 0 -> 1 -> {2 -> {3, 4}, 5}, 0 -> 6; terminals 3, 4, 5, 6. A slab 0.5 < x < 1.5 holds 1 and 5: the
    trunk to 3 and 4 runs through it, as a vein tree drains the kept lobe through the removed one."""
    x = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 1, 0], [3, -1, 0], [1, 2, 0], [0, -1, 0]], float)
    parent = np.array([-1, 0, 1, 2, 2, 1, 0])
    info = TreeInfo("vein", "drain", root_pressure=0.0, pressure_drop=0.05, flow=6.0, n_terminals=4,
                    attrs={"eta": ETA, "m_b": 0.6})
    tree = np.zeros(7, dtype=np.int64)
    flow, radius, pressure = forest_hydraulics(x, parent, tree, [info], ETA)
    f = Forest(position=x, parent=parent, tree=tree, radius=radius, flow=flow, pressure=pressure,
               active=np.ones(7, bool), trees=(info,))
    return f, lambda p: (np.asarray(p)[..., 0] > 0.5) & (np.asarray(p)[..., 0] < 1.5)       # noqa: E731


def test_a_transection_orphans_what_lies_beyond_but_an_anatomical_cut_keeps_the_trunk_through_it():
    """The slab as a plane-like transection: 0 -> 1 ends sealed at x = 0.5, 2 restarts an orphan at x = 1.5, so
    only terminal 6 drains. As an anatomical cut: node 1 stays (it leads to the kept 3 and 4) and 1 -> 5 is
    ligated at node 1; nothing is orphaned or sealed, and the three kept terminals share the flow."""
    f, slab = _through_the_cut_forest()
    _, (row,) = resect_forest(f, slab, 1.0, ETA, vessel_response="fixed_radius")
    assert (row["N_term"], row["N_orphan"], row["N_sealed"], row["N_removed"]) == (1, 3, 1, 2)
    gone, ligated = anatomical_cut(f, slab)
    assert np.flatnonzero(gone).tolist() == [5] and np.flatnonzero(ligated).tolist() == [1]
    out, (row,) = resect_forest(f, slab, 1.0, ETA, "fixed_radius", gone, ligated)
    assert (row["N_term"], row["N_orphan"], row["N_sealed"], row["N_removed"]) == (3, 0, 0, 1)
    assert out.n_nodes == 6 and out.active.all()
    assert np.array_equal(out.position, f.position[[0, 1, 2, 3, 4, 6]])
    assert out.parent.tolist() == [-1, 0, 1, 2, 2, 0]
    assert np.allclose(out.flow[1:], [4.0, 4.0, 2.0, 2.0, 2.0], rtol=1e-14)


def test_cut_mesh_keeps_cells_on_one_side():
    mesh = meshgen.disk(10.0, 0.5)
    half, kept = cut_mesh(mesh, plane_indicator([0, 0, 0], [1, 0, 0]))
    assert half.volume() == pytest.approx(mesh.cell_volumes()[kept].sum(), rel=1e-12)
    assert abs(half.volume() - mesh.volume() / 2) < 2 * 0.5 * 10.0       # one cell layer at the cut
    assert np.all(mesh.centroids()[kept, 0] <= 0)
    # the boundary of the half disk: arc + cut line, each facet in exactly one cell
    assert len(half.facets) > 0 and np.all(half.cell_volumes() > 0)


def test_uniform_stretch_scales_radii_by_the_fourth_root():
    f = _hand_forest()
    s = 1.5
    g = remodel_forest(f, lambda x: (s - 1) * x, ETA)
    seg = f.parent >= 0
    assert np.allclose(g.position, s * f.position)
    assert np.allclose(g.radius[seg], f.radius[seg] * s ** 0.25, rtol=1e-12)
    assert np.allclose(g.flow[seg], f.flow[seg])
    term = [2, 4, 5]
    assert np.allclose(g.pressure[term], 0.2, atol=1e-14)


def test_remodelling_a_resected_forest_keeps_sealed_ends_dry_and_orphans_inactive():
    """Resected hand forest stretched by 1.3: the one flowing path scales its radii by 1.3^(1/4) and stays at
    Delta p; the sealed stump (a leaf) draws no flow and keeps its radius; the orphan stays inactive."""
    cut, _ = resect_forest(_hand_forest(), plane_indicator([2.5, 0, 0], [1, 0, 0]), 2.0, ETA)
    g = remodel_forest(cut, lambda x: 0.3 * x, ETA)
    assert np.allclose(g.radius[[1, 2]], cut.radius[[1, 2]] * 1.3 ** 0.25, rtol=1e-12)
    assert g.flow[4] == 0.0 and g.radius[4] == cut.radius[4] and g.pressure[4] == g.pressure[1]
    assert g.flow[2] == pytest.approx(6.0, rel=1e-14) and g.pressure[2] == pytest.approx(0.2, rel=1e-12)
    assert g.active.tolist() == cut.active.tolist() and g.flow[3] == 0.0 and g.radius[3] == cut.radius[3]


def test_two_orphans_below_one_removed_branch_restart_on_the_cut():
    """0 -> 1 -> {2 (kept terminal), 3 (removed at x > 2) -> {4, 5} (kept terminals)}: one stump at (2, 0) and one
    orphan top per kept child, at (2, -2/3) and (2, 1), each the parent of its orphan."""
    x = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [3, 0, 0], [1.5, -1, 0], [1.5, 1.5, 0]], float)
    parent = np.array([-1, 0, 1, 1, 3, 3])
    info = TreeInfo("pv", "supply", root_pressure=0.4, pressure_drop=0.2, flow=3.0, n_terminals=3)
    flow, radius, pressure = forest_hydraulics(x, parent, np.zeros(6, np.int64), [info], ETA)
    f = Forest(position=x, parent=parent, tree=np.zeros(6, np.int64), radius=radius, flow=flow, pressure=pressure,
               active=np.ones(6, bool), trees=(info,))
    out, (row,) = resect_forest(f, plane_indicator([2.0, 0, 0], [1.0, 0, 0]), inflow_factor=1.0, eta=ETA)
    assert out.parent.tolist() == [-1, 0, 1, 6, 7, 1, -1, -1]
    assert np.allclose(out.position[5:], [[2, 0, 0], [2, -2 / 3, 0], [2, 1, 0]], rtol=0, atol=1e-14)
    assert out.active.tolist() == [True, True, True, False, False, True, False, False]
    assert np.array_equal(out.radius[[3, 4, 5]], f.radius[[4, 5, 3]]) and np.isnan(out.radius[6:]).all()
    assert (row["N_term"], row["N_sealed"], row["N_orphan"], row["N_removed"]) == (1, 1, 2, 1)


def _two_tree_forest():
    """Supply 0 -> 1 -> {2 -> 7, 3 -> {6, 4 -> 5}, 8}, a piece 9 -> 10 orphaned by an earlier cut, and a
    drain 11 -> {12, 13}; radii by hand (not Murray), attrs of a generated forest."""
    x = np.array([[0, 0, 0], [1, 0, 0], [2, 0.5, 0], [2, -0.5, 0], [3.5, -0.5, 0], [2.8, -1.2, 0],
                  [2.9, -0.2, 0], [3.2, 0.8, 0], [1.5, 1.5, 0], [0.5, 2.5, 0], [0.9, 2.9, 0],
                  [0, -2, 0], [1, -2.5, 0], [1.5, -1.5, 0]], float)
    parent = np.array([-1, 0, 1, 1, 3, 4, 3, 2, 1, -1, 9, -1, 11, 11])
    tree = np.array([0] * 11 + [1] * 3)
    radius = np.array([np.nan, 0.2, 0.12, 0.15, 0.1, 0.08, 0.11, 0.09, 0.13, np.nan, 0.1, np.nan, 0.14, 0.12])
    active = np.ones(14, bool)
    active[[9, 10]] = False
    infos = (TreeInfo("pv", "supply", 1.1, 0.3, 0.9, 4, attrs={"seed": 3}),
             TreeInfo("hv", "drain", 0.05, 0.02, 0.5, 2))
    flow = np.full(14, np.nan)
    return Forest(position=x, parent=parent, tree=tree, radius=radius, flow=flow, pressure=np.zeros(14),
                  active=active, trees=infos, attrs={"seed": 3})


def test_two_trees_cut_by_hand():
    """x > 3 removes 4 and 7. Vessels 3 -> 4 and 2 -> 7 end on the plane at (3, -0.5) and (3, 0.75) (sealed);
    4 -> 5 restarts at (3, -1) on top of the orphan 5."""
    f = _two_tree_forest()
    out, rows = resect_forest(f, plane_indicator([3.0, 0, 0], [2.0, 0, 0]), inflow_factor=1.6, eta=ETA,
                              vessel_response="fixed_radius")
    keep = [0, 1, 2, 3, 5, 6, 8, 9, 10, 11, 12, 13]
    on_cut = [[3.0, -0.5, 0.0], [3.0, 0.75, 0.0], [3.0, -1.0, 0.0]]
    assert np.array_equal(out.position[:12], f.position[keep])
    assert np.allclose(out.position[12:], on_cut, rtol=0, atol=1e-14)
    assert out.tree.tolist() == f.tree[keep].tolist() + [0, 0, 0]
    assert out.parent.tolist() == [-1, 0, 1, 1, 14, 3, 1, -1, 7, -1, 9, 9, 3, 2, -1]
    assert out.active.tolist() == [True] * 4 + [False, True, True, False, False] + [True] * 5 + [False]
    q = 1.6 * 0.9 / 2                                               # over the active terminals 6 and 8
    want_flow = [np.nan, 2 * q, 0.0, q, 0.0, q, q, np.nan, 0.0, np.nan, 0.25, 0.25, 0.0, 0.0, np.nan]
    assert np.allclose(out.flow, want_flow, rtol=1e-14, equal_nan=True)
    assert np.array_equal(out.radius, np.r_[f.radius[keep], 0.1, 0.09, np.nan], equal_nan=True)
    seg = lambda a, b, flow, r: 8 * ETA * np.linalg.norm(f.position[b] - f.position[a]) * flow / (math.pi * r**4)
    p1 = 1.1 - seg(0, 1, 2 * q, 0.2)
    p3 = p1 - seg(1, 3, q, 0.15)
    want_p = [1.1, p1, p1, p3, np.nan, p3 - seg(3, 6, q, 0.11), p1 - seg(1, 8, q, 0.13), np.nan, np.nan,
              0.05, 0.05 + seg(11, 12, 0.25, 0.14), 0.05 + seg(11, 13, 0.25, 0.12), p3, p1, np.nan]
    assert np.allclose(out.pressure, want_p, rtol=1e-13, equal_nan=True)
    pv, hv = out.trees
    assert (pv.flow, pv.n_terminals, pv.attrs) == (pytest.approx(1.44), 2,
                                                   {"seed": 3, "flow_healthy": 0.9, "inflow_factor": 1.6})
    assert (hv.flow, hv.n_terminals, hv.attrs) == (0.5, 2, {"flow_healthy": 0.5, "inflow_factor": 1.0})
    assert out.attrs == {"seed": 3, "resected": 1, "inflow_factor": 1.6, "vessel_response": "fixed_radius"}
    assert rows[0] == {"tree": "pv", "kind": "supply", "N_vessel_before": 9, "N_vessel": 7, "N_term_before": 5,
                       "N_term": 2, "N_orphan": 3, "N_removed": 2, "N_sealed": 2, "Q_perf": pytest.approx(1.44)}
    assert rows[1] == {"tree": "hv", "kind": "drain", "N_vessel_before": 2, "N_vessel": 2, "N_term_before": 2,
                       "N_term": 2, "N_orphan": 0, "N_removed": 0, "N_sealed": 0, "Q_perf": 0.5}


def _path_pressure(f: Forest, node: int, eta: float) -> float:
    """Root pressure -+ the Poiseuille drops 8 eta l Q / (pi r^4) down the path to ``node`` (by hand)."""
    info = f.trees[f.tree[node]]
    sign = -1.0 if info.kind == "supply" else 1.0
    p = 0.0
    while f.parent[node] >= 0:
        up = f.parent[node]
        ell = np.linalg.norm(f.position[node] - f.position[up])
        p += sign * 8 * eta * ell * f.flow[node] / (math.pi * f.radius[node] ** 4)
        node = up
    return info.root_pressure + p


def test_with_vasodilation_every_active_terminal_is_at_the_tree_pressure_drop():
    """Oblique cut through both trees: Poiseuille by hand along every path ends at p_root -+ Delta p; flowing
    branchings obey Murray among their flowing children; the cut vessels end on the plane, on their segment."""
    f = _two_tree_forest()
    point, normal = np.array([3.0, -0.1, 0.0]), np.array([1.0, 0.45, 0.2])
    out, rows = resect_forest(f, plane_indicator(point, normal), inflow_factor=1.3, eta=ETA)
    n_hat = normal / np.linalg.norm(normal)
    new = np.arange(len(keep := np.flatnonzero(~plane_indicator(point, normal)(f.position))), out.n_nodes)
    assert len(new) >= 2
    assert np.abs((out.position[new] - point) @ n_hat).max() < 1e-13
    for k in new:                                # on the old vessel: the stump's parent or the top's child
        a = out.position[out.parent[k]] if out.parent[k] >= 0 else out.position[np.flatnonzero(out.parent == k)[0]]
        old = [f.position[i] for i in range(f.n_nodes) if f.parent[i] >= 0 and
               np.linalg.norm(np.cross(f.position[i] - f.position[f.parent[i]], out.position[k] - a)) < 1e-12
               and (np.allclose(f.position[i], a) or np.allclose(f.position[f.parent[i]], a))]
        assert old, k
    leaves = (out.n_children() == 0) & (out.parent >= 0) & out.active & (np.nan_to_num(out.flow) > 0)
    for t, info in enumerate(out.trees):
        for node in np.flatnonzero(leaves & (out.tree == t)):
            want = info.root_pressure + (-info.pressure_drop if info.kind == "supply" else info.pressure_drop)
            assert _path_pressure(out, node, ETA) == pytest.approx(want, rel=1e-12)
    flowing = (out.parent >= 0) & (np.nan_to_num(out.flow) > 0)
    for node in np.flatnonzero(flowing):
        kids = np.flatnonzero((out.parent == node) & flowing)
        if len(kids) > 1:
            assert out.radius[node] ** 3 == pytest.approx(np.sum(out.radius[kids] ** 3), rel=1e-12)
    assert sum(out.flow[(out.parent >= 0) & (out.tree == 0) & (out.parent == 0)]) == pytest.approx(1.3 * 0.9)
    assert rows[0]["N_term"] >= 1 and len(keep) < f.n_nodes


def test_source_only_counts_every_tree_by_itself():
    f = _two_tree_forest()
    out, rows = resect_forest(f, nothing_removed, 1.3, ETA, vessel_response="source_only")
    assert [(r["N_vessel"], r["N_term"], r["Q_perf"]) for r in rows] == [(9, 5, pytest.approx(1.17)), (2, 2, 0.5)]
    assert out.attrs["source_factor"] == 1.3 and out.parent is f.parent


def test_plane_indicator_normalises_the_normal_and_keeps_the_plane():
    on_plane = plane_indicator([1.0, 2.0, 0.0], [0.0, 2.0, 0.0], offset=0.5)
    assert on_plane(np.array([[3.0, 2.5, 1.0], [3.0, 2.5000001, 1.0]])).tolist() == [False, True]
    removed = plane_indicator([1.0, 2.0, 0.0], [0.0, 4.0, 3.0], offset=0.5)      # unit normal (0, 0.8, 0.6)
    x = np.array([[7.0, 2.0 + 0.8 * 0.5, 0.6 * 0.5], [0.0, 2.7, 0.0], [0.0, 2.6, 0.0], [-3.0, 2.0, 1.0]])
    assert removed(x).tolist() == [False, True, False, True]       # on the offset plane: kept
    assert removed(x[:, :2]).tolist() == [False, True, False, False]   # 2D points lie at z = 0
    assert removed(np.array([[[0.0, 2.7]], [[0.0, 2.0]]])).tolist() == [[True], [False]]
    from liverstudy.resect.cut import nothing_removed
    none = nothing_removed(np.zeros((4, 3, 2)))
    assert none.shape == (4, 3) and none.dtype == bool and not none.any()


@pytest.mark.parametrize("dim", [2, 3])
def test_the_cut_mesh_boundary_is_closed_and_each_facet_bounds_one_kept_cell(dim):
    mesh = meshgen.disk(10.0, 1.0) if dim == 2 else meshgen.ellipsoid([10.0, 8.0, 6.0], 2.5)
    part, kept = cut_mesh(mesh, plane_indicator([1.7, 0, 0], [1.0, 0.3, 0.0]))
    own = {tuple(sorted(c[np.arange(dim + 1) != i])) for c in part.cells for i in range(dim + 1)}
    count = {}
    for c in part.cells:
        for i in range(dim + 1):
            k = tuple(sorted(c[np.arange(dim + 1) != i]))
            count[k] = count.get(k, 0) + 1
    boundary = sorted(k for k, v in count.items() if v == 1)
    assert sorted(tuple(sorted(f)) for f in part.facets) == boundary and set(boundary) <= own
    if dim == 2:                                         # a closed polygon: every boundary node in two edges
        assert np.all(np.bincount(part.facets.ravel()) [np.unique(part.facets)] == 2)
    with pytest.raises(ResectionError, match="^the cut removes the whole mesh$"):
        cut_mesh(mesh, lambda x: np.ones(len(x), bool))
    one = np.zeros(len(mesh.cells), bool)
    one[5] = True
    single, kept = cut_mesh(mesh, lambda x: ~one)
    assert kept.tolist() == [5] and len(single.cells) == 1 and len(single.facets) == dim + 1


def test_terminals_and_sealed_ends_next_to_the_root():
    """Root 0 -> {1 (terminal), 2 -> {3, 4}}: cutting 3 and 4 leaves 2, a child of node 0, with two sealed
    stumps and no flow; the root vessel dilates to carry 4.5 with Delta p 0.2; cutting only node 1
    of the first forest is not a root removal."""
    x = np.array([[0, 0, 0], [1, 1, 0], [1, -1, 0], [3, -1, 0], [3, -2, 0]], float)
    parent = np.array([-1, 0, 0, 2, 2])
    info = TreeInfo("pv", "supply", root_pressure=0.4, pressure_drop=0.2, flow=3.0, n_terminals=3)
    flow, radius, pressure = forest_hydraulics(x, parent, np.zeros(5, np.int64), [info], ETA)
    f = Forest(position=x, parent=parent, tree=np.zeros(5, np.int64), radius=radius, flow=flow, pressure=pressure,
               active=np.ones(5, bool), trees=(info,))
    out, (row,) = resect_forest(f, plane_indicator([2.0, 0, 0], [1.0, 0, 0]), inflow_factor=1.5, eta=ETA)
    assert (row["N_term_before"], row["N_term"], row["N_sealed"], row["N_vessel"]) == (3, 1, 2, 4)
    assert out.parent.tolist() == [-1, 0, 0, 2, 2]                  # 2 ends in two stumps on the plane
    assert np.allclose(out.position[3:], [[2.0, -1.0, 0.0], [2.0, -1.5, 0.0]], rtol=0, atol=1e-14)
    assert out.flow[1:].tolist() == [4.5, 0.0, 0.0, 0.0] and out.pressure[2] == out.pressure[0]
    assert out.radius[1] == pytest.approx((4.5 * 8 * ETA / math.pi * math.sqrt(2) / 0.2) ** 0.25, rel=1e-12)
    # a vessel leaving the root crosses the cut: y > 0.5 takes terminal 1 and leaves a stump at (0.5, 0.5)
    top, (row,) = resect_forest(f, plane_indicator([0.0, 0.5, 0.0], [0.0, 1.0, 0.0]), inflow_factor=1.0, eta=ETA)
    assert top.parent.tolist() == [-1, 0, 1, 1, 0] and top.active.all()          # kept 0, 2, 3, 4; the stump
    assert np.allclose(top.position[4], [0.5, 0.5, 0.0], rtol=0, atol=1e-14)
    assert (row["N_term"], row["N_sealed"], row["N_removed"], row["N_orphan"]) == (2, 1, 1, 0)
    g = _two_tree_forest()
    node1 = lambda p: np.all(np.isclose(np.asarray(p), [1.0, 0.0, 0.0]), axis=-1)
    with pytest.raises(ResectionError, match="^the cut leaves tree pv without an active terminal$"):
        resect_forest(g, node1, 1.0, ETA)


def test_a_plane_cut_of_an_ellipsoid_is_clipped_capped_and_remeshed_to_the_exact_volume():
    """Ellipsoid 10 x 8 x 6 mm cut by an oblique plane: the remnant's volume against the analytic cap formula,
    the cut face flat with the analytic section area, every remnant centroid inside its healthy source cell
    (barycentric coordinates by hand)."""
    from liverstudy.mesh.cell_grid import boundary_faces
    from liverstudy.resect.remesh import remeshed_remnant
    a, b, c, h = 10.0, 8.0, 6.0, 0.6
    healthy = meshgen.ellipsoid((a, b, c), h)
    n = np.array([1.0, 0.3, -0.2]) / np.linalg.norm([1.0, 0.3, -0.2])
    point, offset = np.array([1.7, 0.0, 0.0]), 0.4
    s = math.sqrt((a * n[0]) ** 2 + (b * n[1]) ** 2 + (c * n[2]) ** 2)
    d = (point @ n + offset) / s                          # the plane's distance in the unit-sphere image
    exact = a * b * c * math.pi * (4 / 3 - (1 - d) ** 2 * (2 + d) / 3)
    section = a * b * c * math.pi * (1 - d * d) / s
    remnant, src = remeshed_remnant(healthy, point, n, offset, h)
    assert remnant.volume() == pytest.approx(exact, rel=5e-3)
    side = (remnant.points - point) @ n - offset
    assert side.max() < 1e-9 * a
    faces = boundary_faces(remnant.cells)
    flat = np.all(np.abs(side[faces]) < 1e-9 * a, axis=1)
    tri = remnant.points[faces[flat]]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    assert area == pytest.approx(section, rel=1e-2)
    x = healthy.points[healthy.cells[src]]                # (m, 4, 3): the source tetrahedra
    lam = np.linalg.solve(np.transpose(x[:, 1:] - x[:, :1], (0, 2, 1)), (remnant.centroids() - x[:, 0])[..., None])
    lam = np.concatenate([1 - lam[:, :, 0].sum(axis=1, keepdims=True), lam[:, :, 0]], axis=1)
    assert lam.min() > -1e-9
    with pytest.raises(ResectionError, match="removes the whole organ"):
        remeshed_remnant(healthy, point, n, -20.0, h)


@functools.lru_cache(maxsize=1)
def _creased_liver_mesh():
    from test_mesh import _creased_liver
    s = _creased_liver()
    return meshgen.from_surface(s.points, s.triangles, 6.0, name="creased")


def _kept_volume(mesh, point, n):
    """Exact volume of {(x - point) . n <= 0} in a tetrahedral mesh: whole tetrahedra plus, for those the plane
    crosses, the convex hull (scipy's qhull) of their kept vertices and edge crossings."""
    from scipy.spatial import ConvexHull
    x = mesh.points[mesh.cells]
    d = (x - point) @ n
    vol = np.abs(np.linalg.det(x[:, 1:] - x[:, :1])) / 6
    total = vol[(d <= 0).all(axis=1)].sum()
    for xt, dt in zip(x[(d > 0).any(axis=1) & (d < 0).any(axis=1)], d[(d > 0).any(axis=1) & (d < 0).any(axis=1)]):
        pts = [xt[i] for i in range(4) if dt[i] <= 0]
        pts += [xt[i] + dt[i] / (dt[i] - dt[j]) * (xt[j] - xt[i]) for i in range(4) for j in range(i + 1, 4)
                if dt[i] * dt[j] < 0]
        total += ConvexHull(np.array(pts)).volume
    return total


@pytest.mark.parametrize("point, normal", [((11.0, 0.0, 0.0), (1.0, 0.0, 0.0)),       # three cap loops
                                           ((0.0, 0.0, 0.0), (1.0, 0.3, 0.1)),        # saddles near the plane
                                           ((40.0, 0.0, 0.0), (1.0, 0.0, 0.2))])
def test_a_creased_segmented_liver_is_cut_with_a_flat_face_and_its_own_surface_elsewhere(point, normal):
    """The remnant of a creased, segmented-looking liver (mesh_size 6) keeps the healthy boundary mesh away from
    the cut line, has a flat cut face, holds the exact kept volume of the healthy mesh to 0.5 %, has no
    slivers along the cut (worst element quality near the healthy mesh's), and its centroids lie in their
    source cells (all but < 0.1 %, at the cut, outside the healthy mesh by the snapping of nodes onto the
    plane)."""
    from liverstudy.mesh.cell_grid import CellGrid, boundary_faces
    from liverstudy.resect.remesh import remeshed_remnant
    healthy = _creased_liver_mesh()
    n = np.asarray(normal) / np.linalg.norm(normal)
    remnant, src = remeshed_remnant(healthy, np.asarray(point), n, 0.0, 6.0)
    assert remnant.volume() == pytest.approx(_kept_volume(healthy, np.asarray(point), n), rel=5e-3)
    side = (remnant.points - point) @ n
    assert side.max() < 1e-9
    faces = boundary_faces(remnant.cells)
    on_cut = np.all(np.abs(side[faces]) < 1e-9, axis=1)
    rest = np.unique(faces[~on_cut])
    healthy_pts = healthy.points[np.unique(boundary_faces(healthy.cells))]
    from scipy.spatial import cKDTree
    new = cKDTree(healthy_pts).query(remnant.points[rest])[0] > 1e-9
    assert np.abs(side[rest[new]]).max() < 1e-9            # every new surface node is on the cut line
    located = CellGrid.from_mesh(healthy).locate(remnant.centroids())
    assert (located[located >= 0] == src[located >= 0]).all()
    outside = located < 0                                  # where nodes moved onto the plane bulge out
    assert outside.mean() < 1e-3 and np.abs(side[remnant.cells[outside]]).min(initial=0) < 6.0
    # without moving nodes onto the plane the clip's slivers give 0.004-0.12 x the healthy worst here;
    # with it 0.89-1.31 (gmsh 4.11, Debian 12) and 0.34 (gmsh on Debian 13)
    assert _worst_quality(remnant) > 0.2 * _worst_quality(healthy)


def _worst_quality(mesh):
    """min over tetrahedra of 6 sqrt(2) volume / longest edge^3 (1 for a regular tetrahedron)."""
    x = mesh.points[mesh.cells]
    vol = np.abs(np.linalg.det(x[:, 1:] - x[:, :1])) / 6
    edge = np.max([np.linalg.norm(x[:, i] - x[:, j], axis=1) for i in range(4) for j in range(i + 1, 4)], axis=0)
    return float((6 * math.sqrt(2) * vol / edge**3).min())


def test_the_cut_figure_s_section_passes_through_the_removed_tissue():
    """The cap z > 4 of an ellipsoid with semi-axis c = 6: a mid-height section (z = 0) misses it, the section at
    its volume centroid cuts it; the centroid of a cap of height 2 lies at 4 + 2 (4 c - h) / (4 (3 c - h)) = 4.7
    (a closed form for an ellipsoid's cap, the same as the sphere's scaled along z)."""
    from liverstudy.analysis.maps import centroid_height, section_polygons
    mesh = meshgen.ellipsoid([10.0, 8.0, 6.0], 1.0)
    removed = mesh.centroids()[:, 2] > 4.0
    _, at_mid = section_polygons(mesh.points, mesh.cells, 0.0)
    assert not removed[at_mid].any()
    z = centroid_height(mesh, removed)
    _, at_z = section_polygons(mesh.points, mesh.cells, z)
    assert removed[at_z].sum() > 20
    c, h = 6.0, 2.0
    assert z == pytest.approx(c - h + h * (4 * c - h) / (4 * (3 * c - h)), abs=0.15)


def test_the_forest_figure_shows_every_tree_and_the_orphans_in_both_views(tmp_path):
    """trees-resection.png: each panel holds the blue (tree 0), orange (tree 1) and gold (orphan) vessels."""
    import matplotlib.image as mpimg
    from matplotlib.colors import rgb_to_hsv

    from liverstudy.analysis.tree_figures import VIEWS, plot_forest
    from liverstudy.trees.forest import Forest, TreeInfo

    position = np.array([[-6.0, -1.0, -2.0], [-5.0, 1.0, 0.5], [-2.0, 4.0, 3.0], [-8.0, 3.5, 2.0],
                         [6.0, -2.0, 2.5], [4.5, 1.5, -0.5], [1.5, 5.0, -3.0], [8.5, 4.0, -1.0], [7.0, 6.0, -2.5]])
    parent = np.array([-1, 0, 1, 1, -1, 4, 5, 5, 7])
    tree = np.array([0, 0, 0, 0, 1, 1, 1, 1, 1])
    radius = np.array([np.nan, 4.0, 3.0, 2.5, np.nan, 4.5, 3.5, 3.0, 2.0])      # mm: 1.2-2.7 pt wide lines
    active = np.array([True, True, True, True, True, True, True, True, False])     # the last vessel orphaned
    infos = (TreeInfo("portal_vein", "supply", 1.0, 0.5, 10.0, 2),
             TreeInfo("hepatic_vein", "drain", 0.0, 0.5, 10.0, 2))
    forest = Forest(position, parent, tree, radius, np.ones(9), np.ones(9), active, infos)
    path = tmp_path / "forest.png"
    plot_forest(forest, path, title="plan")
    hsv = rgb_to_hsv(mpimg.imread(path)[..., :3])
    coloured = hsv[..., 1] > 0.3
    hue = hsv[..., 0]
    assert len(VIEWS) == 2 and not any(word in " ".join(VIEWS) for word in ("inferior", "anterior"))
    height, width = hue.shape
    for half in (slice(0, width // 2), slice(width // 2, width)):
        h, c = hue[height // 4:, half], coloured[height // 4:, half]      # below the titles and the legend
        assert np.sum(c & (abs(h - 0.57) < 0.05)) > 100         # tab10 blue
        assert np.sum(c & (abs(h - 0.08) < 0.03)) > 100         # tab10 orange
        assert np.sum(c & (abs(h - 0.14) < 0.02)) > 40          # gold
