"""Perfusion territories of one tree: the cells each of its k largest disjoint subtrees supplies.

The k subtrees come from splitting, k - 1 times, the subtree that carries the most flow into its
children, starting from the trunk below the root (the hilum for the portal vein): they partition the
tree's terminals. A point belongs to the territory of its nearest terminal (the terminal's Voronoi
cell), so a territory holds every terminal of its subtree and the tissue those terminals feed.
Territories are numbered like the segments of a reference labelling where one exists (the built-in
liver's geometric Couinaud segments: the numbering that overlaps them most, by volume), else 1 … k by
decreasing volume.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from .forest import Forest, children_csr, levels


class TerritoryError(ValueError):
    """A tree that cannot give the territories asked for."""


def subtree_roots(parent: np.ndarray, flow: np.ndarray, root: int, k: int) -> np.ndarray:
    """Distal nodes of the k disjoint subtrees below ``root`` that together hold all its terminals: the trunk,
    then k - 1 times the subtree of most flow [mm^3/s] (ties: the lower node index) replaced by its children."""
    indptr, order = children_csr(parent)

    def children(n: int) -> list[int]:
        return order[indptr[n]:indptr[n + 1]].tolist()

    frontier = children(root)
    if not frontier:
        raise TerritoryError(f"node {root} has no vessel below it")
    while len(frontier) < k:
        splittable = [n for n in frontier if indptr[n + 1] > indptr[n]]
        if not splittable:
            raise TerritoryError(f"the tree has only {len(frontier)} terminals below its root: fewer than the "
                                 f"{k} territories asked for")
        biggest = max(splittable, key=lambda n: (flow[n], -n))
        frontier.remove(biggest)
        frontier.extend(children(biggest))
    if len(frontier) > k:          # a split into three or more children overshot: merge is impossible
        raise TerritoryError(f"splitting gives {len(frontier)} subtrees, not {k} (a node with more than two "
                             "children)")
    return np.array(sorted(frontier), np.int64)


def subtree_of_nodes(parent: np.ndarray, roots: np.ndarray) -> np.ndarray:
    """Index into ``roots`` of the subtree each node lies in (-1 above or outside them)."""
    label = np.full(len(parent), -1, np.int64)
    label[roots] = np.arange(len(roots))
    for nodes in levels(parent):
        up = parent[nodes]
        inherit = (up >= 0) & (label[nodes] < 0)
        label[nodes[inherit]] = label[up[inherit]]
    return label


def number_by_overlap(territory: np.ndarray, volume: np.ndarray, k: int,
                      reference: np.ndarray | None = None) -> np.ndarray:
    """Number (1 … k) of each territory 0 … k-1 of the cells: the one-to-one matching to the ``reference`` cell
    labels 1 … k that maximises the overlapping volume [mm^3], or the rank by decreasing volume."""
    if reference is not None:
        overlap = np.zeros((k, k))
        ok = (reference >= 1) & (reference <= k)
        np.add.at(overlap, (territory[ok], reference[ok] - 1), volume[ok])
        rows, cols = linear_sum_assignment(overlap, maximize=True)
        number = np.empty(k, np.int64)
        number[rows] = cols + 1
        return number
    per = np.bincount(territory, weights=volume, minlength=k)
    number = np.empty(k, np.int64)
    number[np.lexsort((np.arange(k), -per))] = np.arange(1, k + 1)
    return number


@dataclass(frozen=True)
class Territories:
    """The territories of one tree: its active terminals with their territory numbers (1 … k), and the number
    of each cell they were computed on."""

    tree: str
    tree_index: int             # index of the tree in the forest
    terminal_nodes: np.ndarray  # (n,) forest nodes of the tree's active terminals
    terminals: np.ndarray       # (n, dim) mm, their positions
    number: np.ndarray          # (n,) territory of each terminal
    subtree_root: np.ndarray    # (k,) node of each territory's subtree, in the order of ``number`` 1 … k
    node_number: np.ndarray     # (forest nodes,) territory of each node of the tree's subtrees, 0 elsewhere
    cell_number: np.ndarray     # (cells,) territory of each cell: the one of the terminal nearest its centroid

    def __post_init__(self):
        object.__setattr__(self, "_kd", cKDTree(self.terminals))

    def of(self, points: np.ndarray) -> np.ndarray:
        """Territory number of points (..., dim) [mm]: the one of the nearest terminal."""
        x = np.asarray(points, float)
        _, nearest = self._kd.query(x.reshape(-1, x.shape[-1])[:, :self.terminals.shape[1]])
        return self.number[nearest].reshape(x.shape[:-1])

    def volumes(self, cell_volumes: np.ndarray) -> dict[int, float]:
        """Volume [mm^3] of each territory 1 … k from the cells' volumes."""
        per = np.bincount(self.cell_number, weights=cell_volumes, minlength=len(self.subtree_root) + 1)
        return {k: float(per[k]) for k in range(1, len(self.subtree_root) + 1)}


def territories(forest: Forest, tree: str, k: int, centroids: np.ndarray, volumes: np.ndarray,
                reference: np.ndarray | None = None) -> Territories:
    """The k territories of tree ``tree`` on cells (``centroids`` (n, dim) mm, ``volumes`` (n,) mm^3), numbered
    after the ``reference`` cell labels where given."""
    names = [t.name for t in forest.trees]
    if tree not in names:
        raise TerritoryError(f"'resection.territory_tree' = {tree!r} is not a tree of the forest; its trees: "
                             f"{', '.join(names)}")
    i = names.index(tree)
    (root,) = np.flatnonzero((forest.parent < 0) & (forest.tree == i))
    roots = subtree_roots(forest.parent, np.nan_to_num(forest.flow), int(root), k)
    node_label = subtree_of_nodes(forest.parent, roots)
    ends = np.intersect1d(forest.terminals(), np.flatnonzero((forest.tree == i) & forest.active))
    dim = centroids.shape[1]
    nearest = cKDTree(forest.position[ends, :dim]).query(centroids)[1]
    number = number_by_overlap(node_label[ends][nearest], volumes, k, reference)
    node_number = np.where(node_label >= 0, number[np.maximum(node_label, 0)], 0)
    return Territories(tree, i, ends, forest.position[ends, :dim], node_number[ends], roots[np.argsort(number)],
                       node_number, node_number[ends][nearest])
