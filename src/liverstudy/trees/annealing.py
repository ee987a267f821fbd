"""Topology search by segment swaps accepted by simulated annealing (paper, Algorithmic framework).

A swap exchanges the parents of two segments u, v of one tree (neither an ancestor of
the other); v is drawn among the spatial neighbours of u (KD-tree). With the node
positions fixed, the change of f = kappa Q_term^(2/3) sum_a n_a^(2/3) l_a (n_a terminals
below segment a) is local: the flows change only on the two paths from the old parents
up to their lowest common ancestor, and the lengths only of u and v. Metropolis
acceptance at temperature T, geometric cooling from t_start to t_end. Before a swap is
judged, the two old parents (now with new children) take a few Weiszfeld steps towards
their new local optimum, so that a swap is not rejected only because its branch
nodes sit where the old children wanted them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from ..mesh.cell_grid import CellGrid, segment_inside
from .piece_grid import build_grid


@dataclass(frozen=True)
class AnnealResult:
    position: np.ndarray
    parent: np.ndarray
    nterm: np.ndarray
    proposed: int
    valid: int
    accepted: int
    delta_f: float       # sum of accepted changes (at fixed geometry)


@njit(cache=True, nogil=True)
def _dist(x, a, b):
    s = 0.0
    for k in range(3):
        d = x[a, k] - x[b, k]
        s += d * d
    return np.sqrt(s)


@njit(cache=True, nogil=True)
def _relocate(x, b, parent, children, p23, iterations):
    """A few Weiszfeld steps for branch node b towards the weighted Fermat point of its neighbours."""
    for _ in range(iterations):
        sw = 0.0
        acc0 = 0.0
        acc1 = 0.0
        acc2 = 0.0
        for j in range(children.shape[1] + 1):
            if j == 0:
                nb = parent[b]
                wgt = p23[b]
            else:
                nb = children[b, j - 1]
                if nb < 0:
                    continue
                wgt = p23[nb]
            d = max(_dist(x, b, nb), 1e-9)
            c = wgt / d
            sw += c
            acc0 += c * x[nb, 0]
            acc1 += c * x[nb, 1]
            acc2 += c * x[nb, 2]
        x[b, 0] = acc0 / sw
        x[b, 1] = acc1 / sw
        x[b, 2] = acc2 / sw


@njit(cache=True, nogil=True)
def _cost(x, parent, p23, nodes, m):
    s = 0.0
    for i in range(m):
        w = nodes[i]
        s += p23[w] * _dist(x, w, parent[w])
    return s


@njit(cache=True, nogil=True)
def _replace_child(children, p, old, new):
    for j in range(children.shape[1]):
        if children[p, j] == old:
            children[p, j] = new
            return


@njit(cache=True, nogil=True)
def _swap(parent, children, nterm, p23, pow23, u, v, a, b, path1, n1, path2, n2, d):
    """u moves under b, v under a; terminal counts change by +d on path1 and -d on path2.

    (u, v, pu, pv, d) applies a swap, (u, v, pv, pu, -d) undoes it. pow23[k] = k^(2/3).
    """
    parent[u] = b
    parent[v] = a
    _replace_child(children, a, u, v)
    _replace_child(children, b, v, u)
    for i in range(n1):
        w = path1[i]
        nterm[w] += d
        p23[w] = pow23[nterm[w]]
    for i in range(n2):
        w = path2[i]
        nterm[w] -= d
        p23[w] = pow23[nterm[w]]


@njit(cache=True, nogil=True)
def _paths_to_lca(parent, mark, stamp, pu, pv, u, v, path1, path2):
    """The nodes from pu and from pv up to their lowest common ancestor (excluded): (n1, n2) in path1, path2.

    Both walks go up in turns and stop where one meets the other's marks (``stamp`` is new per call),
    so only the nodes below the ancestor are visited. (-1, -1) if v is above u or u above v: neither
    can be above the ancestor, which is pv or above, so each shows on its own side's walk.
    """
    side_a, side_b = 2 * stamp, 2 * stamp + 1
    a, b, n1, n2 = pu, pv, 0, 0
    while a >= 0 or b >= 0:
        if a >= 0:
            if mark[a] == side_b:          # a is the ancestor: the walk from pv may have gone past it
                for i in range(n2):
                    if path2[i] == a:
                        return n1, i
            if a == v:
                return -1, -1
            mark[a] = side_a
            path1[n1] = a
            n1 += 1
            a = parent[a]
        if b >= 0:
            if mark[b] == side_a:
                for i in range(n1):
                    if path1[i] == b:
                        return i, n2
            if b == u:
                return -1, -1
            mark[b] = side_b
            path2[n2] = b
            n2 += 1
            b = parent[b]
    return -1, -1


@njit(cache=True, nogil=True)
def _moved_segments_inside(g, x, parent, children, pu, pv):
    """After a swap: the segments that end in or leave pu and pv (u and v among them) are inside."""
    for b in (pu, pv):
        if parent[b] >= 0 and not segment_inside(g, x, parent[b], b):
            return False
        for j in range(children.shape[1]):
            c = children[b, j]
            if c >= 0 and not segment_inside(g, x, b, c):
                return False
    return True


@njit(cache=True, nogil=True)
def _anneal(x, parent, children, nterm, free, cand, scale, n_swaps, t_start, t_end, relocate, seed,
            g, check):
    np.random.seed(seed)
    n = parent.shape[0]
    k = cand.shape[1]
    mark = np.zeros(n, dtype=np.int64)
    seen = np.zeros(n, dtype=np.int64)
    stamp = 0
    pow23 = np.empty(nterm.max() + 1)
    for i in range(len(pow23)):
        pow23[i] = i ** (2.0 / 3.0)
    p23 = np.empty(n)
    for i in range(n):
        p23[i] = nterm[i] ** (2.0 / 3.0)
    path1 = np.empty(n, dtype=np.int64)
    path2 = np.empty(n, dtype=np.int64)
    aff = np.empty(2 * n + 8, dtype=np.int64)
    old_pu = np.empty(3)
    old_pv = np.empty(3)
    valid = 0
    accepted = 0
    total = 0.0
    ratio = t_end / t_start
    for it in range(n_swaps):
        T = t_start * ratio ** (it / max(n_swaps - 1, 1))
        u = np.random.randint(n)
        if parent[u] < 0:
            continue
        v = cand[u, np.random.randint(k)]
        if v == u or v < 0 or parent[v] < 0:
            continue
        pu = parent[u]
        pv = parent[v]
        if pu == pv:
            continue
        stamp += 1
        n1, n2 = _paths_to_lca(parent, mark, stamp, pu, pv, u, v, path1, path2)
        if n1 < 0:
            continue
        valid += 1
        # the segments whose flow or length can change
        m = 0
        for i in range(n1):
            aff[m] = path1[i]
            m += 1
        for i in range(n2):
            aff[m] = path2[i]
            m += 1
        aff[m] = u
        aff[m + 1] = v
        m += 2
        for b in (pu, pv):
            if parent[b] >= 0:
                aff[m] = b
                m += 1
            for j in range(children.shape[1]):
                c = children[b, j]
                if c >= 0:
                    aff[m] = c
                    m += 1
        mm = 0
        for i in range(m):      # de-duplicate
            w = aff[i]
            if seen[w] != stamp:
                seen[w] = stamp
                aff[mm] = w
                mm += 1
        f_old = _cost(x, parent, p23, aff, mm)
        # tentative swap
        d1 = nterm[v] - nterm[u]
        _swap(parent, children, nterm, p23, pow23, u, v, pu, pv, path1, n1, path2, n2, d1)
        for q in range(3):
            old_pu[q] = x[pu, q]
            old_pv[q] = x[pv, q]
        if relocate > 0:
            if free[pu]:
                _relocate(x, pu, parent, children, p23, relocate)
            if free[pv]:
                _relocate(x, pv, parent, children, p23, relocate)
        df = scale * (_cost(x, parent, p23, aff, mm) - f_old)
        accept = df < 0.0 or np.random.random() < np.exp(-df / T)
        if accept and (not check or _moved_segments_inside(g, x, parent, children, pu, pv)):
            accepted += 1
            total += df
            continue
        # revert
        for q in range(3):
            x[pu, q] = old_pu[q]
            x[pv, q] = old_pv[q]
        _swap(parent, children, nterm, p23, pow23, u, v, pv, pu, path1, n1, path2, n2, -d1)
    return valid, accepted, total


_NO_GRID = CellGrid((np.zeros(3), 1.0, np.zeros(3, np.int64), np.zeros(1, np.int64), np.zeros(0, np.int64),
                     np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(1, np.int64), np.zeros(0, np.int64),
                     np.zeros((0, 3, 3)), np.zeros(1, np.int8)), 1.0)


def children_table(parent: np.ndarray) -> np.ndarray:
    """(n, max_children) child indices in increasing order, -1 padded."""
    return _children_table(np.asarray(parent, np.int64))


@njit(cache=True, nogil=True)
def _children_table(parent):
    n = len(parent)
    count = np.zeros(n, np.int64)
    for v in range(n):
        if parent[v] >= 0:
            count[parent[v]] += 1
    width = max(count.max(), 1) if n else 1
    table = np.full((n, width), -1, dtype=np.int64)
    count[:] = 0
    for v in range(n):
        p = parent[v]
        if p >= 0:
            table[p, count[p]] = v
            count[p] += 1
    return table


def neighbour_candidates(x: np.ndarray, nodes: np.ndarray, k: int) -> np.ndarray:
    """(n, k) array: for each node of ``nodes`` its k nearest other nodes (-1 padding elsewhere)."""
    n = len(x)
    cand = np.full((n, k), -1, dtype=np.int64)
    kk = min(k + 1, len(nodes))
    if kk < 2:
        return cand
    pts = x[nodes]
    # queried in the order of a grid's cells (neighbours after each other: 2x faster), on all cores
    order = build_grid(pts, 1e-9 * max(float(np.ptp(pts)), 1.0)).order
    idx = np.empty((len(nodes), kk), np.int64)
    idx[order] = cKDTree(pts).query(pts[order], k=kk, workers=-1)[1]
    nb = nodes[idx[:, 1:]]
    cand[nodes, : nb.shape[1]] = nb
    if nb.shape[1] < k:
        cand[nodes, nb.shape[1]:] = nb[:, :1]
    return cand


def anneal(x: np.ndarray, parent: np.ndarray, nterm: np.ndarray, free: np.ndarray, scale: float,
           n_swaps: int, t_start: float, t_end: float, neighbours: int, seed: int,
           relocate: int = 2, grid: CellGrid | None = None) -> AnnealResult:
    """Run ``n_swaps`` proposals on copies of the tree; ``scale`` = kappa Q_term^(2/3).

    ``relocate`` Weiszfeld steps move the two affected branch nodes towards their new
    local optimum before the change of f is judged (0: positions fixed).
    Temperatures are in the units of f (power). With a ``grid``, a swap that takes one of the
    segments it moves outside the domain is rejected.
    """
    x = np.array(x, dtype=float, copy=True)
    parent = np.array(parent, dtype=np.int64, copy=True)
    nterm = np.array(nterm, dtype=np.int64, copy=True)
    movable = np.flatnonzero(parent >= 0)
    cand = neighbour_candidates(x, movable, neighbours)
    valid, accepted, total = _anneal(x, parent, children_table(parent), nterm,
                                     np.asarray(free, dtype=np.bool_), cand, float(scale),
                                     int(n_swaps), float(t_start), float(t_end), int(relocate),
                                     int(seed) % (2**32), (grid or _NO_GRID).arrays, grid is not None)
    return AnnealResult(x, parent, nterm, int(n_swaps), int(valid), int(accepted), float(total))
