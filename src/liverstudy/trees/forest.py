"""The forest: all vascular trees of a case as flat node arrays (docs/design.md, "Forest file").

A node's segment is the one that ends in it (the segment is identified by its distal
node), so segment values (radius, flow) live on nodes and are NaN on roots.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

KINDS = ("supply", "drain")


def as_xyz(points, what: str = "positions") -> np.ndarray:
    """``points`` as a contiguous float (n, 3) array; the numba kernels read three coordinates per point."""
    points = np.ascontiguousarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{what} must be an (n, 3) array of x, y, z (got shape {points.shape})")
    return points


@dataclass(frozen=True)
class TreeInfo:
    """Per-tree parameters (config ``trees.networks.<name>``) and results."""

    name: str
    kind: str                  # supply | drain
    root_pressure: float       # kg mm^-1 s^-2
    pressure_drop: float       # |Delta p| root to every terminal, kg mm^-1 s^-2
    flow: float                # Q_perf, mm^3 s^-1
    n_terminals: int
    attrs: dict = field(default_factory=dict)   # eta, m_b, seed, powers, counts ...

    @property
    def terminal_pressure(self) -> float:
        sign = -1.0 if self.kind == "supply" else 1.0
        return self.root_pressure + sign * self.pressure_drop


@dataclass(frozen=True)
class Forest:
    """Nodes of all trees.

    position (n, 3) mm; parent (n,) int64, -1 for roots; tree (n,) index into ``trees``;
    radius (n,) mm and flow (n,) mm^3/s of the segment ending in the node (NaN on roots);
    pressure (n,) kg mm^-1 s^-2; active (n,) bool (False for orphans after a resection).
    """

    position: np.ndarray
    parent: np.ndarray
    tree: np.ndarray
    radius: np.ndarray
    flow: np.ndarray
    pressure: np.ndarray
    active: np.ndarray
    trees: tuple[TreeInfo, ...]
    attrs: dict = field(default_factory=dict)

    @property
    def n_nodes(self) -> int:
        return len(self.parent)

    def replace(self, **changes) -> "Forest":
        return replace(self, **changes)

    def roots(self) -> np.ndarray:
        return np.flatnonzero(self.parent < 0)

    def n_children(self) -> np.ndarray:
        p = self.parent[self.parent >= 0]
        return np.bincount(p, minlength=self.n_nodes)

    def terminals(self) -> np.ndarray:
        """Indices of leaves (nodes without children that are not roots)."""
        return np.flatnonzero((self.n_children() == 0) & (self.parent >= 0))

    def segments(self, tree: int | None = None, active_only: bool = False) -> np.ndarray:
        """Distal node index of every segment (optionally of one tree, or active ones only)."""
        mask = self.parent >= 0
        if tree is not None:
            mask &= self.tree == tree
        if active_only:
            mask &= self.active
        return np.flatnonzero(mask)

    def lengths(self, segs: np.ndarray | None = None) -> np.ndarray:
        segs = self.segments() if segs is None else segs
        return np.linalg.norm(self.position[segs] - self.position[self.parent[segs]], axis=1)


class TreeError(ValueError):
    """Trees that cannot be built as configured; ``forest`` holds the state reached, if any, for inspection."""

    def __init__(self, message: str, forest: Forest | None = None):
        super().__init__(message)
        self.forest = forest


def levels(parent: np.ndarray) -> list[np.ndarray]:
    """Nodes grouped by depth (level 0 = roots); raises if some node never reaches a root."""
    csr = children_csr(parent)
    frontier = np.flatnonzero(parent < 0)
    out, seen = [], 0
    while len(frontier):
        out.append(frontier)
        seen += len(frontier)
        frontier = _children_of(csr, frontier)
    if seen != len(parent):
        raise ValueError(f"{len(parent) - seen} nodes are not connected to a root (cycle?)")
    return out


def children_csr(parent: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Children of every node as CSR (indptr, indices), children in increasing index order."""
    n = len(parent)
    nonroot = np.flatnonzero(parent >= 0)
    order = nonroot[np.argsort(parent[nonroot], kind="stable")]
    counts = np.bincount(parent[nonroot], minlength=n)
    indptr = np.concatenate([[0], np.cumsum(counts)])
    return indptr, order


def _children_of(csr, nodes: np.ndarray) -> np.ndarray:
    indptr, idx = csr
    starts, stops = indptr[nodes], indptr[nodes + 1]
    lens = stops - starts
    total = int(lens.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    offs = np.repeat(starts - np.concatenate([[0], np.cumsum(lens)[:-1]]), lens)
    return idx[np.arange(total) + offs]


def accumulate_up(parent: np.ndarray, values: np.ndarray, lv: list[np.ndarray] | None = None) -> np.ndarray:
    """Subtree sums: out[v] = values[v] + sum of out over v's children."""
    lv = levels(parent) if lv is None else lv
    out = np.array(values, dtype=float, copy=True)
    for nodes in lv[:0:-1]:
        np.add.at(out, parent[nodes], out[nodes])
    return out


def subtree_terminal_counts(parent: np.ndarray, lv: list[np.ndarray] | None = None) -> np.ndarray:
    """Number of terminals (leaves) in the subtree of every node."""
    n = len(parent)
    leaf = (np.bincount(parent[parent >= 0], minlength=n) == 0) & (parent >= 0)
    return np.rint(accumulate_up(parent, leaf.astype(float), lv)).astype(np.int64)
