"""Global geometry of a tree for a fixed topology: min sum_a w_a l_a over all branch nodes.

The problem (paper eq. weighted-length-problem, root and terminals fixed) is convex, a
weighted sum of Euclidean norms. We minimise its smoothed form
sum_a w_a sqrt(l_a^2 + delta^2) (delta = ``min_length``, which keeps the problem
differentiable where segments degenerate) by majorisation-minimisation: every
iteration replaces each norm by its tangent quadratic and minimises the resulting
weighted tree Laplacian problem *exactly* in O(n) by elimination from the leaves
to the root. Each iteration decreases f (monotone), and the iterates converge to the
global minimiser. The stopping test is the relative decrease of f.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .forest import levels


@dataclass(frozen=True)
class GeometryResult:
    position: np.ndarray
    f_before: float
    f_after: float
    iterations: int
    converged: bool
    rel_change: float


def weighted_length(x: np.ndarray, parent: np.ndarray, w: np.ndarray, delta: float = 0.0) -> float:
    seg = np.flatnonzero(parent >= 0)
    ell = np.linalg.norm(x[seg] - x[parent[seg]], axis=1)
    return float(np.sum(w[seg] * np.sqrt(ell**2 + delta**2)))


def optimize_geometry(x: np.ndarray, parent: np.ndarray, w: np.ndarray, fixed: np.ndarray,
                      tol: float = 1e-6, max_iter: int = 300, min_length: float = 1e-3,
                      lv: list[np.ndarray] | None = None) -> GeometryResult:
    """Optimal positions of the free nodes of a forest.

    x (n, 3) start positions; parent (n,) with -1 for roots; w (n,) weight of the segment
    ending in each node; fixed (n,) bool (roots and terminals). Stops when the relative
    decrease of the smoothed f over one iteration is below ``tol``.
    """
    x = np.array(x, dtype=float, copy=True)
    lv = levels(parent) if lv is None else lv
    fixed = np.asarray(fixed, bool) | (parent < 0)
    seg = np.flatnonzero(parent >= 0)
    n = len(parent)
    f0 = f_prev = weighted_length(x, parent, w, min_length)
    rel, it, converged = np.inf, 0, False
    free_levels = [nodes[~fixed[nodes]] for nodes in lv]
    for it in range(1, max_iter + 1):
        ell = np.linalg.norm(x[seg] - x[parent[seg]], axis=1)
        k = np.zeros(n)
        k[seg] = w[seg] / np.sqrt(ell**2 + min_length**2)
        # upward elimination: x_v = a_v x_parent(v) + b_v for free v, a = 0, b = x for fixed
        a = np.zeros(n)
        b = np.where(fixed[:, None], x, 0.0)
        D = np.where(fixed, 1.0, k)
        N = np.zeros((n, 3))
        for nodes, free in zip(lv[:0:-1], free_levels[:0:-1]):
            a[free] = k[free] / D[free]
            b[free] = N[free] / D[free][:, None]
            p = parent[nodes]
            np.add.at(D, p, k[nodes] * (1.0 - a[nodes]))
            np.add.at(N, p, k[nodes][:, None] * b[nodes])
        for nodes, free in zip(lv[1:], free_levels[1:]):
            x[free] = a[free][:, None] * x[parent[free]] + b[free]
        f = weighted_length(x, parent, w, min_length)
        rel = (f_prev - f) / max(abs(f_prev), 1e-300)
        f_prev = f
        if rel < tol:
            converged = True
            break
    return GeometryResult(x, f0, f_prev, it, converged, float(rel))
