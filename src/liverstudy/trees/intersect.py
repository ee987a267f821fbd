"""Exact segment-segment distances between trees, with a grid broad phase (:mod:`.piece_grid`).

Two vessels a, b of different trees intersect when the distance between their axes is
at most r_a + r_b + epsilon (docs/design.md, "Non-intersection").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .forest import as_xyz
from .piece_grid import build_grid, pairs_within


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

    def violated(self) -> "Violations":
        """The pairs closer than required (from a check with padded radii)."""
        k = self.distance <= self.required
        return Violations(self.a[k], self.b[k], self.distance[k], self.required[k], self.s[k], self.t[k])


DISTANCE_CHUNK = 250_000     # segment pairs per block of exact distances (about 100 MB of temporaries)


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


def _grouped(piece_seg, mid, piece_r, piece_tree, h, mask=None) -> dict:
    """Pieces by (tree, radius octave): (their indices, grid of their midpoints, largest radius)."""
    idx = np.flatnonzero(mask) if mask is not None else np.arange(len(piece_seg))
    bins = _radius_bins(piece_r) if len(piece_r) else piece_seg
    code = piece_tree[idx] * 64 + bins[idx]
    order = np.argsort(code, kind="stable")
    idx, code = idx[order], code[order]
    starts = np.flatnonzero(np.r_[True, code[1:] != code[:-1]])
    groups = {}
    for part in np.split(idx, starts[1:]) if len(idx) else []:
        key = (int(piece_tree[part[0]]), int(bins[part[0]]))
        groups[key] = (part, build_grid(mid[part], h), float(piece_r[part].max()))
    return groups


def _group_pairs(left: dict, right: dict, reach: float, wanted):
    """Piece index pairs (left, right) of wanted group pairs with midpoints within reach + their radii,
    one (i, j) per group pair."""
    for ka in sorted(left):
        for kb in sorted(right):
            if not wanted(ka, kb):
                continue
            ia, ga, ra = left[ka]
            ib, gb, rb = right[kb]
            i, j = pairs_within(ga.points, gb, reach + ra + rb)
            if len(i):
                yield ia[i], ib[j]


def candidate_pairs(x0, x1, radius, tree, epsilon, changed=None) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (i, j), i < j, of segments of different trees that may be closer than r_i + r_j + eps.

    Segments are cut into pieces no longer than h; two pieces can only hold points closer
    than r_i + r_j + eps if their midpoints are within h + r_i + r_j + eps. Pieces are
    grouped by tree and radius octave so that the few thick vessels do not widen the
    search for the many thin ones. With a boolean mask ``changed`` only pairs with at
    least one changed segment are returned.
    """
    ell = np.linalg.norm(x1 - x0, axis=1)
    h = max(float(np.median(ell)), 1e-9)
    piece_seg, mid = _pieces(x0, x1, h)
    args = (piece_seg, mid, radius[piece_seg], tree[piece_seg])
    everything = _grouped(*args, h)
    if changed is None:
        left, wanted = everything, lambda ka, kb: kb[0] > ka[0]
    else:
        left, wanted = _grouped(*args, h, changed[piece_seg]), lambda ka, kb: kb[0] != ka[0]
    # each group pair's piece pairs become distinct segment pairs at once: bounded memory
    n = len(x0)
    keys = [_pair_keys(piece_seg[i], piece_seg[j], n)
            for i, j in _group_pairs(left, everything, h + epsilon, wanted)]
    key = np.unique(np.concatenate(keys)) if keys else np.zeros(0, np.int64)
    return key // n, key % n


def _kept(nodes, x0, x1, then_nodes, then_x0, then_x1) -> tuple[np.ndarray, np.ndarray]:
    """For the segments of an earlier snapshot (distal node ids ``then_nodes`` with their ends): their index
    among the current ``nodes`` (ascending) and whether they are still there with the same ends."""
    where, there = _position(nodes, then_nodes)
    return where, there & _same_ends(where, where, x0, x1, then_x0, then_x1)


