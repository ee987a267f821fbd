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
from numba import njit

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


@njit(cache=True, nogil=True)
def _smoothed_length(x, u, v, delta):
    """sqrt(|x_u - x_v|^2 + delta^2)."""
    ell2 = 0.0
    for c in range(3):
        d = x[u, c] - x[v, c]
        ell2 += d * d
    return np.sqrt(ell2 + delta * delta)


@njit(cache=True, nogil=True)
def _mm_iteration(x, parent, w, fixed, order, delta, rank, k, D, N, a, b):
    """One majorisation-minimisation step in place; returns the smoothed f after it.

    ``order``: the non-root nodes, deepest level first. Upward elimination writes
    x_v = a_v x_parent(v) + b_v for free v; the downward sweep then sets the positions.
    f is summed over the nodes rank[0], rank[1], ... (the caller's numbering). k, D, N, a, b: work arrays.
    """
    n = len(parent)
    for v in range(n):
        k[v] = w[v] / _smoothed_length(x, v, parent[v], delta) if parent[v] >= 0 else 0.0
        a[v] = 0.0
        for c in range(3):
            N[v, c] = 0.0
            b[v, c] = 0.0
        if fixed[v]:
            D[v] = 1.0
            for c in range(3):
                b[v, c] = x[v, c]
        else:
            D[v] = k[v]
    for v in order:
        if not fixed[v]:
            a[v] = k[v] / D[v]
            for c in range(3):
                b[v, c] = N[v, c] / D[v]
        p = parent[v]
        D[p] += k[v] * (1.0 - a[v])
        for c in range(3):
            N[p, c] += k[v] * b[v, c]
    for i in range(len(order) - 1, -1, -1):
        v = order[i]
        if not fixed[v]:
            for c in range(3):
                x[v, c] = a[v] * x[parent[v], c] + b[v, c]
    f = 0.0
    for i in range(n):
        v = rank[i]
        if parent[v] >= 0:
            f += w[v] * _smoothed_length(x, v, parent[v], delta)
    return f


def optimize_geometry(x: np.ndarray, parent: np.ndarray, w: np.ndarray, fixed: np.ndarray,
                      tol: float = 1e-6, max_iter: int = 300, min_length: float = 1e-3,
                      lv: list[np.ndarray] | None = None) -> GeometryResult:
    """Optimal positions of the free nodes of a forest.

    x (n, 3) start positions; parent (n,) with -1 for roots; w (n,) weight of the segment
    ending in each node; fixed (n,) bool (roots and terminals). Stops when the relative
    decrease of the smoothed f over one iteration is below ``tol``.
    """
    lv = levels(parent) if lv is None else lv
    parent = np.asarray(parent, dtype=np.int64)
    w = np.asarray(w, dtype=float)
    fixed = np.asarray(fixed, bool) | (parent < 0)
    f0 = f_prev = weighted_length(x, parent, w, min_length)
    # the iterations run on the nodes numbered level by level (a level's parents are then the previous
    # level's nodes, in sequence); every sum runs in the same order as in the caller's numbering
    bfs = np.concatenate([np.asarray(nodes, dtype=np.int64) for nodes in lv])       # new number -> node
    rank = np.empty(len(parent), np.int64)
    rank[bfs] = np.arange(len(bfs))
    sizes = [len(nodes) for nodes in lv]
    ptr = np.cumsum([0] + sizes)
    order = np.concatenate([np.arange(ptr[k], ptr[k + 1]) for k in range(len(lv) - 1, 0, -1)] or
                           [np.zeros(0, np.int64)])
    xs = np.array(x, dtype=float)[bfs]
    ps = np.where(parent[bfs] >= 0, rank[np.maximum(parent[bfs], 0)], -1)
    ws, fs = w[bfs], fixed[bfs]
    n = len(parent)
    work = np.zeros(n), np.zeros(n), np.zeros((n, 3)), np.zeros(n), np.zeros((n, 3))
    rel, it, converged = np.inf, 0, False
    for it in range(1, max_iter + 1):
        f = _mm_iteration(xs, ps, ws, fs, order, float(min_length), rank, *work)
        rel = (f_prev - f) / max(abs(f_prev), 1e-300)
        f_prev = f
        if rel < tol:
            converged = True
            break
    x = xs[rank]
    return GeometryResult(x, f0, f_prev, it, converged, float(rel))
