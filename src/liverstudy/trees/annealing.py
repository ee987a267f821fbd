"""Topology search by segment swaps accepted by simulated annealing (paper, Algorithmic framework).

A swap exchanges the parents of two segments u, v of one tree (neither an ancestor of
the other); v is drawn among the spatial neighbours of u (KD-tree). With the node
positions fixed, the change of f = kappa Q_term^(2/3) sum_a n_a^(2/3) l_a (n_a terminals
below segment a) is local: the flows change only on the two paths from the old parents
up to their lowest common ancestor, and the lengths only of u and v. Metropolis
acceptance at temperature T, geometric cooling from t_start to t_end.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class AnnealResult:
    parent: np.ndarray
    nterm: np.ndarray
    proposed: int
    valid: int
    accepted: int
    delta_f: float       # sum of accepted changes (at fixed geometry)


@njit(cache=True)
def _dist(x, a, b):
    s = 0.0
    for k in range(3):
        d = x[a, k] - x[b, k]
        s += d * d
    return np.sqrt(s)


@njit(cache=True)
def _anneal(x, parent, nterm, cand, scale, n_swaps, t_start, t_end, seed):
    np.random.seed(seed)
    n = parent.shape[0]
    k = cand.shape[1]
    mark = np.zeros(n, dtype=np.int64)
    stamp = 0
    p23 = np.empty(n)
    for i in range(n):
        p23[i] = nterm[i] ** (2.0 / 3.0)
    path1 = np.empty(n, dtype=np.int64)
    path2 = np.empty(n, dtype=np.int64)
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
        # mark pu and its ancestors; v among them means v is an ancestor of u
        stamp += 1
        w = pu
        bad = False
        n1 = 0
        while w >= 0:
            if w == v:
                bad = True
                break
            mark[w] = stamp
            path1[n1] = w
            n1 += 1
            w = parent[w]
        if bad:
            continue
        # walk up from pv to the lowest common ancestor; meeting u means u is above v
        w = pv
        n2 = 0
        while mark[w] != stamp:
            if w == u:
                bad = True
                break
            path2[n2] = w
            n2 += 1
            w = parent[w]
        if bad:
            continue
        lca = w
        valid += 1
        nu = nterm[u]
        nv = nterm[v]
        d1 = nv - nu
        df = 0.0
        for i in range(n1):
            w = path1[i]
            if w == lca:
                n1 = i
                break
            df += _dist(x, w, parent[w]) * ((nterm[w] + d1) ** (2.0 / 3.0) - p23[w])
        for i in range(n2):
            w = path2[i]
            df += _dist(x, w, parent[w]) * ((nterm[w] - d1) ** (2.0 / 3.0) - p23[w])
        df += p23[u] * (_dist(x, u, pv) - _dist(x, u, pu))
        df += p23[v] * (_dist(x, v, pu) - _dist(x, v, pv))
        df *= scale
        if df < 0.0 or np.random.random() < np.exp(-df / T):
            accepted += 1
            total += df
            parent[u] = pv
            parent[v] = pu
            for i in range(n1):
                w = path1[i]
                nterm[w] += d1
                p23[w] = nterm[w] ** (2.0 / 3.0)
            for i in range(n2):
                w = path2[i]
                nterm[w] -= d1
                p23[w] = nterm[w] ** (2.0 / 3.0)
    return valid, accepted, total


def neighbour_candidates(x: np.ndarray, nodes: np.ndarray, k: int) -> np.ndarray:
    """(n, k) array: for each node of ``nodes`` its k nearest other nodes (-1 padding elsewhere)."""
    n = len(x)
    cand = np.full((n, k), -1, dtype=np.int64)
    kk = min(k + 1, len(nodes))
    if kk < 2:
        return cand
    _, idx = cKDTree(x[nodes]).query(x[nodes], k=kk)
    nb = nodes[idx[:, 1:]]
    cand[nodes, : nb.shape[1]] = nb
    if nb.shape[1] < k:
        cand[nodes, nb.shape[1]:] = nb[:, :1]
    return cand


def anneal(x: np.ndarray, parent: np.ndarray, nterm: np.ndarray, scale: float, n_swaps: int,
           t_start: float, t_end: float, neighbours: int, seed: int) -> AnnealResult:
    """Run ``n_swaps`` proposals on a copy of the topology; ``scale`` = kappa Q_term^(2/3).

    Temperatures are in the units of f (power).
    """
    parent = np.array(parent, dtype=np.int64, copy=True)
    nterm = np.array(nterm, dtype=np.int64, copy=True)
    movable = np.flatnonzero(parent >= 0)
    cand = neighbour_candidates(np.ascontiguousarray(x, dtype=float), movable, neighbours)
    valid, accepted, total = _anneal(np.ascontiguousarray(x, dtype=float), parent, nterm, cand,
                                     float(scale), int(n_swaps), float(t_start), float(t_end),
                                     int(seed) % (2**32))
    return AnnealResult(parent, nterm, int(n_swaps), int(valid), int(accepted), float(total))
