"""Final hydraulics of a tree with fixed geometry (docs/design.md, "Final hydraulics").

Flows: every active terminal draws Q_perf / N_active; Kirchhoff sums them up the tree.
Radii: Murray's r_p^3 = sum r_c^3 at every branching and the same pressure drop
|Delta p| from the root to every terminal, by the classic subtree-resistance rule
(CCO): with the reduced resistance R*_v = 8 eta l_v / pi + (sum_c beta_c^4 / R*_c)^-1 of
the subtree below segment v (resistance = R*_v / r_v^4), siblings split so that each
sees the same pressure drop, r_c ~ (Q_c R*_c)^(1/4), and beta_c = r_c / r_v follows
from Murray's law. Pressures: Poiseuille, Delta p_a = 8 eta l_a Q_a / (pi r_a^4),
decreasing from the root of a supplying tree and increasing from the root of a
draining tree towards its terminals.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .forest import as_xyz, levels


@dataclass(frozen=True)
class Hydraulics:
    flow: np.ndarray       # (n,) mm^3/s per segment (distal node), NaN on roots, 0 if inactive
    radius: np.ndarray     # (n,) mm, NaN on roots
    pressure: np.ndarray   # (n,) kg mm^-1 s^-2


def solve_hydraulics(x: np.ndarray, parent: np.ndarray, terminal_flow: np.ndarray, eta: float,
                     root_pressure: float, pressure_drop: float, kind: str,
                     lv: list[np.ndarray] | None = None) -> Hydraulics:
    """Flows, radii and pressures of one tree (or several with the same parameters).

    terminal_flow (n,): the flow drawn at each terminal (0 elsewhere, and on inactive
    terminals); segments without flow get radius 0 and the pressure of their parent.
    """
    return _solve(x, parent, terminal_flow, eta, np.zeros(len(parent), np.int64), np.array([float(root_pressure)]),
                  np.array([float(pressure_drop)]), np.array([_sign(kind)]), lv)


def _sign(kind: str) -> float:
    """Pressure falls from the root of a supplying tree and rises from the root of a draining one."""
    if kind not in ("supply", "drain"):
        raise ValueError(f"unknown tree kind {kind!r}")
    return -1.0 if kind == "supply" else 1.0


def _solve(x, parent, terminal_flow, eta, tree, root_pressure, pressure_drop, sign, lv) -> Hydraulics:
    """:func:`solve_hydraulics` with the root pressure, pressure drop and sign of each node's tree (arrays
    over the trees, ``tree`` (n,) the node's tree)."""
    n = len(parent)
    parent = np.asarray(parent, np.int64)
    if lv is None:
        order, ptr = _level_order(parent)
        if ptr[-1] != n:
            raise ValueError(f"{n - ptr[-1]} nodes are not connected to a root (cycle?)")
    else:
        order = np.concatenate(lv).astype(np.int64) if lv else np.zeros(0, np.int64)
        ptr = np.concatenate([[0], np.cumsum([len(nodes) for nodes in lv])]).astype(np.int64)
    # the kernel runs in level order (node order[j] at j), so that it reads its arrays in sequence;
    # nodes left out of the levels keep their terminal flow, radius 0 and pressure 0
    terminal_flow = np.asarray(terminal_flow, float)
    tree = np.asarray(tree, np.int64)
    if n and (tree.min() < 0 or tree.max() >= len(root_pressure)):       # the kernel has no bounds checks
        raise ValueError(f"tree index outside 0..{len(root_pressure) - 1}")
    inputs = _in_level_order(order, parent, as_xyz(x), tree, terminal_flow,
                             np.asarray(root_pressure, float), np.asarray(pressure_drop, float),
                             np.asarray(sign, float))
    Q, r, p = _hydraulics_kernel(ptr, *inputs[:3], 8.0 * eta / math.pi, *inputs[3:])
    flow, radius, pressure = _from_level_order(order, parent, terminal_flow, Q, r, p)
    return Hydraulics(flow=flow, radius=radius, pressure=pressure)


