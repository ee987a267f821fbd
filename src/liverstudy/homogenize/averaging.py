"""Averaging-volume sums over vessel segments and points, with exact clipping to the AV.

For every AV centre c (a cell centroid) and every segment p0 -> p1 we need the part of the
segment inside the AV: the parameter interval [t0, t1] of p0 + t (p1 - p0) within the ball
|x - c| <= R (3D), or within the disk of radius R in the plane (2D: the AV is a disk
times unit thickness, so only in-plane distances count). The permeability sum of the
paper's eq. for K_IJ then is

    sum_a r_a^4 dx_I dx_J / l  with dx = (t1 - t0) d_a (in-plane part in 2D), l = (t1 - t0) |d_a|,

and a volume-weighted average uses the clipped volume pi r^2 (t1 - t0) |d_a|. Both are
linear in t1 - t0, so cutting a segment into pieces and clipping each piece gives the
same sums. Pieces (no longer than R / 4) are binned by midpoint on a grid of spacing
R / 4 (coarser where the pieces are too sparse to fill such bins) with precomputed per-bin
sums: a bin wholly inside an AV adds its sums at once, only the bins cut by the AV's
boundary clip their pieces. Points are binned on a grid of
spacing R (3^d neighbouring bins per centre). Memory grows with cells + segments, never
their product.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

BIN_OCCUPANCY = 4.0      # least mean number of pieces per bin of segment_sums' grid (measured best: 2-8)


def clip_interval(p0: np.ndarray, p1: np.ndarray, center: np.ndarray, R: float) -> tuple[np.ndarray, np.ndarray]:
    """Parameter interval [t0, t1] of segments p0 -> p1 inside the ball |x - center| <= R.

    Arrays (k, d); returns t0, t1 with t1 <= t0 where the segment misses the ball.
    """
    d = p1 - p0
    f = p0 - center
    a = np.einsum("ij,ij->i", d, d)
    b = np.einsum("ij,ij->i", d, f)
    c = np.einsum("ij,ij->i", f, f) - R * R
    disc = b * b - a * c
    ok = (disc > 0) & (a > 0)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = np.where(ok, np.clip((-b - sq) / np.where(a > 0, a, 1.0), 0.0, 1.0), 1.0)
        t1 = np.where(ok, np.clip((-b + sq) / np.where(a > 0, a, 1.0), 0.0, 1.0), 0.0)
    return t0, t1


@dataclass(frozen=True)
class Grid:
    """Items (by position) binned on a uniform grid; 3D layout, a single z layer in 2D."""

    origin: np.ndarray      # (3,)
    spacing: float
    shape: np.ndarray       # (3,) int64
    start: np.ndarray       # (n_bins + 1,) CSR offsets
    items: np.ndarray       # item indices sorted by bin

    @classmethod
    def build(cls, positions: np.ndarray, centers: np.ndarray, spacing: float, dim: int) -> "Grid":
        pos = np.asarray(positions, float)[:, :dim]
        cen = np.asarray(centers, float)[:, :dim]
        lo = np.minimum(pos.min(axis=0), cen.min(axis=0)) - spacing
        hi = np.maximum(pos.max(axis=0), cen.max(axis=0)) + spacing
        shape = np.ones(3, dtype=np.int64)
        shape[:dim] = np.ceil((hi - lo) / spacing).astype(np.int64) + 1
        origin = np.zeros(3)
        origin[:dim] = lo
        idx = np.zeros((len(pos), 3), dtype=np.int64)
        idx[:, :dim] = np.floor((pos - lo) / spacing).astype(np.int64)
        flat = (idx[:, 0] * shape[1] + idx[:, 1]) * shape[2] + idx[:, 2]
        counts = np.bincount(flat, minlength=int(np.prod(shape)))
        return cls(origin, float(spacing), shape, np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
                   np.argsort(flat, kind="stable").astype(np.int64))


@njit(cache=True)
def _candidates(c, origin, spacing, shape, bstart, items, dim, out):
    """Items of the (up to 27) bins around the bin of point c, written to out; returns how many."""
    base = np.zeros(3, dtype=np.int64)
    for k in range(dim):
        base[k] = int(np.floor((c[k] - origin[k]) / spacing))
    n = 0
    for ix in range(base[0] - 1, base[0] + 2):
        if ix < 0 or ix >= shape[0]:
            continue
        for iy in range(base[1] - 1, base[1] + 2):
            if iy < 0 or iy >= shape[1]:
                continue
            lo = base[2] - 1 if dim == 3 else 0
            hi = base[2] + 2 if dim == 3 else 1
            for iz in range(lo, hi):
                if iz < 0 or iz >= shape[2]:
                    continue
                b = (ix * shape[1] + iy) * shape[2] + iz
                for r in range(bstart[b], bstart[b + 1]):
                    out[n] = items[r]
                    n += 1
    return n


@njit(cache=True)
def within(c, points, R, origin, spacing, shape, bstart, items, dim, out):
    """The binned points (bin spacing >= R) within distance R of c, in bin order, written to out; how many."""
    n = 0
    for q in range(_candidates(c, origin, spacing, shape, bstart, items, dim, out)):
        j = out[q]
        d2 = 0.0
        for k in range(dim):
            e = points[j, k] - c[k]
            d2 += e * e
        if d2 <= R * R:
            out[n] = j
            n += 1
    return n


@njit(cache=True)
def _clip(p0, d, c, R, dim):
    a = 0.0
    b = 0.0
    cc = 0.0
    for k in range(dim):
        f = p0[k] - c[k]
        a += d[k] * d[k]
        b += d[k] * f
        cc += f * f
    cc -= R * R
    disc = b * b - a * cc
    if disc <= 0.0 or a <= 0.0:
        return 0.0
    sq = np.sqrt(disc)
    t0 = min(max((-b - sq) / a, 0.0), 1.0)
    t1 = min(max((-b + sq) / a, 0.0), 1.0)
    return max(t1 - t0, 0.0)


@njit(cache=True)
def _bin_box_distances(c, origin, spacing, ix, iy, iz, dim, pad):
    """(min, max) distance from c to the box of bin (ix, iy, iz) grown by pad."""
    lo2 = 0.0
    hi2 = 0.0
    idx = (ix, iy, iz)
    for k in range(dim):
        a = origin[k] + idx[k] * spacing - pad
        b = a + spacing + 2.0 * pad
        near = max(a - c[k], 0.0, c[k] - b)
        far = max(abs(c[k] - a), abs(c[k] - b))
        lo2 += near * near
        hi2 += far * far
    return np.sqrt(lo2), np.sqrt(hi2)


@njit(cache=True)
def _segment_sums(centers, starts, dirs, length3, wt, ws, origin, spacing, shape, bstart,
                  bin_T, bin_S, half, R, dim, T, S):
    """T[c] = sum wt (t1 - t0) d (x) d / |d|;  S[c, k] = sum ws[k] (t1 - t0), over pieces clipped to AV c.

    Bins wholly inside the AV add their precomputed sums (bin_T, bin_S); only bins cut by
    the AV boundary clip their pieces one by one. starts, dirs, bin_T are 3D (zero beyond dim);
    each AV's sums are kept in locals (in memory, every addition was a store).
    """
    reach = int(np.ceil((R + half) / spacing))
    nk = ws.shape[1]
    acc = np.zeros(nk)
    base = np.zeros(3, dtype=np.int64)
    for ci in range(centers.shape[0]):
        c = centers[ci]
        for k in range(dim):
            base[k] = int(np.floor((c[k] - origin[k]) / spacing))
        zlo = base[2] - reach if dim == 3 else 0
        zhi = base[2] + reach + 1 if dim == 3 else 1
        t00 = t01 = t02 = t11 = t12 = t22 = 0.0
        acc[:] = 0.0
        for ix in range(max(base[0] - reach, 0), min(base[0] + reach + 1, shape[0])):
            for iy in range(max(base[1] - reach, 0), min(base[1] + reach + 1, shape[1])):
                for iz in range(max(zlo, 0), min(zhi, shape[2])):
                    b = (ix * shape[1] + iy) * shape[2] + iz
                    if bstart[b] == bstart[b + 1]:
                        continue
                    near, far = _bin_box_distances(c, origin, spacing, ix, iy, iz, dim, half)
                    if near > R:
                        continue
                    if far <= R:
                        t00 += bin_T[b, 0, 0]
                        t01 += bin_T[b, 0, 1]
                        t02 += bin_T[b, 0, 2]
                        t11 += bin_T[b, 1, 1]
                        t12 += bin_T[b, 1, 2]
                        t22 += bin_T[b, 2, 2]
                        for k in range(nk):
                            acc[k] += bin_S[b, k]
                        continue
                    for j in range(bstart[b], bstart[b + 1]):
                        frac = _clip(starts[j], dirs[j], c, R, dim)
                        if frac <= 0.0:
                            continue
                        s = wt[j] * frac / length3[j]
                        d0, d1, d2 = dirs[j, 0], dirs[j, 1], dirs[j, 2]
                        t00 += s * d0 * d0
                        t01 += s * d0 * d1
                        t02 += s * d0 * d2
                        t11 += s * d1 * d1
                        t12 += s * d1 * d2
                        t22 += s * d2 * d2
                        for k in range(nk):
                            acc[k] += ws[j, k] * frac
        T[ci, 0, 0], T[ci, 0, 1], T[ci, 0, 2] = t00, t01, t02
        T[ci, 1, 0], T[ci, 1, 1], T[ci, 1, 2] = t01, t11, t12
        T[ci, 2, 0], T[ci, 2, 1], T[ci, 2, 2] = t02, t12, t22
        for k in range(nk):
            S[ci, k] = acc[k]


@njit(cache=True)
def _point_sums(centers, points, w, origin, spacing, shape, bstart, items, R, dim, S):
    """S[c, k] += w[p, k] for every point p within distance R of centre c."""
    buf = np.empty(items.shape[0], dtype=np.int64)
    for ci in range(centers.shape[0]):
        for q in range(within(centers[ci], points, R, origin, spacing, shape, bstart, items, dim, buf)):
            for k in range(w.shape[1]):
                S[ci, k] += w[buf[q], k]


def _check_radius(R: float) -> None:
    if not R > 0:
        raise ValueError(f"homogenization.av_radius must be > 0, got {R}")


def _pad3(a: np.ndarray) -> np.ndarray:
    out = np.zeros((len(a), 3))
    out[:, : a.shape[1]] = a
    return out


def segment_sums(centers: np.ndarray, p0: np.ndarray, p1: np.ndarray, tensor_weight: np.ndarray,
                 scalar_weights: np.ndarray, R: float, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Clipped sums over the AV of radius R at each centre.

    T[c] = sum_a tensor_weight_a (t1 - t0) d_a (x) d_a / |d_a|  (dim x dim; in-plane d in 2D)
    S[c, k] = sum_a scalar_weights[a, k] (t1 - t0)   (t1 - t0: the clipped fraction of segment a)
    centers (m, >= dim); p0, p1 (n, 3); |d_a| is the 3D length.
    """
    _check_radius(R)
    ws = np.asarray(scalar_weights, float)
    ws = ws[:, None] if ws.ndim == 1 else ws
    m = len(centers)
    T, S = np.zeros((m, dim, dim)), np.zeros((m, ws.shape[1]))
    if len(p0) == 0 or m == 0:
        return T, S
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    ell = np.linalg.norm(p1 - p0, axis=1)
    h = 0.25 * R                                          # piece length bound
    pieces = np.maximum(1, np.ceil(ell / h).astype(np.int64))
    seg = np.repeat(np.arange(len(p0)), pieces)
    k = np.arange(len(seg)) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    d = p1 - p0
    a = p0[seg] + (k / pieces[seg])[:, None] * d[seg]
    b = p0[seg] + ((k + 1) / pieces[seg])[:, None] * d[seg]
    length3 = np.linalg.norm(b - a, axis=1)
    keep = length3 > 0
    seg, a, b, length3 = seg[keep], a[keep], b[keep], length3[keep]
    if not len(seg):
        return T, S
    piece_ws = ws[seg] / pieces[seg][:, None]          # a piece holds 1/m of its segment
    piece_wt = np.asarray(tensor_weight, float)[seg]
    dirs = (b - a)[:, :dim]
    mid = 0.5 * (a + b)[:, :dim]
    # bins of R / 4, but no emptier than BIN_OCCUPANCY pieces on average over the pieces' bounding box: a
    # small AV in a large organ otherwise visits thousands of empty bins per centre (AV 2.5 mm in the liver:
    # about 24 M bins of 0.6 mm for 1.4 M pieces)
    box = float(np.prod(np.ptp(mid, axis=0)))
    grid = Grid.build(mid, centers, max(0.25 * R, (BIN_OCCUPANCY * box / len(mid)) ** (1.0 / dim)), dim)
    n_bins = len(grid.start) - 1
    flat = np.empty(len(seg), dtype=np.int64)
    flat[grid.items] = np.repeat(np.arange(n_bins), np.diff(grid.start))
    scale = piece_wt / length3
    bin_T = np.zeros((n_bins, 3, 3))
    for I in range(dim):
        for J in range(dim):
            bin_T[:, I, J] = np.bincount(flat, weights=scale * dirs[:, I] * dirs[:, J], minlength=n_bins)
    bin_S = np.zeros((n_bins, ws.shape[1]))
    for k in range(ws.shape[1]):
        bin_S[:, k] = np.bincount(flat, weights=piece_ws[:, k], minlength=n_bins)
    by_bin = grid.items                  # the kernel reads a bin's pieces from consecutive memory
    T3 = np.zeros((m, 3, 3))
    _segment_sums(_pad3(np.asarray(centers, float)[:, :dim]), _pad3(a[by_bin, :dim]), _pad3(dirs[by_bin]),
                  length3[by_bin], piece_wt[by_bin], np.ascontiguousarray(piece_ws[by_bin]), grid.origin,
                  grid.spacing, grid.shape, grid.start, bin_T, bin_S, 0.5 * h, float(R), dim, T3, S)
    T = np.ascontiguousarray(T3[:, :dim, :dim])
    return T, S


def point_sums(centers: np.ndarray, points: np.ndarray, weights: np.ndarray, R: float, dim: int) -> np.ndarray:
    """S[c, k] = sum of weights[p, k] over points p within R of centre c (in-plane in 2D)."""
    _check_radius(R)
    w = np.asarray(weights, float)
    w = w[:, None] if w.ndim == 1 else w
    S = np.zeros((len(centers), w.shape[1]))
    if len(points) == 0 or len(centers) == 0:
        return S
    grid = Grid.build(points, centers, R, dim)
    by_bin = grid.items                  # a bin's points in consecutive memory
    pts = np.ascontiguousarray(np.asarray(points, float)[by_bin, :dim])
    _point_sums(_pad3(np.asarray(centers, float)[:, :dim]), pts, np.ascontiguousarray(w[by_bin]), grid.origin,
                grid.spacing, grid.shape, grid.start, np.arange(len(by_bin), dtype=np.int64), float(R), dim, S)
    return S
