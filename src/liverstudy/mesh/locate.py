"""Point location in a simplex mesh: inside tests and uniform sampling of the meshed domain."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .domain import Mesh


class MeshLocator:
    """Which cell (if any) contains a point; works for non-convex domains.

    Candidates come from a KD-tree on cell centroids (the ``k`` nearest, 4x more for the points not
    found, until the search radius exceeds the largest cell's circumradius bound); containment is exact
    through barycentric coordinates. Points are (m, 3); a 2D mesh uses x, y and requires
    |z| <= ``plane_tol``.
    """

    CHUNK = 100_000      # points located at once (about 60 MB of temporaries at k = 4)

    def __init__(self, mesh: Mesh, k: int = 4):
        self.mesh = mesh
        self.dim = mesh.dim
        x = mesh.points[mesh.cells]                           # (m, d+1, d)
        self.origin = x[:, 0]
        self.inv = np.linalg.inv(np.transpose(x[:, 1:] - x[:, :1], (0, 2, 1)))
        centroids = x.mean(axis=1)
        self.reach = float(np.max(np.linalg.norm(x - centroids[:, None], axis=2)))
        self.tree = cKDTree(centroids)
        self.k = min(k, len(mesh.cells))

    def _bary(self, cells: np.ndarray, p: np.ndarray) -> np.ndarray:
        lam = np.einsum("...ij,...j->...i", self.inv[cells], p - self.origin[cells])
        return np.concatenate([1.0 - lam.sum(axis=-1, keepdims=True), lam], axis=-1)

    def locate(self, points: np.ndarray, tol: float = 1e-10, plane_tol: float = 1e-9) -> np.ndarray:
        """Index of a containing cell per point, -1 outside."""
        points = np.atleast_2d(np.asarray(points, float))
        p = points[:, : self.dim]
        out = np.full(len(p), -1, dtype=np.int64)
        if self.dim == 2 and points.shape[1] == 3:
            off_plane = np.abs(points[:, 2]) > plane_tol
        else:
            off_plane = np.zeros(len(p), bool)
        for lo in range(0, len(p), self.CHUNK):            # in blocks: bounded memory
            todo = lo + np.flatnonzero(~off_plane[lo:lo + self.CHUNK])
            self._locate(p, todo, tol, out)
        return out

    def _locate(self, p: np.ndarray, todo: np.ndarray, tol: float, out: np.ndarray) -> None:
        """out[todo] = a containing cell of each point p[todo], where there is one."""
        k = self.k
        while len(todo):
            dist, cand = self.tree.query(p[todo], k=k)
            cand = cand.reshape(len(todo), -1)
            dist = dist.reshape(len(todo), -1)
            lam = self._bary(cand, p[todo][:, None, :])
            inside = np.all(lam >= -tol, axis=-1)
            hit = inside.any(axis=1)
            out[todo[hit]] = cand[hit, np.argmax(inside[hit], axis=1)]
            # a miss is final once every centroid within reach of the point was tested
            undecided = ~hit & (dist[:, -1] < self.reach)
            todo = todo[undecided]
            if k >= len(self.mesh.cells):
                break
            k = min(4 * k, len(self.mesh.cells))

    def contains(self, points: np.ndarray, **kw) -> np.ndarray:
        return self.locate(points, **kw) >= 0

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n points uniformly distributed in the meshed domain, as (n, 3) (z = 0 in 2D)."""
        vol = self.mesh.cell_volumes()
        cells = rng.choice(len(vol), size=n, p=vol / vol.sum())
        # uniform barycentric coordinates: sorted uniforms' spacings
        u = np.sort(rng.random((n, self.dim)), axis=1)
        lam = np.diff(np.concatenate([np.zeros((n, 1)), u, np.ones((n, 1))], axis=1), axis=1)
        x = np.einsum("ni,nij->nj", lam, self.mesh.points[self.mesh.cells[cells]])
        return np.pad(x, ((0, 0), (0, 3 - self.dim)))

    def segments_inside(self, a: np.ndarray, b: np.ndarray, spacing: float) -> np.ndarray:
        """Whether every sample (at most ``spacing`` apart) along each segment a-b is inside."""
        ell = np.linalg.norm(b - a, axis=1)
        n_s = np.maximum(2, np.ceil(ell / spacing).astype(int) + 1)
        out = np.ones(len(a), bool)
        ends = np.cumsum(n_s)
        lo = 0
        while lo < len(a):                  # in blocks of about CHUNK samples
            hi = max(lo + 1, int(np.searchsorted(ends, ends[lo] - n_s[lo] + self.CHUNK, side="right")))
            n = n_s[lo:hi]
            seg = np.repeat(np.arange(hi - lo), n)
            t = (np.arange(len(seg)) - np.repeat(np.cumsum(n) - n, n)) / (n[seg] - 1)
            pts = a[lo:hi][seg] + t[:, None] * (b[lo:hi] - a[lo:hi])[seg]
            ok = self.contains(pts, tol=1e-9)
            out[lo:hi] = np.bincount(seg, weights=~ok, minlength=hi - lo) == 0
            lo = hi
        return out
