"""Uniform grids over points (the midpoints of segment pieces): the broad phase of the intersection checks.

A grid's cells hold about one point each and are no smaller than ``min_cell`` (a piece length); the
points of a cell are contiguous (CSR by cell). Queries run in numba over the cells within a distance.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .forest import as_xyz


@dataclass(frozen=True)
class PieceGrid:
    """Points ``points[order]`` sorted by cell; cell c (x fastest) holds sorted points start[c]:start[c + 1]."""

    points: np.ndarray        # (n, 3), in the caller's order
    lo: np.ndarray            # (3,) lower corner
    cell: float
    dims: np.ndarray          # (3,) cells per axis
    start: np.ndarray         # (n_cells + 1,)
    order: np.ndarray         # sorted position -> caller's index
    sorted_points: np.ndarray

    @property
    def n(self) -> int:
        return len(self.points)


def build_grid(points: np.ndarray, min_cell: float) -> PieceGrid:
    """A grid over ``points`` (n, 3), n >= 1, with about one point per cell and cells of at least min_cell."""
    points = as_xyz(points, "grid points")
    lo = points.min(axis=0)
    extent = points.max(axis=0) - lo
    volume = float(np.prod(np.maximum(extent, min_cell)))
    cell = max(float(min_cell), (volume / len(points)) ** (1.0 / 3.0))
    dims = np.floor(extent / cell).astype(np.int64) + 1
    while np.prod(dims.astype(float)) > 4 * len(points) + 64:        # flat or stretched point sets
        cell *= 1.25
        dims = np.floor(extent / cell).astype(np.int64) + 1
    ijk = np.minimum(np.floor((points - lo) / cell).astype(np.int64), dims - 1)
    code = ijk[:, 0] + dims[0] * (ijk[:, 1] + dims[1] * ijk[:, 2])
    order = np.argsort(code, kind="stable")
    start = np.searchsorted(code[order], np.arange(int(np.prod(dims)) + 1)).astype(np.int64)
    return PieceGrid(points, lo, cell, dims, start, order.astype(np.int64), points[order])


def pairs_within(queries: np.ndarray, grid: PieceGrid, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j): queries[i] and grid.points[j] at most r apart, i ascending."""
    queries = as_xyz(queries, "query points")
    args = (queries, float(r), grid.lo, float(grid.cell), grid.dims, grid.start, grid.sorted_points)
    counts = np.zeros(len(queries), np.int64)
    _pairs(*args, counts, np.zeros(0, np.int64), False)
    offsets = np.concatenate([[0], np.cumsum(counts)])
    j = np.empty(int(offsets[-1]), np.int64)
    _pairs(*args, offsets, j, True)
    return np.repeat(np.arange(len(queries)), counts), grid.order[j]


@njit(cache=True, nogil=True)
def _pairs(queries, r, lo, cell, dims, start, pts, counts, out, fill):
    """Count the sorted points within r of each query into counts[i] (fill False), or write their indices
    to out from offset counts[i] on (fill True)."""
    r2 = r * r
    lower = np.empty(3, np.int64)
    upper = np.empty(3, np.int64)
    for i in range(len(queries)):
        q0, q1, q2 = queries[i, 0], queries[i, 1], queries[i, 2]
        for a in range(3):
            lower[a] = max(0, int(np.floor((queries[i, a] - r - lo[a]) / cell)))
            upper[a] = min(dims[a] - 1, int(np.floor((queries[i, a] + r - lo[a]) / cell)))
        m = counts[i] if fill else 0
        if lower[0] > upper[0]:        # beside the grid (in y and z the loops below are empty then)
            upper[2] = lower[2] - 1
        for kz in range(lower[2], upper[2] + 1):
            for ky in range(lower[1], upper[1] + 1):
                row = dims[0] * (ky + dims[1] * kz)
                for k in range(start[row + lower[0]], start[row + upper[0] + 1]):
                    d0, d1, d2 = pts[k, 0] - q0, pts[k, 1] - q1, pts[k, 2] - q2
                    if d0 * d0 + d1 * d1 + d2 * d2 <= r2:
                        if fill:
                            out[m] = k
                        m += 1
        if not fill:
            counts[i] = m