@njit(cache=True, nogil=True)
def _in_level_order(order, parent, x, tree, terminal_flow, root_pressure, pressure_drop, sign):
    """Per position j of the level order: the position of node order[j]'s parent (-1: a root), the length
    of its segment (0 on roots), its terminal flow, and its tree's root pressure, pressure drop and sign."""
    n = len(parent)
    m = len(order)
    at = np.full(n, -1, np.int64)
    for j in range(m):
        at[order[j]] = j
    up = np.full(m, -1, np.int64)
    ell = np.zeros(m)
    q, rp, dp, sg = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    for j in range(m):
        v = order[j]
        p = parent[v]
        if p >= 0:
            up[j] = at[p]
            d0, d1, d2 = x[v, 0] - x[p, 0], x[v, 1] - x[p, 1], x[v, 2] - x[p, 2]
            ell[j] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        t = tree[v]
        q[j], rp[j], dp[j], sg[j] = terminal_flow[v], root_pressure[t], pressure_drop[t], sign[t]
    return up, ell, q, rp, dp, sg


@njit(cache=True, nogil=True)
def _from_level_order(order, parent, terminal_flow, Q, r, p):
    """Flow, radius and pressure per node from the level order; NaN flow and radius on roots."""
    n = len(parent)
    flow, radius, pressure = terminal_flow.copy(), np.zeros(n), np.zeros(n)
    for j in range(len(order)):
        v = order[j]
        flow[v], radius[v], pressure[v] = Q[j], r[j], p[j]
    for v in range(n):
        if parent[v] < 0:
            flow[v], radius[v] = np.nan, np.nan
    return flow, radius, pressure


@njit(cache=True, nogil=True)
def _level_order(parent):
    """The nodes level by level as :func:`levels` orders them (roots ascending, then the children of each
    level's nodes in turn, in increasing index order) and the level offsets ptr (ptr[-1] < n: some node
    is not connected to a root)."""
    n = len(parent)
    start = np.zeros(n + 1, np.int64)
    for v in range(n):
        if parent[v] >= 0:
            start[parent[v] + 1] += 1
    for v in range(n):
        start[v + 1] += start[v]
    kids = np.empty(start[n], np.int64)
    fill = start[:n].copy()
    for v in range(n):
        if parent[v] >= 0:
            kids[fill[parent[v]]] = v
            fill[parent[v]] += 1
    order = np.empty(n, np.int64)
    m = 0
    for v in range(n):
        if parent[v] < 0:
            order[m] = v
            m += 1
    ptr = np.empty(n + 2, np.int64)
    ptr[0], k, lo = 0, 0, 0
    while m > lo:
        k += 1
        ptr[k] = m
        hi = m
        for j in range(lo, hi):
            v = order[j]
            for c in range(start[v], start[v + 1]):
                order[m] = kids[c]
                m += 1
        lo = hi
    return order, ptr[:k + 1].copy()


@njit(cache=True, nogil=True)
def _hydraulics_kernel(ptr, parent, ell, terminal_flow, c, root_pressure, pressure_drop, sign):
    """Flows (Kirchhoff), radii (equal Delta p, Murray) and pressures (Poiseuille), level by level.

    Nodes are numbered level by level (roots first): level k is ptr[k]:ptr[k + 1]; per level the
    sums over children run in that order.
    """
    n = len(parent)
    Q = terminal_flow.copy()
    Rs = np.zeros(n)       # reduced resistance of the subtree below each segment
    s = np.zeros(n)        # (Q R*)^(1/4)
    S3 = np.zeros(n)       # sum over children of s^3
    G = np.zeros(n)        # sum over children of beta^4 / R*
    beta = np.ones(n)
    n_levels = len(ptr) - 1
    for k in range(n_levels - 1, 0, -1):             # deepest level first, roots excluded
        for v in range(ptr[k], ptr[k + 1]):
            Q[parent[v]] += Q[v]
    for k in range(n_levels - 1, 0, -1):
        for v in range(ptr[k], ptr[k + 1]):
            Rs[v] = c * ell[v] + (1.0 / G[v] if G[v] > 0 else 0.0)
            s[v] = np.sqrt(np.sqrt(Q[v] * Rs[v]))
            S3[parent[v]] += s[v] ** 3.0
        for v in range(ptr[k], ptr[k + 1]):
            denom = np.cbrt(S3[parent[v]])
            beta[v] = s[v] / denom if denom > 0 else 0.0
            G[parent[v]] += beta[v] ** 4.0 / Rs[v] if Rs[v] > 0 else 0.0
    r = np.zeros(n)
    pressure = np.zeros(n)
    n_roots = ptr[1] if n_levels > 0 else n
    pressure[:n_roots] = root_pressure[:n_roots]
    for v in range(n_roots, n):
        p = parent[v]
        if parent[p] < 0:
            r[v] = np.sqrt(np.sqrt(Q[v] * Rs[v] / pressure_drop[v]))
        else:
            r[v] = beta[v] * r[p]
        dp = c * ell[v] * Q[v] / r[v] ** 4.0 if r[v] > 0 else 0.0
        pressure[v] = pressure[p] + sign[v] * dp
    return Q, r, pressure


