"""Partial resection: remove a region from the mesh and the trees, find orphans, redistribute flow.

Vessels are cut exactly: a segment crossing the cut surface is split where it crosses.
The part towards the root ends there in a sealed end (no flow); the part beyond the cut
starts there, at an orphan top with parent -1. Kept nodes that lose their path to the
root are orphans: they stay in the file with ``active = False`` and no flow. A cut along
segment or territory boundaries (anatomical_cut) keeps instead the vessels that feed or drain the
remnant, wherever they run, and ligates their branches into the removed tissue. Each
supplying tree's perfusion flow, times ``inflow_factor``, is then spread evenly over its
remaining active terminals; Kirchhoff gives the flows, and the vessels either dilate to
pass them with the tree's pressure drop (vasodilation, the paper's response) or keep their
radii (fixed_radius, pressures from Poiseuille starting at the root pressure).
"""
from __future__ import annotations

from dataclasses import replace
from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from ..mesh.domain import Mesh
from ..trees.forest import Forest, accumulate_up, levels
from ..trees.hydraulics import fixed_radius_pressures, solve_hydraulics
from ..trees.territories import Territories


VESSEL_RESPONSES = ("vasodilation", "fixed_radius", "source_only")
BISECTIONS = 60          # halvings of a crossing vessel: the cut point to round-off for any segment length


class ResectionError(ValueError):
    """A cut that cannot be applied (removes a root, removes everything...)."""


def nothing_removed(x: np.ndarray) -> np.ndarray:
    """The removed region of no cut: empty (points of shape (..., 2) or (..., 3))."""
    return np.zeros(np.asarray(x).shape[:-1], bool)


def plane_indicator(point, normal, offset: float = 0.0) -> Callable[[np.ndarray], np.ndarray]:
    """Removed region {x : (x - point) . n > offset} of a cut plane, n = normal / |normal|.

    Accepts points of shape (..., 2) (a 2D mesh, z = 0) or (..., 3).
    """
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    p0 = np.asarray(point, float)

    def removed(x):
        x = np.asarray(x, float)
        if x.shape[-1] == 2:
            x = np.concatenate([x, np.zeros(x.shape[:-1] + (1,))], axis=-1)
        return (x - p0) @ n > offset
    return removed


