"""Outlet flows spread over the mesh by Gaussians, normalised so that nothing is lost.

theta(x) = sum_u Q_u G_sigma(x - x_u) (paper, source term theta_in). Each Gaussian is
integrated over the cells within 4 sigma (degree-2 quadrature) and rescaled so that its
cell integrals sum to one over the *discrete* domain: sum_c source_c V_c = sum_u Q_u
exactly (DESIGN.md: we accept no mass error). An outlet whose Gaussian misses every
quadrature point (sigma far below the cell size) puts its flow into its nearest cell.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..mesh.domain import Mesh

#: degree-2 quadrature in barycentric coordinates (points, equal weights)
_A, _B = 0.5854101966249685, 0.1381966011250105
QUADRATURE = {
    2: np.array([[2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]]),
    3: np.array([[_A, _B, _B, _B], [_B, _A, _B, _B], [_B, _B, _A, _B], [_B, _B, _B, _A]]),
}


def spread_weights(mesh: Mesh, points: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised cell weights of a Gaussian at each point: (point index, cell index, weight).

    For each point the weights sum to one.
    """
    if not sigma > 0:
        raise ValueError(f"homogenization.source_sigma must be > 0, got {sigma}")
    d = mesh.dim
    centroids = mesh.centroids()
    kd = cKDTree(centroids)
    pts = np.asarray(points, float)[:, :d]
    reach = 4.0 * sigma + float(np.max(np.linalg.norm(mesh.points[mesh.cells] - centroids[:, None], axis=2)))
    hits = kd.query_ball_point(pts, reach)
    rows = np.repeat(np.arange(len(pts)), [len(h) for h in hits])
    cells = np.concatenate([np.asarray(h, dtype=np.int64) for h in hits]) if len(rows) else np.zeros(0, np.int64)
    qp = np.einsum("qv,cvk->cqk", QUADRATURE[d], mesh.points[mesh.cells[cells]])      # (pairs, q, d)
    r2 = np.sum((qp - pts[rows][:, None, :]) ** 2, axis=2)
    g = np.exp(-0.5 * r2 / sigma**2).mean(axis=1) * mesh.cell_volumes()[cells]
    total = np.bincount(rows, weights=g, minlength=len(pts))
    empty = np.flatnonzero(total <= 0)
    if len(empty):                              # sigma below the mesh resolution
        _, nearest = kd.query(pts[empty])
        rows = np.concatenate([rows, empty])
        cells = np.concatenate([cells, nearest])
        g = np.concatenate([g, np.ones(len(empty))])
        total[empty] = 1.0
    return rows, cells, g / total[rows]


def spread(mesh: Mesh, points: np.ndarray, flows: np.ndarray, sigma: float) -> np.ndarray:
    """Cell mean of sum_u Q_u G(x - x_u) [s^-1]; sum_c result_c V_c == sum_u Q_u to round-off."""
    rows, cells, w = spread_weights(mesh, points, sigma)
    per_cell = np.bincount(cells, weights=np.asarray(flows, float)[rows] * w, minlength=len(mesh.cells))
    return per_cell / mesh.cell_volumes()
