"""Exact segment-segment distances between trees, with a KD-tree broad phase.

Two vessels a, b of different trees intersect when the distance between their axes is
at most r_a + r_b + epsilon (DESIGN.md, non-intersection).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


def segment_distance(p0, p1, q0, q1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance between segments p0-p1 and q0-q1 (arrays (m, 3)) and the closest parameters s, t.

    Closest points: p0 + s (p1 - p0) and q0 + t (q1 - q0), s, t in [0, 1]
    (Ericson, Real-Time Collision Detection, 5.1.9, vectorised).
    """
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    tiny = 1e-30
    denom = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > tiny * np.maximum(a * e, tiny), np.clip((b * f - c * e) / denom, 0, 1), 0.0)
        t = np.where(e > tiny, (b * s + f) / np.where(e > tiny, e, 1), 0.0)
        # clamp t and recompute s where needed
        s = np.where(t < 0, np.where(a > tiny, np.clip(-c / np.where(a > tiny, a, 1), 0, 1), 0.0), s)
        s = np.where(t > 1, np.where(a > tiny, np.clip((b - c) / np.where(a > tiny, a, 1), 0, 1), 0.0), s)
        # q degenerate to a point: t = 0, s from projecting q0 on p
        s = np.where(e <= tiny, np.where(a > tiny, np.clip(-c / np.where(a > tiny, a, 1), 0, 1), 0.0), s)
    t = np.clip(t, 0, 1)
    cp = p0 + s[:, None] * d1
    cq = q0 + t[:, None] * d2
    return np.linalg.norm(cp - cq, axis=1), s, t


@dataclass(frozen=True)
class Violations:
    """Pairs of segments (distal node indices) closer than r_a + r_b + epsilon."""

    a: np.ndarray
    b: np.ndarray
    distance: np.ndarray
    required: np.ndarray
    s: np.ndarray
    t: np.ndarray

    def __len__(self) -> int:
        return len(self.a)


def _pieces(x0, x1, h):
    """Split each segment into pieces no longer than h: (segment index, piece midpoints)."""
    ell = np.linalg.norm(x1 - x0, axis=1)
    m = np.maximum(1, np.ceil(ell / h).astype(np.int64))
    seg = np.repeat(np.arange(len(x0)), m)
    start = np.repeat(np.cumsum(m) - m, m)
    frac = (np.arange(len(seg)) - start + 0.5) / m[seg]
    return seg, x0[seg] + frac[:, None] * (x1 - x0)[seg]


def _radius_bins(r: np.ndarray) -> np.ndarray:
    """Bin index per radius: octaves of the largest radius (0: the largest octave)."""
    r_max = max(float(np.max(r)), 1e-300)
    return np.minimum(np.floor(np.log2(r_max / np.maximum(r, 1e-300 * r_max))), 12).astype(np.int64)


def candidate_pairs(x0, x1, radius, tree, epsilon) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (i, j), i < j, of segments of different trees that may be closer than r_i + r_j + eps.

    Segments are cut into pieces no longer than h; two pieces can only hold points closer
    than r_i + r_j + eps if their midpoints are within h + r_i + r_j + eps. Pieces are
    grouped by tree and radius octave so that the few thick vessels do not widen the
    search for the many thin ones.
    """
    ell = np.linalg.norm(x1 - x0, axis=1)
    h = max(float(np.median(ell)), 1e-9)
    piece_seg, mid = _pieces(x0, x1, h)
    piece_r = radius[piece_seg]
    piece_tree = tree[piece_seg]
    bins = _radius_bins(piece_r)
    groups = {}
    for key in set(zip(piece_tree.tolist(), bins.tolist())):
        idx = np.flatnonzero((piece_tree == key[0]) & (bins == key[1]))
        groups[key] = (idx, cKDTree(mid[idx]), float(piece_r[idx].max()))
    out_i, out_j = [], []
    keys = sorted(groups)
    for ka in keys:
        for kb in keys:
            if kb[0] <= ka[0]:
                continue
            ia, kda, ra = groups[ka]
            ib, kdb, rb = groups[kb]
            pairs = kda.sparse_distance_matrix(kdb, h + ra + rb + epsilon, output_type="ndarray")
            if len(pairs):
                out_i.append(piece_seg[ia[pairs["i"]]])
                out_j.append(piece_seg[ib[pairs["j"]]])
    if not out_i:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    si, sj = np.concatenate(out_i), np.concatenate(out_j)
    lo, hi = np.minimum(si, sj), np.maximum(si, sj)
    n = len(x0)
    uniq = np.unique(lo * n + hi)
    return uniq // n, uniq % n


def find_violations(x: np.ndarray, parent: np.ndarray, radius: np.ndarray, tree: np.ndarray,
                    epsilon: float, active: np.ndarray | None = None) -> Violations:
    """All pairs of segments of *different* trees with distance <= r_a + r_b + epsilon."""
    seg = np.flatnonzero((parent >= 0) & (True if active is None else active))
    empty = Violations(*(np.zeros(0, dtype=np.int64),) * 2, *(np.zeros(0),) * 4)
    if len(seg) == 0:
        return empty
    x0, x1 = x[parent[seg]], x[seg]
    sa, sb = candidate_pairs(x0, x1, radius[seg], tree[seg], epsilon)
    if len(sa) == 0:
        return empty
    d, s, t = segment_distance(x0[sa], x1[sa], x0[sb], x1[sb])
    req = radius[seg[sa]] + radius[seg[sb]] + epsilon
    bad = d <= req
    return Violations(seg[sa][bad], seg[sb][bad], d[bad], req[bad], s[bad], t[bad])


class SegmentIndex:
    """KD-tree over the pieces of a set of segments, for clearance queries of points."""

    def __init__(self, x0: np.ndarray, x1: np.ndarray, radius: np.ndarray):
        self.x0, self.x1, self.radius = x0, x1, radius
        ell = np.linalg.norm(x1 - x0, axis=1)
        self.h = max(float(np.median(ell)), 1e-9) if len(ell) else 1.0
        self.piece_seg, mid = _pieces(x0, x1, self.h)
        self.kd = cKDTree(mid) if len(mid) else None

    def clearance(self, points: np.ndarray, search: float) -> np.ndarray:
        """Per point: min over segments within ``search`` of (axis distance - radius); +inf if none."""
        out = np.full(len(points), np.inf)
        if self.kd is None or len(points) == 0:
            return out
        hits = self.kd.query_ball_point(points, search + self.h)
        rows = np.repeat(np.arange(len(points)), [len(hh) for hh in hits])
        if len(rows) == 0:
            return out
        segs = self.piece_seg[np.concatenate([np.asarray(hh, dtype=np.int64) for hh in hits])]
        n = len(self.x0)
        key = np.unique(rows * n + segs)
        rows, segs = key // n, key % n
        p = points[rows]
        d, _, _ = segment_distance(p, p, self.x0[segs], self.x1[segs])
        np.minimum.at(out, rows, d - self.radius[segs])
        return out