def territory_indicator(territories: Territories, numbers,
                        centroids: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """removed(x) of a territory cut, cell by cell (cellwise_indicator): the cells of the territories
    ``numbers`` but those that hold (by nearest centroid) a kept terminal of the territory tree. Vessels of the
    other trees are thus cut where they leave the kept cells (a point's own territory may differ from its
    cell's)."""
    kd = cKDTree(centroids)
    cells_removed = np.isin(territories.cell_number, numbers)
    kept_ends = territories.terminals[~np.isin(territories.number, numbers)]
    if len(kept_ends):
        cells_removed[kd.query(kept_ends[:, :centroids.shape[1]])[1]] = False
    return cellwise_indicator(centroids, cells_removed, kd)


def cellwise_indicator(centroids: np.ndarray, cells_removed: np.ndarray,
                       kd: cKDTree | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """removed(x) of a cut that removes whole cells: that of the cell whose centroid [mm] is nearest x (``kd``:
    a KD-tree of the centroids, if one exists), so no kept node lies beyond the remnant's staircase."""
    kd = cKDTree(centroids) if kd is None else kd

    def removed(x):
        x = np.asarray(x, float)
        _, nearest = kd.query(x.reshape(-1, x.shape[-1])[:, :centroids.shape[1]])
        return cells_removed[nearest].reshape(x.shape[:-1])
    return removed


def cut_mesh(mesh: Mesh, removed: Callable[[np.ndarray], np.ndarray]) -> tuple[Mesh, np.ndarray]:
    """Cells whose centroid is not removed, renumbered; returns (mesh, kept cell indices)."""
    return remnant_of(mesh, removed(mesh.centroids()))


def remnant_of(mesh: Mesh, cells_removed: np.ndarray) -> tuple[Mesh, np.ndarray]:
    """The mesh without the ``cells_removed`` (bool per cell), renumbered; returns (mesh, kept cell indices)."""
    keep = np.flatnonzero(~cells_removed)
    if len(keep) == 0:
        raise ResectionError("the cut removes the whole mesh")
    cells = mesh.cells[keep]
    used, inverse = np.unique(cells, return_inverse=True)
    cells = inverse.reshape(cells.shape).astype(np.int64)
    d = mesh.dim
    faces = np.concatenate([np.delete(cells, i, axis=1) for i in range(d + 1)])
    key = np.sort(faces, axis=1)
    _, idx, counts = np.unique(key, axis=0, return_index=True, return_counts=True)
    facets = faces[idx[counts == 1]]
    return Mesh(points=mesh.points[used], cells=cells, facets=facets), keep


def crossing_points(a: np.ndarray, b: np.ndarray, removed: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """Where the segments a -> b (a kept, b removed; (m, 3) mm) leave the kept region: bisection on the
    indicator to round-off, so the point is kept and lies on the cut surface (exactly on a plane)."""
    lo, hi = np.zeros(len(a)), np.ones(len(a))
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        out = removed(a + mid[:, None] * (b - a))
        lo, hi = np.where(out, lo, mid), np.where(out, mid, hi)
    return a + lo[:, None] * (b - a)


def _split_at_the_cut(f: Forest, gone: np.ndarray, removed, ligated: np.ndarray) -> tuple:
    """Kept nodes (in order) and one new node per vessel crossing the cut, at the crossing.

    A vessel from a kept node into the removed region ends at a new node on the cut (a sealed end); from a
    ``ligated`` node (a hilar node, kept but inside the removed region, or a branch point of a subtree cut
    out whole) it is tied off at the node and leaves no stump. A vessel
    coming out of the removed region starts at a new node on the cut with parent -1 (the top of an orphan).
    Returns position, parent, tree, radius and the old index of each kept node.
    """
    seg = f.parent >= 0
    up = np.maximum(f.parent, 0)
    into = np.flatnonzero(seg & gone & ~gone[up] & ~ligated[up])              # kept parent, removed child
    out_of = np.flatnonzero(seg & ~gone & gone[np.maximum(f.parent, 0)])      # removed parent, kept child
    keep = np.flatnonzero(~gone)
    k = len(keep)
    new_index = np.full(f.n_nodes, -1, dtype=np.int64)
    new_index[keep] = np.arange(k)
    tops = k + len(into) + np.arange(len(out_of))
    position = np.concatenate([f.position[keep],
                               crossing_points(f.position[f.parent[into]], f.position[into], removed),
                               crossing_points(f.position[out_of], f.position[f.parent[out_of]], removed)])
    parent = np.concatenate([np.where(f.parent[keep] >= 0, new_index[np.maximum(f.parent[keep], 0)], -1),
                             new_index[f.parent[into]], np.full(len(out_of), -1, dtype=np.int64)])
    parent[new_index[out_of]] = tops
    tree = np.concatenate([f.tree[keep], f.tree[into], f.tree[out_of]])
    radius = np.concatenate([f.radius[keep], f.radius[into], np.full(len(out_of), np.nan)])
    return position, parent, tree, radius, keep


def hilar_vessels(parent: np.ndarray, gone: np.ndarray) -> np.ndarray:
    """Removed nodes that a surgeon keeps: those reached from a tree's root through removed nodes only (the
    root itself included) that still lead to kept tissue. They are the hilar trunks feeding the remnant, as
    when a left hepatectomy keeps the portal vein and hepatic artery proper up to the right branches.
    Everything else in the removed region goes; its vessels into the remnant become orphans as before."""
    lv = levels(parent)
    from_root = np.zeros(len(parent), bool)       # removed, with only removed nodes up to the root
    for nodes in lv:
        up = parent[nodes]
        from_root[nodes] = gone[nodes] & np.where(up < 0, True, from_root[np.maximum(up, 0)])
    return from_root & leads_to(parent, ~gone, lv)


def leads_to(parent: np.ndarray, ends: np.ndarray, lv: list[np.ndarray] | None = None) -> np.ndarray:
    """Nodes whose subtree (the node included) holds one of the ``ends`` (bool per node)."""
    return accumulate_up(parent, ends.astype(float), lv) > 0


def anatomical_cut(forest: Forest, removed: Callable[[np.ndarray], np.ndarray],
                   territories: Territories | None = None, numbers=()) -> tuple[np.ndarray, np.ndarray]:
    """(gone, ligated) nodes of a cut along segment or territory boundaries, for `resect_forest`.

    Gone: the nodes in the removed region but those on a path from a root to an active terminal in the remnant.
    Dissecting along the boundary, the surgeon keeps the vessels that feed or drain the remnant (the middle
    hepatic vein in a right hepatectomy) and ligates their branches into the removed tissue: the kept nodes in
    the removed region are ligated, so no stump is left (a plane transection instead severs whatever crosses
    it). Of the tree of the ``territories``, a cut of the territories ``numbers`` removes the removed subtrees
    whole and the branches that lead to none of its kept terminals, and ligates all it keeps (its vessels
    elsewhere may cross a removed territory)."""
    inside = removed(forest.position)
    lv = levels(forest.parent)
    kept_end = np.zeros(forest.n_nodes, bool)
    kept_end[forest.terminals()] = True
    kept_end &= forest.active & ~inside
    ligated = inside & leads_to(forest.parent, kept_end, lv)
    gone = inside & ~ligated
    if territories is not None and len(numbers):
        mine = forest.tree == territories.tree_index
        its_kept_end = np.zeros(forest.n_nodes, bool)
        its_kept_end[territories.terminal_nodes[~np.isin(territories.number, numbers)]] = True
        feeds_kept = leads_to(forest.parent, its_kept_end, lv)
        gone[mine] = (np.isin(territories.node_number, numbers) | ~feeds_kept)[mine]
        ligated[mine] = ~gone[mine]
    return gone, ligated


def resect_forest(forest: Forest, removed: Callable[[np.ndarray], np.ndarray], inflow_factor: float,
                  eta: float, vessel_response: str = "vasodilation",
                  gone: np.ndarray | None = None, ligated: np.ndarray | None = None) -> tuple[Forest, list[dict]]:
    """The resected forest and, per tree, the counts of the paper's resected-tree table.

    gone: the removed nodes, where not ``removed(position)`` (a territory cut removes its subtrees whole);
    ligated: kept nodes whose vessels into removed nodes end at the node, without a stump on the cut (the
    branch points of subtrees removed whole).

    vessel_response: ``vasodilation`` recomputes the radii of the vessels that carry flow so that the
    redistributed flows pass with the tree's pressure drop (paper, section "Volumetric growth vs. lobular
    remodeling"; every active terminal back at p_root -+ Delta p); ``fixed_radius`` keeps the radii and
    the pressures follow from Poiseuille; ``source_only`` (no cut) leaves the trees as they are and only
    marks the supply source for scaling by ``inflow_factor`` (the paper's disk perturbation).
    """
    if vessel_response not in VESSEL_RESPONSES:
        raise ValueError(f"resection.vessel_response = {vessel_response!r}: expected one of {VESSEL_RESPONSES}")
    f = forest
    gone = removed(f.position) if gone is None else np.array(gone, bool)
    if vessel_response == "source_only":
        return _source_only(f, gone, inflow_factor)
    hilar = hilar_vessels(f.parent, gone & f.active)
    gone &= ~hilar
    for r in np.flatnonzero(f.parent < 0):
        if gone[r] and f.active[r]:
            raise ResectionError(f"the cut removes the root of tree {f.trees[f.tree[r]].name} and everything "
                                 "it supplies")
    ligated = hilar if ligated is None else hilar | ligated
    x, parent, tree, radius, keep = _split_at_the_cut(f, gone, removed, ligated)
    n = len(parent)
    was_leaf = (np.bincount(f.parent[f.parent >= 0], minlength=f.n_nodes) == 0) & (f.parent >= 0)
    was_root = np.zeros(n, bool)
    was_root[:len(keep)] = (f.parent[keep] < 0) & f.active[keep]
    active = np.zeros(n, bool)                                   # connected to a tree root
    lv = levels(parent)
    for nodes in lv:
        up = parent[nodes]
        active[nodes] = np.where(up < 0, was_root[nodes], active[np.maximum(up, 0)])
    terminal = np.zeros(n, bool)
    terminal[:len(keep)] = was_leaf[keep]
    terminal &= active
    leaf_now = (np.bincount(parent[parent >= 0], minlength=n) == 0) & (parent >= 0)
    sealed = leaf_now & ~terminal & active
    infos, rows = [], []
    q_leaf = np.zeros(n)
    for i, t in enumerate(f.trees):
        mine = tree == i
        n_term = int(np.sum(terminal & mine))
        factor = inflow_factor if t.kind == "supply" else 1.0
        flow = t.flow * factor
        if n_term == 0:
            raise ResectionError(f"the cut leaves tree {t.name} without an active terminal")
        q_leaf[terminal & mine] = flow / n_term
        infos.append(replace(t, flow=flow, n_terminals=n_term,
                             attrs=dict(t.attrs, flow_healthy=t.flow, inflow_factor=factor)))
        seg_after = mine & (parent >= 0)
        rows.append({"tree": t.name, "kind": t.kind,
                     "N_vessel_before": int(np.sum((f.tree == i) & (f.parent >= 0))),
                     "N_vessel": int(np.sum(seg_after & active)),
                     "N_term_before": int(np.sum(was_leaf & (f.tree == i))),
                     "N_term": n_term,
                     "N_orphan": int(np.sum((mine & ~active)[:len(keep)])),
                     "N_removed": int(np.sum(gone & (f.tree == i))),
                     "N_sealed": int(np.sum(sealed & mine)),
                     "Q_perf": flow})
    flow = accumulate_up(parent, q_leaf, lv)
    flow = np.where(parent >= 0, flow, np.nan)
    flow[~active & (parent >= 0)] = 0.0
    if vessel_response == "vasodilation":
        radius, pressure = _dilated(x, parent, tree, radius, q_leaf, infos, eta, lv)
    else:
        pressure = fixed_radius_pressures(x, parent, flow, radius, tree, infos, eta)
    pressure[~active] = np.nan
    out = Forest(position=x, parent=parent, tree=tree, radius=radius, flow=flow, pressure=pressure,
                 active=active, trees=tuple(infos),
                 attrs=dict(f.attrs, resected=1, inflow_factor=float(inflow_factor),
                            vessel_response=vessel_response))
    return out, rows


def _dilated(x, parent, tree, radius, q_leaf, infos, eta: float, lv) -> tuple[np.ndarray, np.ndarray]:
    """Radii of the flowing vessels from the final hydraulics with the redistributed terminal flows and each
    tree's pressure drop; vessels without flow (sealed, orphaned) keep their radii."""
    new_radius, pressure = radius.copy(), np.zeros(len(parent))
    for i, info in enumerate(infos):
        mine = tree == i
        tree_lv = [nodes[mine[nodes]] for nodes in lv]
        h = solve_hydraulics(x, np.where(mine, parent, -1), np.where(mine, q_leaf, 0.0), eta, info.root_pressure,
                             info.pressure_drop, info.kind, [nodes for nodes in tree_lv if len(nodes)])
        flowing = mine & (np.nan_to_num(h.flow) > 0)
        new_radius[flowing] = h.radius[flowing]
        pressure[mine] = h.pressure[mine]
    return new_radius, pressure


def _source_only(f: Forest, gone: np.ndarray, inflow_factor: float) -> tuple[Forest, list[dict]]:
    """The healthy forest, marked so that homogenization scales the supply source by ``inflow_factor`` and
    keeps every coefficient healthy (paper, disk growth example: the flow through the supplying tree
    doubled, "the rest of the setup ... remains identical")."""
    if gone.any():
        raise ResectionError("resection.vessel_response = source_only scales the inflow of the uncut organ: "
                             "it needs resection.plane: null")
    rows = []
    terminal_tree = f.tree[f.terminals()]
    for i, t in enumerate(f.trees):
        n_seg = len(f.segments(tree=i))
        n_term = int(np.sum(terminal_tree == i))
        factor = inflow_factor if t.kind == "supply" else 1.0
        rows.append({"tree": t.name, "kind": t.kind, "N_vessel_before": n_seg, "N_vessel": n_seg,
                     "N_term_before": n_term, "N_term": n_term, "N_orphan": 0, "N_removed": 0, "N_sealed": 0,
                     "Q_perf": t.flow * factor})
    attrs = dict(f.attrs, resected=1, inflow_factor=float(inflow_factor), vessel_response="source_only",
                 source_factor=float(inflow_factor))
    return f.replace(attrs=attrs), rows
