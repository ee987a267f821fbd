"""Averaging-volume sums over vessel segments, with exact clipping of each segment to the AV.

For every AV centre c (a cell centroid) and every segment p0 -> p1 we need the part of the
segment inside the AV: the parameter interval [t0, t1] of p0 + t (p1 - p0) within the ball
|x - c| <= R (3D), or within the disk of radius R in the plane (2D: the AV is a disk
times unit thickness, so only in-plane distances count). The permeability sum of the
paper's eq. for K_IJ then is

    sum_a r_a^4 dx_I dx_J / l  with dx = (t1 - t0) d_a (in-plane part in 2D), l = (t1 - t0) |d_a|,

which is linear in t1 - t0: cutting a segment into pieces and clipping each piece gives
exactly the same sum. Segments are cut into pieces no longer than R / 2 and binned on a
uniform grid of spacing R + h_piece / 2, so only the 3^d neighbouring bins of a centre are
visited, and work and memory grow with (cells x segments per AV), never cells x segments.
"""
from __future__ import annotations

import numpy as np
from numba import njit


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
def _permeability_sums(centers, starts, dirs, length3, weight, bin_of, bin_start, bin_items,
                       origin, spacing, shape, R, dim, out):
    """out[c] += weight * (t1 - t0) * d (x) d / |d| over pieces clipped to the AV of centre c."""
    nb = np.empty(3, dtype=np.int64)
    for ci in range(centers.shape[0]):
        c = centers[ci]
        for k in range(3):
            nb[k] = 0
        for k in range(dim):
            nb[k] = int(np.floor((c[k] - origin[k]) / spacing))
        for ix in range(nb[0] - 1, nb[0] + 2):
            if ix < 0 or ix >= shape[0]:
                continue
            for iy in range(nb[1] - 1, nb[1] + 2):
                if iy < 0 or iy >= shape[1]:
                    continue
                for iz in range(nb[2] - 1 if dim == 3 else 0, nb[2] + 2 if dim == 3 else 1):
                    if iz < 0 or iz >= shape[2]:
                        continue
                    b = (ix * shape[1] + iy) * shape[2] + iz
                    for q in range(bin_start[b], bin_start[b + 1]):
                        j = bin_items[q]
                        frac = _clip(starts[j], dirs[j], c, R, dim)
                        if frac <= 0.0:
                            continue
                        s = weight[j] * frac / length3[j]
                        for I in range(dim):
                            for J in range(dim):
                                out[ci, I, J] += s * dirs[j, I] * dirs[j, J]


def _pieces(p0, p1, h):
    ell = np.linalg.norm(p1 - p0, axis=1)
    m = np.maximum(1, np.ceil(ell / h).astype(np.int64))
    seg = np.repeat(np.arange(len(p0)), m)
    k = np.arange(len(seg)) - np.repeat(np.cumsum(m) - m, m)
    t0 = k / m[seg]
    t1 = (k + 1) / m[seg]
    d = p1 - p0
    return seg, p0[seg] + t0[:, None] * d[seg], p0[seg] + t1[:, None] * d[seg]


def tensor_sums(centers: np.ndarray, p0: np.ndarray, p1: np.ndarray, weight: np.ndarray,
                R: float, dim: int) -> np.ndarray:
    """S[c] = sum_a weight_a (t1 - t0) d_a (x) d_a / |d_a|_3D over the AV of radius R at each centre.

    centers (m, >= dim); p0, p1 (k, 3) segment ends; d_a and the clipping use the first
    ``dim`` components (the plane for dim = 2), |d_a| is the full 3D length.
    """
    if R <= 0:
        raise ValueError(f"homogenization.av_radius must be > 0, got {R}")
    m = len(centers)
    out = np.zeros((m, dim, dim))
    if len(p0) == 0 or m == 0:
        return out
    h = 0.5 * R
    seg, a, b = _pieces(np.asarray(p0, float), np.asarray(p1, float), h)
    length3 = np.linalg.norm(b - a, axis=1)
    keep = length3 > 0
    seg, a, b, length3 = seg[keep], a[keep], b[keep], length3[keep]
    dirs = np.ascontiguousarray((b - a)[:, :dim])
    starts = np.ascontiguousarray(a[:, :dim])
    mid = 0.5 * (a + b)[:, :dim]
    spacing = R + 0.5 * h
    lo = np.minimum(mid.min(axis=0), np.asarray(centers)[:, :dim].min(axis=0)) - spacing
    hi = np.maximum(mid.max(axis=0), np.asarray(centers)[:, :dim].max(axis=0)) + spacing
    shape = np.ones(3, dtype=np.int64)
    shape[:dim] = np.ceil((hi - lo) / spacing).astype(np.int64) + 1
    origin = np.zeros(3)
    origin[:dim] = lo
    idx = np.floor((mid - lo) / spacing).astype(np.int64)
    flat = (idx[:, 0] * shape[1] + idx[:, 1]) * shape[2] + (idx[:, 2] if dim == 3 else 0)
    order = np.argsort(flat, kind="stable")
    counts = np.bincount(flat, minlength=int(np.prod(shape)))
    bin_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    c = np.zeros((m, 3))
    c[:, :dim] = np.asarray(centers)[:, :dim]
    _permeability_sums(c, starts, dirs, length3, np.asarray(weight, float)[seg], flat, bin_start,
                       order.astype(np.int64), origin, float(spacing), shape, float(R), dim, out)
    return out