def check_hydraulics(x, parent, h: Hydraulics, eta: float) -> dict:
    """Residuals of Kirchhoff, Poiseuille and Murray (relative), for tests and file attributes."""
    seg = np.flatnonzero(parent >= 0)
    n = len(parent)
    inflow = np.zeros(n)
    np.add.at(inflow, parent[seg], h.flow[seg])
    nchild = np.bincount(parent[seg], minlength=n)
    inner = seg[nchild[seg] > 0]
    kirchhoff = np.abs(inflow[inner] - h.flow[inner]) / np.maximum(h.flow[inner], 1e-300)
    ell = np.linalg.norm(x[seg] - x[parent[seg]], axis=1)
    live = h.radius[seg] > 0
    dp = np.abs(h.pressure[seg] - h.pressure[parent[seg]])[live]
    pois = 8 * eta * ell[live] * h.flow[seg][live] / (math.pi * h.radius[seg][live] ** 4)
    r3 = np.zeros(n)
    np.add.at(r3, parent[seg], h.radius[seg] ** 3)
    branching = inner[nchild[inner] > 1]
    murray = np.abs(r3[branching] - h.radius[branching] ** 3) / h.radius[branching] ** 3
    return {
        "kirchhoff_max_rel": float(kirchhoff.max(initial=0.0)),
        "poiseuille_max_rel": float((np.abs(dp - pois) / np.maximum(pois, 1e-300)).max(initial=0.0)),
        "murray_max_rel": float(murray.max(initial=0.0)),
    }


def forest_hydraulics(x, parent, tree, infos, eta: float, active=None, terminals=None):
    """Flows, radii, pressures of all trees (each tree's terminals share its Q_perf equally).

    terminals: the nodes that draw flow (bool mask); by default every active leaf. A resected forest
    passes its flowing leaves, so that sealed ends stay without flow.
    """
    n = len(parent)
    active = np.ones(n, bool) if active is None else np.asarray(active, bool)
    leaf = (np.bincount(parent[parent >= 0], minlength=n) == 0) & (parent >= 0) & active
    if terminals is not None:
        leaf &= np.asarray(terminals, bool)
    per_tree = np.bincount(tree[leaf], minlength=len(infos))
    q_tree = np.array([info.flow / max(int(k), 1) for info, k in zip(infos, per_tree)], float)
    qt = np.where(leaf, q_tree[tree], 0.0)
    h = _solve(x, parent, qt, eta, tree, np.array([t.root_pressure for t in infos], float),
               np.array([t.pressure_drop for t in infos], float), np.array([_sign(t.kind) for t in infos]), None)
    return h.flow, h.radius, h.pressure


def fixed_radius_pressures(x, parent, flow, radius, tree, infos, eta: float) -> np.ndarray:
    """Node pressures from Poiseuille with given flows and radii, from each tree's root pressure.

    Used after a resection, when the vessels keep their radii and only the flows change.
    Segments without flow (sealed or orphaned) take their parent's pressure.
    """
    n = len(parent)
    pressure = np.zeros(n)
    sign = np.array([_sign(t.kind) for t in infos])[tree]
    pressure[parent < 0] = np.array([infos[t].root_pressure for t in tree[parent < 0]])
    c = 8.0 * eta / math.pi
    for nodes in levels(parent)[1:]:
        p = parent[nodes]
        ell = np.linalg.norm(x[nodes] - x[p], axis=1)
        q = np.nan_to_num(flow[nodes])
        with np.errstate(divide="ignore", invalid="ignore"):
            dp = np.where((q > 0) & (radius[nodes] > 0), c * ell * q / radius[nodes] ** 4, 0.0)
        pressure[nodes] = pressure[p] + sign[nodes] * dp
    return pressure
