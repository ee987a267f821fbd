"""Closed triangulated surfaces: checks, and star-shaped surfaces of implicit shapes."""
from __future__ import annotations

from typing import Callable

import numpy as np


class SurfaceError(ValueError):
    """A surface that cannot bound a volume (open, non-manifold, degenerate)."""


def directed_edges(triangles: np.ndarray) -> np.ndarray:
    """The edges (3 m, 2) of m triangles as their triangles traverse them: all first edges, then second, third."""
    t = np.asarray(triangles)
    return np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])


def check_closed_manifold(points: np.ndarray, triangles: np.ndarray, name: str = "surface") -> None:
    """Raise SurfaceError unless the surface is closed and manifold (every edge in exactly two triangles)."""
    triangles = np.asarray(triangles, dtype=np.int64)
    if triangles.ndim != 2 or triangles.shape[1] != 3 or len(triangles) == 0:
        raise SurfaceError(f"{name}: needs triangles, got an array of shape {triangles.shape}")
    if np.any(triangles < 0) or np.any(triangles >= len(points)):
        raise SurfaceError(f"{name}: triangle node index out of range")
    x = np.asarray(points, dtype=float)[triangles]
    area2 = np.linalg.norm(np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), axis=1)
    if np.any(area2 <= 1e-14 * max(area2.max(), 1e-300)):
        raise SurfaceError(f"{name}: {int(np.sum(area2 <= 1e-14 * area2.max()))} degenerate triangles")
    directed = directed_edges(triangles)
    undirected = np.sort(directed, axis=1)
    _, counts = np.unique(undirected, axis=0, return_counts=True)
    if np.any(counts > 2):
        raise SurfaceError(f"{name}: non-manifold ({int(np.sum(counts > 2))} edges shared by more "
                           "than two triangles)")
    if np.any(counts == 1):
        raise SurfaceError(f"{name}: not closed ({int(np.sum(counts == 1))} boundary edges)")


def enclosed_volume(points: np.ndarray, triangles: np.ndarray) -> float:
    """Signed volume enclosed by a closed, consistently oriented surface (divergence theorem)."""
    x = np.asarray(points, dtype=float)[np.asarray(triangles)]
    return float(np.einsum("ij,ij->i", x[:, 0], np.cross(x[:, 1], x[:, 2])).sum() / 6.0)


def split_components(points: np.ndarray, triangles: np.ndarray) -> list[np.ndarray]:
    """Triangle index arrays of the connected pieces of a surface (triangles sharing a vertex), largest
    enclosed volume first."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    triangles = np.asarray(triangles, dtype=np.int64)
    m = len(triangles)
    rows = np.repeat(np.arange(m), 3)
    graph = coo_matrix((np.ones(3 * m), (rows, triangles.ravel())), shape=(m, len(points))).tocsr()
    n, label = connected_components(graph @ graph.T, directed=False)
    parts = [np.flatnonzero(label == k) for k in range(n)]
    return sorted(parts, key=lambda t: -abs(enclosed_volume(points, triangles[t])))


def icosphere(level: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit sphere triangulation by ``level`` midpoint subdivisions of the icosahedron (outward)."""
    t = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                  [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
                  [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
                  [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
                  [8, 6, 7], [9, 8, 1]])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for _ in range(level):
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(edges, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        mid = v[uniq].mean(axis=1)
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = len(v) + inv.reshape(3, -1).T  # midpoints of edges (01, 12, 20) per face
        v = np.concatenate([v, mid])
        a, b, c = f.T
        ab, bc, ca = m.T
        f = np.concatenate([np.stack([a, ab, ca], 1), np.stack([b, bc, ab], 1),
                            np.stack([c, ca, bc], 1), np.stack([ab, bc, ca], 1)])
    return v, f


def star_shaped_surface(sdf: Callable[[np.ndarray], np.ndarray], center: np.ndarray,
                        r_max: float, level: int = 5, samples: int = 400,
                        name: str = "shape") -> tuple[np.ndarray, np.ndarray]:
    """Triangulate the zero level set of ``sdf`` (negative inside) as seen from ``center``.

    Every ray from ``center`` must cross the level set exactly once within ``r_max``;
    otherwise SurfaceError. Returns (points, triangles), outward oriented.
    """
    dirs, tris = icosphere(level)
    center = np.asarray(center, float)
    r = np.linspace(0.0, r_max, samples)
    vals = sdf(center + dirs[:, None, :] * r[None, :, None])
    if np.any(vals[:, 0] >= 0):
        raise SurfaceError(f"{name}: the star center lies outside the shape")
    if np.any(vals[:, -1] <= 0):
        raise SurfaceError(f"{name}: the shape reaches beyond r_max = {r_max}")
    crossings = np.sum(np.diff(np.sign(vals), axis=1) != 0, axis=1)
    if np.any(crossings != 1):
        raise SurfaceError(f"{name}: not star-shaped from {center.tolist()} "
                           f"({int(np.sum(crossings != 1))} rays cross the surface more than once)")
    k = np.argmax(vals > 0, axis=1)
    lo, hi = r[k - 1], r[k]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        inside = sdf(center + dirs * mid[:, None]) < 0
        lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
    return center + dirs * (0.5 * (lo + hi))[:, None], tris
