"""Outlet flows spread over the mesh by Gaussians, normalised so that nothing is lost.

theta(x) = sum_u Q_u G_sigma(x - x_u) (paper, source term theta_in). Each Gaussian is
integrated over the cells within 4 sigma (degree-2 quadrature) and rescaled so that its
cell integrals sum to one over the *discrete* domain: sum_c source_c V_c = sum_u Q_u
exactly (docs/design.md, "Sources": we accept no mass error). An outlet whose Gaussian misses every
quadrature point (sigma far below the cell size) puts its flow into its nearest cell.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from ..mesh.domain import Mesh
from .averaging import Grid, within

#: degree-2 quadrature in barycentric coordinates (points, equal weights)
_A, _B = 0.5854101966249685, 0.1381966011250105
QUADRATURE = {
    2: np.array([[2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]]),
    3: np.array([[_A, _B, _B, _B], [_B, _A, _B, _B], [_B, _B, _A, _B], [_B, _B, _B, _A]]),
}


class Spread(NamedTuple):
    per_cell: np.ndarray       # (m, k) per-cell sums of value x weight
    displaced: np.ndarray      # (n,) share of each point's Gaussian that fell on cells not allowed


@njit(cache=True)
def _weight(p, quad, vol, c, inv_two_s2, dim):
    """G_sigma of point p averaged over cell c's quadrature points, times the cell's volume (unnormalised)."""
    s = 0.0
    for q in range(quad.shape[1]):
        r2 = 0.0
        for k in range(dim):
            e = quad[c, q, k] - p[k]
            r2 += e * e
        s += np.exp(-r2 * inv_two_s2)
    return s / quad.shape[1] * vol[c]


@njit(cache=True)
def _gaussian_sums(points, vals, quad, vol, ok, centroids, sigma, reach, origin, spacing, shape, bstart, items,
                   dim, whole, total, out):
    """Per point u: the Gaussian's weight on all cells (whole[u]) and on the allowed ones (total[u]) within
    ``reach``, and out[c] += vals[u] g_uc / total[u] over the allowed cells (nothing where total[u] = 0)."""
    inv_two_s2 = 0.5 / (sigma * sigma)
    near = np.empty(items.shape[0], dtype=np.int64)
    g = np.empty(items.shape[0])
    for u in range(points.shape[0]):
        p = points[u]
        n = within(p, centroids, reach, origin, spacing, shape, bstart, items, dim, near)
        for j in range(n):
            g[j] = _weight(p, quad, vol, near[j], inv_two_s2, dim)
            whole[u] += g[j]
            if ok[near[j]]:
                total[u] += g[j]
        if total[u] <= 0.0:
            continue
        for j in range(n):
            c = near[j]
            if ok[c]:
                for k in range(vals.shape[1]):
                    out[c, k] += vals[u, k] * (g[j] / total[u])


def spread(mesh: Mesh, points: np.ndarray, values: np.ndarray, sigma: float,
           allowed: np.ndarray | None = None) -> Spread:
    """Per-cell sums of values_u * w_uc, w_uc the normalised Gaussian weight of point u on cell c.

    The Gaussian of a point reaches the cells whose centroid lies within 4 sigma plus the largest
    centroid-to-vertex distance of the mesh. values (n,) or (n, k); for each point the weights sum
    to one over the cells, so per_cell.sum(axis=0) == values.sum(axis=0) to round-off. With
    ``allowed`` (bool per cell) only those cells receive weight: each Gaussian is renormalised over
    them, and a point whose Gaussian reaches none of them goes to its nearest allowed cell.
    Compiled, without (point, cell) arrays: memory grows with points + cells only.
    """
    if not sigma > 0:
        raise ValueError(f"homogenization.source_sigma must be > 0, got {sigma}")
    vals = np.asarray(values, float)
    vals = vals[:, None] if vals.ndim == 1 else vals
    d = mesh.dim
    centroids = mesh.centroids()
    ok = np.ones(len(centroids), bool) if allowed is None else np.asarray(allowed, bool)
    if not ok.any():
        raise ValueError("no cell may receive the outlets' flow")
    pts = np.ascontiguousarray(np.asarray(points, float)[:, :d])
    out = np.zeros((len(mesh.cells), vals.shape[1]))
    if len(pts) == 0:
        return Spread(out, np.zeros(0))
    quad = np.einsum("qv,cvk->cqk", QUADRATURE[d], mesh.points[mesh.cells])     # (cells, q, d)
    reach = 4.0 * sigma + float(np.max(np.linalg.norm(mesh.points[mesh.cells] - centroids[:, None], axis=2)))
    grid = Grid.build(centroids, pts, reach, d)
    whole, total = np.zeros(len(pts)), np.zeros(len(pts))
    _gaussian_sums(pts, np.ascontiguousarray(vals), quad, mesh.cell_volumes(), ok, np.ascontiguousarray(centroids),
                   float(sigma), reach, grid.origin, grid.spacing, grid.shape, grid.start, grid.items, d, whole,
                   total, out)
    hit = whole > 0
    displaced = np.zeros(len(pts))
    displaced[hit] = 1.0 - total[hit] / whole[hit]
    if not hit.all():                       # no cell within reach: the point's nearest cell decides
        displaced[~hit] = 1.0 - ok[cKDTree(centroids).query(pts[~hit])[1]]
    empty = np.flatnonzero(total <= 0)
    if len(empty):                          # sigma below the mesh resolution, or no allowed cell reached
        ok_cells = np.flatnonzero(ok)
        nearest = ok_cells[cKDTree(centroids[ok]).query(pts[empty])[1]]
        for k in range(vals.shape[1]):
            out[:, k] += np.bincount(nearest, weights=vals[empty, k], minlength=len(out))
    return Spread(out, displaced)
