"""Self-intersections of a triangulated surface: pairs of triangles that cross each other.

Two triangles in general position intersect exactly when an edge of one pierces the other
(the intersection segment ends on their edges). Candidate pairs come from a KD-tree over the
triangle centroids and an axis-aligned box test; triangles sharing a vertex are neighbours on
the surface and are not compared. Coplanar overlaps are not detected.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

#: relative tolerance on the barycentric and edge parameters (touching is not crossing)
EPS = 1e-9


def _edges_pierce(edge_from: np.ndarray, edge_to: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Does the segment edge_from -> edge_to (k, 3) cross the interior of triangle tri (k, 3, 3)?"""
    d = edge_to - edge_from
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    h = np.cross(d, e2)
    a = np.einsum("ij,ij->i", e1, h)
    scale = np.linalg.norm(d, axis=1) * np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    ok = np.abs(a) > EPS * scale                          # not parallel to the triangle's plane
    inv = np.where(ok, 1.0 / np.where(ok, a, 1.0), 0.0)
    s = edge_from - tri[:, 0]
    u = inv * np.einsum("ij,ij->i", s, h)
    q = np.cross(s, e1)
    v = inv * np.einsum("ij,ij->i", d, q)
    t = inv * np.einsum("ij,ij->i", e2, q)
    return ok & (u > EPS) & (v > EPS) & (u + v < 1 - EPS) & (t > EPS) & (t < 1 - EPS)


def first_intersecting_pair(points: np.ndarray, triangles: np.ndarray,
                            chunk: int = 200_000) -> tuple[int, int] | None:
    """The lowest (i, j), i < j, of two non-neighbouring triangles that cross each other, or None."""
    x = np.asarray(points, float)[np.asarray(triangles, np.int64)]
    centroid = x.mean(axis=1)
    reach = np.linalg.norm(x - centroid[:, None], axis=2).max(axis=1)
    # boxes of i and j can only overlap within reach_i + reach_j <= 2 max(reach_i, reach_j): every
    # candidate pair is found from its larger triangle
    hits = cKDTree(centroid).query_ball_point(centroid, 2.0 * reach)
    counts = np.fromiter((len(h) for h in hits), np.int64, len(hits))
    pairs = np.stack([np.repeat(np.arange(len(x)), counts), np.concatenate(hits).astype(np.int64)], axis=1)
    pairs = np.unique(np.sort(pairs[pairs[:, 0] != pairs[:, 1]], axis=1), axis=0)
    if len(pairs) == 0:
        return None
    lo, hi = x.min(axis=1), x.max(axis=1)
    tris = np.asarray(triangles, np.int64)
    for start in range(0, len(pairs), chunk):
        p = pairs[start:start + chunk]
        i, j = p[:, 0], p[:, 1]
        boxes = np.all((lo[i] <= hi[j]) & (lo[j] <= hi[i]), axis=1)
        shared = (tris[i][:, :, None] == tris[j][:, None, :]).any(axis=(1, 2))
        p = p[boxes & ~shared]
        if len(p) == 0:
            continue
        A, B = x[p[:, 0]], x[p[:, 1]]
        hit = np.zeros(len(p), bool)
        for k in range(3):
            hit |= _edges_pierce(A[:, k], A[:, (k + 1) % 3], B)
            hit |= _edges_pierce(B[:, k], B[:, (k + 1) % 3], A)
        if hit.any():
            i, j = p[np.argmax(hit)]
            return int(i), int(j)
    return None
