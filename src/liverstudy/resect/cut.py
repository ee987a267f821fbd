"""Partial resection: remove a region from the mesh and the trees, find orphans, redistribute flow.

A segment whose distal node lies in the removed region is removed; its proximal node,
if it is left without children, becomes a sealed end (no flow). Kept nodes that lose
their path to the root (their parent was removed) are orphans: they stay in the file
with ``active = False`` and no flow (an orphan subtree's top node has parent -1).
Each supplying tree's perfusion flow, times ``inflow_factor``, is then spread evenly
over its remaining active terminals; the vessels keep their radii, so flows follow
from Kirchhoff and pressures from Poiseuille starting at the root pressure.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Callable

import numpy as np

from ..mesh.domain import Mesh
from ..trees.forest import Forest, accumulate_up, levels
from ..trees.hydraulics import fixed_radius_pressures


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


def cut_mesh(mesh: Mesh, removed: Callable[[np.ndarray], np.ndarray]) -> tuple[Mesh, np.ndarray]:
    """Cells whose centroid is not removed, renumbered; returns (mesh, kept cell indices)."""
    keep = np.flatnonzero(~removed(mesh.centroids()))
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


def resect_forest(forest: Forest, removed: Callable[[np.ndarray], np.ndarray], inflow_factor: float,
                  eta: float) -> tuple[Forest, list[dict]]:
    """The resected forest and, per tree, the counts of the paper's resected-tree table."""
    f = forest
    n = f.n_nodes
    gone = removed(f.position)
    roots = np.flatnonzero(f.parent < 0)
    for r in roots:
        if gone[r] and f.active[r]:
            raise ResectionError(f"the cut removes the root of tree {f.trees[f.tree[r]].name}")
    was_leaf = (np.bincount(f.parent[f.parent >= 0], minlength=n) == 0) & (f.parent >= 0)
    keep = np.flatnonzero(~gone)
    new_index = np.full(n, -1, dtype=np.int64)
    new_index[keep] = np.arange(len(keep))
    parent = np.where(f.parent[keep] >= 0, new_index[np.maximum(f.parent[keep], 0)], -1)
    parent[f.parent[keep] < 0] = -1
    # connected to a tree root <=> active
    is_root = (parent < 0) & (f.parent[keep] < 0) & f.active[keep]
    active = np.zeros(len(keep), bool)
    for nodes in levels(parent):
        up = parent[nodes]
        active[nodes] = np.where(up < 0, is_root[nodes], active[np.maximum(up, 0)])
    tree = f.tree[keep]
    leaf_now = (np.bincount(parent[parent >= 0], minlength=len(keep)) == 0) & (parent >= 0)
    terminal = was_leaf[keep] & active
    sealed = leaf_now & ~was_leaf[keep] & active
    infos, rows = [], []
    q_leaf = np.zeros(len(keep))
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
        seg_before = (f.tree == i) & (f.parent >= 0)
        seg_after = mine & (parent >= 0)
        rows.append({"tree": t.name, "kind": t.kind,
                     "N_vessel_before": int(seg_before.sum()),
                     "N_vessel": int(np.sum(seg_after & active)),
                     "N_term_before": int(np.sum(was_leaf & (f.tree == i))),
                     "N_term": n_term,
                     "N_orphan": int(np.sum(mine & ~active)),
                     "N_removed": int(np.sum(gone & (f.tree == i))),
                     "N_sealed": int(np.sum(sealed & mine)),
                     "Q_perf": flow})
    flow = accumulate_up(parent, q_leaf)
    flow = np.where(parent >= 0, flow, np.nan)
    flow[~active & (parent >= 0)] = 0.0
    x = f.position[keep]
    radius = f.radius[keep]
    pressure = fixed_radius_pressures(x, parent, flow, radius, tree, infos, eta)
    pressure[~active] = np.nan
    out = Forest(position=x, parent=parent, tree=tree, radius=radius, flow=flow, pressure=pressure,
                 active=active, trees=tuple(infos),
                 attrs=dict({k: v for k, v in f.attrs.items()}, resected=1,
                            inflow_factor=float(inflow_factor)))
    return out, rows
