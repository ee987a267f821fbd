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
from scipy.spatial import cKDTree

from ..mesh.domain import Mesh

#: degree-2 quadrature in barycentric coordinates (points, equal weights)
_A, _B = 0.5854101966249685, 0.1381966011250105
QUADRATURE = {
    2: np.array([[2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]]),
    3: np.array([[_A, _B, _B, _B], [_B, _A, _B, _B], [_B, _B, _A, _B], [_B, _B, _B, _A]]),
}


class Spread(NamedTuple):
    per_cell: np.ndarray       # (m, k) per-cell sums of value x weight
    displaced: np.ndarray      # (n,) share of each point's Gaussian that fell on cells not allowed


def spread(mesh: Mesh, points: np.ndarray, values: np.ndarray, sigma: float,
           allowed: np.ndarray | None = None, max_pairs: int = 2_000_000) -> Spread:
    """Per-cell sums of values_u * w_uc, w_uc the normalised Gaussian weight of point u on cell c.

    values (n,) or (n, k); for each point the weights sum to one over the cells, so
    per_cell.sum(axis=0) == values.sum(axis=0) to round-off. With ``allowed`` (bool per cell)
    only those cells receive weight: each Gaussian is renormalised over them, and a point
    whose Gaussian reaches none of them goes to its nearest allowed cell. Points are processed
    in chunks of at most ``max_pairs`` (point, cell) pairs, so memory stays bounded.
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
    kd = cKDTree(centroids)
    kd_ok = kd if ok.all() else cKDTree(centroids[ok])
    ok_cells = np.flatnonzero(ok)
    pts = np.asarray(points, float)[:, :d]
    vol = mesh.cell_volumes()
    reach = 4.0 * sigma + float(np.max(np.linalg.norm(mesh.points[mesh.cells] - centroids[:, None], axis=2)))
    out = np.zeros((len(mesh.cells), vals.shape[1]))
    displaced = np.zeros(len(pts))
    probe = pts[np.linspace(0, len(pts) - 1, min(len(pts), 32)).astype(int)] if len(pts) else pts
    per_point = max([1] + [len(h) for h in kd.query_ball_point(probe, reach)])
    chunk = max(1, max_pairs // per_point)
    for lo in range(0, len(pts), chunk):
        p = pts[lo:lo + chunk]
        hits = kd.query_ball_point(p, reach)
        rows = np.repeat(np.arange(len(p)), [len(h) for h in hits])
        cells = np.concatenate([np.asarray(h, dtype=np.int64) for h in hits]) if len(rows) else \
            np.zeros(0, np.int64)
        qp = np.einsum("qv,cvk->cqk", QUADRATURE[d], mesh.points[mesh.cells[cells]])
        r2 = np.sum((qp - p[rows][:, None, :]) ** 2, axis=2)
        g = np.exp(-0.5 * r2 / sigma**2).mean(axis=1) * vol[cells]
        whole = np.bincount(rows, weights=g, minlength=len(p))
        g = np.where(ok[cells], g, 0.0)
        total = np.bincount(rows, weights=g, minlength=len(p))
        with np.errstate(invalid="ignore", divide="ignore"):
            displaced[lo:lo + chunk] = np.where(whole > 0, 1.0 - total / whole, 1.0 - ok[kd.query(p)[1]])
        empty = np.flatnonzero(total <= 0)
        if len(empty):                          # sigma below the mesh resolution, or no allowed cell reached
            nearest = ok_cells[kd_ok.query(p[empty])[1]]
            rows = np.concatenate([rows, empty])
            cells = np.concatenate([cells, nearest])
            g = np.concatenate([g, np.ones(len(empty))])
            total[empty] = 1.0
        w = g / total[rows]
        for k in range(vals.shape[1]):
            out[:, k] += np.bincount(cells, weights=vals[lo:lo + chunk][rows, k] * w, minlength=len(out))
    return Spread(out, displaced)