def _position(nodes: np.ndarray, then_nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of each of ``then_nodes`` among the ascending ``nodes`` (clipped), and whether it is there.

    Usually the same nodes with new ones after them (a repair appends its excursion nodes): no search then.
    """
    if len(then_nodes) <= len(nodes) and np.array_equal(nodes[:len(then_nodes)], then_nodes):
        return np.arange(len(then_nodes)), np.ones(len(then_nodes), bool)
    where = np.minimum(np.searchsorted(nodes, then_nodes), len(nodes) - 1)
    return where, nodes[where] == then_nodes


@njit(cache=True, nogil=True)
def _same_ends(i0, i1, x0, x1, then_x0, then_x1):
    """Per snapshot segment j: x0[i0[j]] and x1[i1[j]] are where its ends then_x0[j], then_x1[j] were."""
    same = np.zeros(len(i0), np.bool_)
    for j in range(len(i0)):
        a, b = i0[j], i1[j]
        same[j] = (x0[a, 0] == then_x0[j, 0] and x0[a, 1] == then_x0[j, 1] and x0[a, 2] == then_x0[j, 2]
                   and x1[b, 0] == then_x1[j, 0] and x1[b, 1] == then_x1[j, 1] and x1[b, 2] == then_x1[j, 2])
    return same


class ChangedPairs:
    """Candidate pairs of changed segments, round after round, with the pieces of the others indexed once.

    The pieces of all segments are grouped and indexed at the first call; later calls index only the
    pieces of segments that differ from then (moved, or another radius) and query the kept index for the
    rest, which is built again when more than ``rebuild`` of the segments differ. Pairs are a superset of
    those of :func:`candidate_pairs` with the same ``changed``.
    """

    def __init__(self, rebuild: float = 0.1):
        self.rebuild, self.base, self.rebuilt = rebuild, None, 0

    def pairs(self, nodes, x0, x1, radius, tree, epsilon, changed) -> tuple[np.ndarray, np.ndarray]:
        """As :func:`candidate_pairs` for segments ``nodes`` (distal node ids, ascending; local indices)."""
        b = self.base
        if b is not None:
            where, same = _kept(nodes, x0, x1, b["nodes"], b["x0"], b["x1"])     # base -> current index
            same[same] = radius[where[same]] == b["radius"][same]
            if len(nodes) - same.sum() > self.rebuild * len(nodes):
                b = None
        if b is None:
            h = max(float(np.median(np.linalg.norm(x1 - x0, axis=1))), 1e-9)
            piece_seg, mid = _pieces(x0, x1, h)
            b = self.base = {"nodes": nodes.copy(), "x0": x0.copy(), "x1": x1.copy(), "radius": radius.copy(),
                             "h": h, "piece_seg": piece_seg,
                             "groups": _grouped(piece_seg, mid, radius[piece_seg], tree[piece_seg], h)}
            self.rebuilt += 1
            where, same = np.arange(len(nodes)), np.ones(len(nodes), bool)
        unchanged = np.zeros(len(nodes), bool)          # per current segment: as when the base was indexed
        unchanged[where[same]] = True
        h = b["h"]
        fresh = np.flatnonzero(changed | ~unchanged)
        piece_seg, mid = _pieces(x0[fresh], x1[fresh], h)
        piece_seg = fresh[piece_seg]
        args = (piece_seg, mid, radius[piece_seg], tree[piece_seg])
        left = _grouped(*args, h, changed[piece_seg])
        other_tree = lambda ka, kb: kb[0] != ka[0]      # noqa: E731
        n = len(nodes)
        keys = [_pair_keys(piece_seg[ki], piece_seg[kj], n)
                for ki, kj in _group_pairs(left, _grouped(*args, h), h + epsilon, other_tree)]
        for ki, kj in _group_pairs(left, b["groups"], h + epsilon, other_tree):
            # base pieces of segments that have changed since stand for nothing
            base_seg = b["piece_seg"][kj]
            keep = same[base_seg]
            keys.append(_pair_keys(piece_seg[ki[keep]], where[base_seg[keep]], n))
        key = np.unique(np.concatenate(keys)) if keys else np.zeros(0, np.int64)
        return key // n, key % n


def _pair_keys(i: np.ndarray, j: np.ndarray, n: int) -> np.ndarray:
    """The distinct unordered pairs among (i, j), indices < n, as sorted keys lo * n + hi."""
    return np.unique(np.minimum(i, j) * n + np.maximum(i, j))


def _unique_pairs(i: np.ndarray, j: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The distinct unordered pairs among (i, j), indices < n, as (lo, hi) sorted by lo * n + hi."""
    key = _pair_keys(i, j, n)
    return key // n, key % n


def find_violations(x: np.ndarray, parent: np.ndarray, radius: np.ndarray, tree: np.ndarray,
                    epsilon: float, active: np.ndarray | None = None,
                    changed: np.ndarray | None = None,
                    also: tuple[np.ndarray, np.ndarray] | None = None,
                    pad: np.ndarray | None = None, cache: ChangedPairs | None = None) -> Violations:
    """Pairs of segments of *different* trees with distance <= r_a + r_b + epsilon.

    All such pairs; or, given a node mask ``changed``, those with a changed segment
    plus the pairs ``also`` (distal node ids a, b), all re-evaluated with the current
    positions and radii. With radii ``pad`` >= radius the pairs closer than
    pad_a + pad_b + epsilon are returned (``required`` is still r_a + r_b + epsilon). A ``cache`` keeps
    the unchanged segments' pieces indexed from one changed-only call to the next (:class:`ChangedPairs`).
    """
    seg = np.flatnonzero((parent >= 0) & (True if active is None else active))
    empty = Violations(*(np.zeros(0, dtype=np.int64),) * 2, *(np.zeros(0),) * 4)
    if len(seg) == 0:
        return empty
    x0, x1 = x[parent[seg]], x[seg]
    reach = radius if pad is None else pad
    if changed is not None and cache is not None:
        sa, sb = cache.pairs(seg, x0, x1, reach[seg], tree[seg], epsilon, changed[seg])
    else:
        sa, sb = candidate_pairs(x0, x1, reach[seg], tree[seg], epsilon, None if changed is None else changed[seg])
    if also is not None and len(also[0]):
        where = np.full(len(parent), -1, dtype=np.int64)
        where[seg] = np.arange(len(seg))
        ea, eb = where[also[0]], where[also[1]]
        keep = (ea >= 0) & (eb >= 0)
        sa, sb = _unique_pairs(np.concatenate([sa, ea[keep]]), np.concatenate([sb, eb[keep]]), len(seg))
    if len(sa) == 0:
        return empty
    found = []
    for lo in range(0, len(sa), DISTANCE_CHUNK):        # exact distances in blocks: bounded memory
        ia, ib = sa[lo:lo + DISTANCE_CHUNK], sb[lo:lo + DISTANCE_CHUNK]
        d, s, t = segment_distance(x0[ia], x1[ia], x0[ib], x1[ib])
        bad = d <= reach[seg[ia]] + reach[seg[ib]] + epsilon
        found.append((seg[ia[bad]], seg[ib[bad]], d[bad], s[bad], t[bad]))
    a, b, d, s, t = (np.concatenate(parts) for parts in zip(*found))
    return Violations(a, b, d, radius[a] + radius[b] + epsilon, s, t)


class SegmentIndex:
    """Grids over the pieces of a set of segments, one per radius octave, for clearance queries.

    ``bound`` >= ``radius`` (default: the radii) is the largest radius a query may later give a segment.
    A query visits the cells within reach + the octave's largest radius + half a piece length of each point
    (:mod:`.piece_grid`), all octaves in one numba pass. Each piece carries its segment's ends, in the
    order of the cells, so that a query reads them in sequence.
    """

    def __init__(self, x0: np.ndarray, x1: np.ndarray, radius: np.ndarray, bound: np.ndarray | None = None):
        self.x0, self.x1 = x0, x1 = as_xyz(x0, "segment starts"), as_xyz(x1, "segment ends")
        self.radius = np.asarray(radius, float)
        self.bound = bound = self.radius if bound is None else bound
        ell = np.linalg.norm(x1 - x0, axis=1)
        self.h = max(float(np.median(ell)), 1e-9) if len(ell) else 1.0
        piece_seg, mid = _pieces(x0, x1, self.h)
        # octaves below 1/16 of the largest radius share one grid
        bins = np.minimum(_radius_bins(bound[piece_seg]), 4) if len(piece_seg) else piece_seg
        groups = [np.flatnonzero(bins == b) for b in np.unique(bins)]
        grids = [build_grid(mid[idx], self.h) for idx in groups]
        self.n_groups = len(grids)
        self.lo = np.array([g.lo for g in grids]).reshape(-1, 3)
        self.cell = np.array([g.cell for g in grids], float)
        self.dims = np.array([g.dims for g in grids], np.int64).reshape(-1, 3)
        self.r_max = np.array([bound[piece_seg[idx]].max() for idx in groups], float)
        piece_off = np.cumsum([0] + [g.n for g in grids])
        self.cell_off = np.cumsum([0] + [len(g.start) for g in grids]).astype(np.int64)
        self.start = np.concatenate([g.start + off for g, off in zip(grids, piece_off)] + [np.zeros(0, np.int64)])
        self.seg = np.concatenate([piece_seg[idx][g.order] for idx, g in zip(groups, grids)]
                                  + [np.zeros(0, np.int64)])
        self.piece_x0, self.piece_x1 = x0[self.seg], x1[self.seg]
        self.piece_radius = self.radius[self.seg]

    def clearance(self, points: np.ndarray, reach: float, piece_radius: np.ndarray | None = None,
                  piece_skip: np.ndarray | None = None) -> np.ndarray:
        """Per point: min of (axis distance - radius) over the segments where below ``reach``, else +inf.

        ``piece_radius``: the segments' radii now (at most ``bound``), per piece (``radius_now[self.seg]``;
        default: those of the index); ``piece_skip``: per piece, whether its segment is left out.
        """
        out = np.full(len(points), np.inf)
        if len(points) == 0 or self.n_groups == 0:
            return out
        _grid_clearance(as_xyz(points, "query points"), float(reach), *self._arrays(piece_radius, piece_skip), out)
        out[out >= reach] = np.inf
        return out

    def _arrays(self, piece_radius, piece_skip) -> tuple:
        """The kernels' arguments after the query points and reach."""
        has_skip = piece_skip is not None
        return (self.piece_x0, self.piece_x1, self.piece_radius if piece_radius is None else piece_radius,
                piece_skip if has_skip else np.zeros(1, np.bool_), has_skip, self.lo, self.cell, self.dims,
                self.r_max, self.h, self.cell_off, self.start)


@njit(cache=True, nogil=True)
def _wall_distance(p0, p1, p2, x0, x1, radius, j):
    """Distance of the point (p0, p1, p2) from the axis of segment j, minus its radius."""
    d0, d1, d2 = x1[j, 0] - x0[j, 0], x1[j, 1] - x0[j, 1], x1[j, 2] - x0[j, 2]
    e0, e1, e2 = p0 - x0[j, 0], p1 - x0[j, 1], p2 - x0[j, 2]
    dd = d0 * d0 + d1 * d1 + d2 * d2
    t = min(max((e0 * d0 + e1 * d1 + e2 * d2) / dd, 0.0), 1.0) if dd > 0 else 0.0
    f0, f1, f2 = e0 - t * d0, e1 - t * d1, e2 - t * d2
    return np.sqrt(f0 * f0 + f1 * f1 + f2 * f2) - radius[j]


@njit(cache=True, nogil=True)
def _point_clearance(p, best, reach, x0, x1, radius, skip, has_skip, lo, cell, dims, r_max, h, cell_off, start,
                     lower, upper):
    """min(best, wall distance of point p (3,) from every piece's segment in the cells near it)."""
    for g in range(len(cell)):
        big = (reach + r_max[g] + 0.5 * h) * (1 + 1e-9)    # a piece's midpoint: within h / 2 of its points
        for a in range(3):
            lower[a] = max(0, int(np.floor((p[a] - big - lo[g, a]) / cell[g])))
            upper[a] = min(dims[g, a] - 1, int(np.floor((p[a] + big - lo[g, a]) / cell[g])))
        if lower[0] > upper[0]:        # beside the grid: start[row + lower[0]] would be past its cells
            continue
        for kz in range(lower[2], upper[2] + 1):
            for ky in range(lower[1], upper[1] + 1):
                row = cell_off[g] + dims[g, 0] * (ky + dims[g, 1] * kz)
                for k in range(start[row + lower[0]], start[row + upper[0] + 1]):
                    if has_skip and skip[k]:
                        continue
                    d = _wall_distance(p[0], p[1], p[2], x0, x1, radius, k)
                    if d < best:
                        best = d
    return best


@njit(cache=True, nogil=True)
def _grid_clearance(points, reach, x0, x1, radius, skip, has_skip, lo, cell, dims, r_max, h, cell_off, start,
                    out):
    """out[i] = min(out[i], wall distance of points[i] from every piece's segment in the cells near it);
    x0, x1, radius, skip per piece."""
    lower = np.empty(3, np.int64)
    upper = np.empty(3, np.int64)
    for i in range(len(points)):
        out[i] = _point_clearance(points[i], out[i], reach, x0, x1, radius, skip, has_skip, lo, cell, dims, r_max,
                                  h, cell_off, start, lower, upper)


@njit(cache=True, nogil=True)
def _best_spot(ends, radii, spots, n_along, reach, epsilon, floor,
               x0, x1, radius, skip, has_skip, lo, cell, dims, r_max, h, cell_off, start,
               dx0, dx1, dradius, dskip, has_delta, dlo, dcell, ddims, dr_max, dh, dcell_off, dstart):
    """The first spot with the largest margin above ``floor`` (index, margin), or (-1, floor); see
    :meth:`IndexView.best_spot`. The arguments after ``floor`` are those of the base index and of the delta."""
    lower = np.empty(3, np.int64)
    upper = np.empty(3, np.int64)
    p = np.empty(3)
    best, best_margin = -1, floor
    for k in range(len(spots)):
        margin = np.inf
        for e in range(len(ends)):
            length = 0.0
            for a in range(3):
                length += (spots[k, a] - ends[e, a]) ** 2
            n = max(n_along, int(np.ceil(np.sqrt(length) / (radii[e] + epsilon))))
            for j in range(n):
                t = (j + 1) / n
                for a in range(3):
                    p[a] = ends[e, a] + t * (spots[k, a] - ends[e, a])
                c = _point_clearance(p, np.inf, reach, x0, x1, radius, skip, has_skip, lo, cell, dims, r_max, h,
                                     cell_off, start, lower, upper)
                if has_delta:
                    c = _point_clearance(p, c, reach, dx0, dx1, dradius, dskip, False, dlo, dcell, ddims, dr_max,
                                         dh, dcell_off, dstart, lower, upper)
                if c < reach:
                    margin = min(margin, c - radii[e] - epsilon)
                if margin <= best_margin:
                    break            # this spot can no longer be the first best
            if margin <= best_margin:
                break
        if margin > best_margin:
            best, best_margin = k, margin
    return best, best_margin


class OtherTrees:
    """Clearance of the vessels of all trees but one, kept up to date from one repair round to the next.

    Per tree i an index over the other trees' segments (radii padded by ``slack``) is built once and then
    only queried: the segments that have moved or outgrown their padded radius since are left out of it
    and indexed apart; the index is rebuilt when more than ``rebuild`` of its segments have changed.
    ``view(i, x, parent, radius, tree)`` answers exactly as a :class:`SegmentIndex` built on the current
    segments would.
    """

    def __init__(self, slack: float = 0.05, rebuild: float = 0.1):
        self.slack, self.rebuild = slack, rebuild
        self.bases: dict[int, tuple] = {}      # tree -> (segments, SegmentIndex)
        self.rebuilt = 0

    def view(self, i: int, x: np.ndarray, parent: np.ndarray, radius: np.ndarray, tree: np.ndarray) -> "IndexView":
        segs = np.flatnonzero((parent >= 0) & (tree != i))
        base = self.bases.get(i)
        if base is not None:
            old, index = base
            where, same = _position(segs, old)         # segments never lose their parent: parent[old] >= 0
            same &= _same_ends(parent[old], old, x, x, index.x0, index.x1)
            same &= radius[old] <= index.bound
            if len(segs) - same.sum() > self.rebuild * len(segs):
                base = None
        if base is None:
            index = SegmentIndex(x[parent[segs]], x[segs], radius[segs], bound=(1 + self.slack) * radius[segs])
            self.bases[i] = (segs, index)
            self.rebuilt += 1
            return IndexView(index, None, None, None)
        fresh = np.ones(len(segs), bool)
        fresh[where[same]] = False
        fresh = segs[fresh]
        delta = SegmentIndex(x[parent[fresh]], x[fresh], radius[fresh]) if len(fresh) else None
        return IndexView(index, radius[old][index.seg], ~same[index.seg], delta)


@dataclass(frozen=True)
class IndexView:
    """The base index (per piece: its segment's current radius, whether it is stale) and the changed segments."""

    base: SegmentIndex
    piece_radius: np.ndarray | None
    piece_skip: np.ndarray | None
    delta: SegmentIndex | None

    def clearance(self, points: np.ndarray, reach: float) -> np.ndarray:
        """As :meth:`SegmentIndex.clearance` over the current segments."""
        out = self.base.clearance(points, reach, self.piece_radius, self.piece_skip)
        if self.delta is not None:
            out = np.minimum(out, self.delta.clearance(points, reach))
        return out

    def best_spot(self, ends: np.ndarray, radii: np.ndarray, spots: np.ndarray, n_along: int, reach: float,
                  epsilon: float, floor: float) -> tuple[int, float]:
        """The first of ``spots`` (k, 3) with the largest margin above ``floor``: (index, margin), or (-1, floor).

        A spot's margin is the least over the vessels from ``ends`` (e, 3) of the clearance at
        ends[e] + t (spot - ends[e]), t = 1/n, 2/n, ..., 1, minus radii[e] and epsilon (clearance beyond
        ``reach``: +inf). The samples are at least ``n_along`` and at most radii[e] + epsilon apart, so a
        vessel of another tree that the moved one would cross is always seen (the clearance changes by at
        most the distance between samples), however long the new vessel. A spot is left as soon as it falls
        below the best so far.
        """
        base = self.base._arrays(self.piece_radius, self.piece_skip)
        delta = self.delta._arrays(None, None) if self.delta is not None else base
        k, margin = _best_spot(as_xyz(ends, "vessel ends"), np.asarray(radii, float), as_xyz(spots, "spots"),
                               int(n_along), float(reach), float(epsilon), float(floor), *base,
                               *delta[:4], self.delta is not None, *delta[5:])
        return int(k), float(margin)

    def margin(self, ends: np.ndarray, radii: np.ndarray, spot: np.ndarray, n_along: int, reach: float,
               epsilon: float) -> float:
        """The margin of one spot (3,) as :meth:`best_spot` defines it (mm; +inf: no wall within reach)."""
        return self.best_spot(ends, radii, np.asarray(spot, float)[None], n_along, reach, epsilon, -np.inf)[1]
