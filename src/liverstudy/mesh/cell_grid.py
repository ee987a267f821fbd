"""Exact point- and segment-in-mesh tests inside compiled loops: a voxel grid of cells and boundary faces.

:class:`liverstudy.mesh.locate.MeshLocator` answers batches from Python; the tree optimisation
must ask "is this new segment inside the organ?" for every proposed move, from numba code.
:class:`CellGrid` stores, per voxel of edge ``h``, the tetrahedra and the boundary triangles whose
bounding boxes meet it. A point is inside when one of its voxel's cells contains it (barycentric
coordinates, as in the locator). A segment is inside when both ends are inside and it crosses no
boundary triangle (Moeller-Trumbore; touching counts as crossing, an end on the boundary does not):
exact, where sampling would miss a segment that clips a reflex edge between two samples.
A voxel that no boundary triangle meets lies wholly inside or wholly outside; its state, from its
centre, answers "inside?" for any point in it without testing cells (4 of 5 voxels of the liver).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .domain import Mesh


@dataclass(frozen=True)
class CellGrid:
    """Voxel-to-cell lists of a 3D mesh; ``arrays`` is the tuple the compiled tests take."""

    arrays: tuple
    h: float

    @classmethod
    def from_mesh(cls, mesh: Mesh, h: float | None = None) -> "CellGrid":
        if mesh.dim != 3:
            raise ValueError("CellGrid needs a 3D mesh")
        x = mesh.points[mesh.cells]                                  # (m, 4, 3)
        if h is None:
            h = float(np.median(np.max(x.max(axis=1) - x.min(axis=1), axis=1)))
        lo = mesh.points.min(axis=0) - 1e-9 * h
        shape = np.floor((mesh.points.max(axis=0) - lo) / h).astype(np.int64) + 1
        start, cells = _voxel_lists(x, lo, h, shape)
        tri = mesh.points[boundary_faces(mesh.cells)]                # (k, 3, 3)
        fstart, faces = _voxel_lists(tri, lo, h, shape)
        inv = np.linalg.inv(np.transpose(x[:, 1:] - x[:, :1], (0, 2, 1)))
        arrays = (lo.astype(float), float(h), shape, start, cells, np.ascontiguousarray(x[:, 0]),
                  np.ascontiguousarray(inv), fstart, faces, np.ascontiguousarray(tri),
                  np.full(int(shape.prod()), MIXED, np.int8))
        arrays[10][:] = _voxel_states(arrays)
        return cls(arrays, float(h))

    def locate(self, points: np.ndarray) -> np.ndarray:
        """Index of a containing cell per point (m, 3), -1 outside."""
        points = np.ascontiguousarray(np.atleast_2d(points), dtype=float)
        return _locate_flat(*self.arrays, points)

    def contains(self, points: np.ndarray) -> np.ndarray:
        points = np.ascontiguousarray(np.atleast_2d(points), dtype=float)
        return _contains_flat(*self.arrays, points)

    def segments_inside(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether each segment a-b (rows of (m, 3) arrays) lies inside the mesh."""
        a = np.ascontiguousarray(np.atleast_2d(a), dtype=float)
        b = np.ascontiguousarray(np.atleast_2d(b), dtype=float)
        return _segments_inside_flat(*self.arrays, a, b)

    def segments_cross(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether each segment a-b crosses the boundary (where it ends does not matter).

        Cheaper than :meth:`segments_inside` (no point location): along a tree whose root is inside,
        a segment is inside when its proximal node is and it crosses nothing.
        """
        a = np.ascontiguousarray(np.atleast_2d(a), dtype=float)
        b = np.ascontiguousarray(np.atleast_2d(b), dtype=float)
        return _segments_cross_flat(*self.arrays, a, b)


def cell_faces(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The distinct faces of simplices (n, d): sorted node indices (k, d - 1); for face j of cell c (face j
    leaves out node j), its index ``inverse[j * n + c]``; and how many cells share each face (1: boundary)."""
    faces = np.sort(np.concatenate([np.delete(cells, i, axis=1) for i in range(cells.shape[1])]), axis=1)
    key, inverse, counts = np.unique(faces, axis=0, return_inverse=True, return_counts=True)
    return key, inverse.ravel(), counts


def boundary_faces(cells: np.ndarray) -> np.ndarray:
    """(k, 3) node indices of the tetrahedra's faces that belong to one cell only."""
    key, _, counts = cell_faces(cells)
    return key[counts == 1]


def _voxel_lists(simplices: np.ndarray, lo, h, shape) -> tuple[np.ndarray, np.ndarray]:
    """CSR (start, items): the simplices (k, n, 3) whose bounding box meets each voxel."""
    i0 = np.floor((simplices.min(axis=1) - lo) / h).astype(np.int64)
    i1 = np.minimum(np.floor((simplices.max(axis=1) - lo) / h).astype(np.int64), shape - 1)
    span = i1 - i0 + 1
    per_item = span.prod(axis=1)
    item = np.repeat(np.arange(len(simplices)), per_item)
    k = np.arange(len(item)) - np.repeat(np.cumsum(per_item) - per_item, per_item)
    s = span[item]
    ijk = i0[item] + np.stack([k % s[:, 0], (k // s[:, 0]) % s[:, 1], k // (s[:, 0] * s[:, 1])], axis=1)
    voxel = (ijk[:, 0] * shape[1] + ijk[:, 1]) * shape[2] + ijk[:, 2]
    order = np.argsort(voxel, kind="stable")
    start = np.searchsorted(voxel[order], np.arange(shape.prod() + 1))
    return start.astype(np.int64), item[order].astype(np.int64)


TOL = 1e-9     # barycentric tolerance: a point on a shared face belongs to both cells
OUTSIDE, INSIDE, MIXED = 0, 1, 2      # voxel states


@njit(cache=True, nogil=True)
def _voxel_states(g):
    """Per voxel: INSIDE or OUTSIDE (its centre's side) where no boundary triangle meets it, else MIXED."""
    lo, h, shape, fstart = g[0], g[1], g[2], g[7]
    state = np.empty(shape[0] * shape[1] * shape[2], np.int8)
    for i in range(shape[0]):
        for j in range(shape[1]):
            for k in range(shape[2]):
                v = (i * shape[1] + j) * shape[2] + k
                if fstart[v + 1] > fstart[v]:
                    state[v] = MIXED
                elif cell_of(g, lo[0] + (i + 0.5) * h, lo[1] + (j + 0.5) * h, lo[2] + (k + 0.5) * h) >= 0:
                    state[v] = INSIDE
                else:
                    state[v] = OUTSIDE
    return state


@njit(cache=True, nogil=True)
def _voxel(g, px, py, pz):
    """Index of the voxel of grid ``g`` holding (px, py, pz), or -1 outside the grid."""
    lo, h, shape = g[0], g[1], g[2]
    i = int(np.floor((px - lo[0]) / h))
    j = int(np.floor((py - lo[1]) / h))
    k = int(np.floor((pz - lo[2]) / h))
    if i < 0 or j < 0 or k < 0 or i >= shape[0] or j >= shape[1] or k >= shape[2]:
        return -1
    return (i * shape[1] + j) * shape[2] + k


@njit(cache=True, nogil=True)
def cell_of(g, px, py, pz):
    """A cell of the grid ``g`` (CellGrid.arrays) containing (px, py, pz), or -1."""
    start, cells, origin, inv = g[3], g[4], g[5], g[6]
    v = _voxel(g, px, py, pz)
    if v < 0:
        return -1
    for q in range(start[v], start[v + 1]):
        c = cells[q]
        dx = px - origin[c, 0]
        dy = py - origin[c, 1]
        dz = pz - origin[c, 2]
        l1 = inv[c, 0, 0] * dx + inv[c, 0, 1] * dy + inv[c, 0, 2] * dz
        l2 = inv[c, 1, 0] * dx + inv[c, 1, 1] * dy + inv[c, 1, 2] * dz
        l3 = inv[c, 2, 0] * dx + inv[c, 2, 1] * dy + inv[c, 2, 2] * dz
        if l1 >= -TOL and l2 >= -TOL and l3 >= -TOL and 1.0 - l1 - l2 - l3 >= -TOL:
            return c
    return -1


@njit(cache=True, nogil=True)
def point_inside(g, px, py, pz):
    """Whether (px, py, pz) lies in a cell: from its voxel's state where that is decided, else by cell_of."""
    v = _voxel(g, px, py, pz)
    if v < 0:
        return False
    s = g[10][v]
    if s != MIXED:
        return s == INSIDE
    return cell_of(g, px, py, pz) >= 0


TOL_T = 1e-9   # crossing parameter along the segment: a crossing within this of an end is the end itself


@njit(cache=True, nogil=True)
def _crosses(tri, f, p0, p1, p2, d0, d1, d2):
    """Whether p + t d, TOL_T < t < 1 - TOL_T, meets boundary triangle f (edges included)."""
    a0, a1, a2 = tri[f, 0, 0], tri[f, 0, 1], tri[f, 0, 2]
    e10, e11, e12 = tri[f, 1, 0] - a0, tri[f, 1, 1] - a1, tri[f, 1, 2] - a2
    e20, e21, e22 = tri[f, 2, 0] - a0, tri[f, 2, 1] - a1, tri[f, 2, 2] - a2
    pv0, pv1, pv2 = d1 * e22 - d2 * e21, d2 * e20 - d0 * e22, d0 * e21 - d1 * e20
    det = e10 * pv0 + e11 * pv1 + e12 * pv2
    scale = np.sqrt((e10 * e10 + e11 * e11 + e12 * e12) * (e20 * e20 + e21 * e21 + e22 * e22)
                    * (d0 * d0 + d1 * d1 + d2 * d2))
    if abs(det) <= 1e-12 * scale:
        return False                   # parallel: a segment in the boundary plane does not cross it
    s0, s1, s2 = p0 - a0, p1 - a1, p2 - a2
    u = (s0 * pv0 + s1 * pv1 + s2 * pv2) / det
    if u < -TOL or u > 1.0 + TOL:
        return False
    q0, q1, q2 = s1 * e12 - s2 * e11, s2 * e10 - s0 * e12, s0 * e11 - s1 * e10
    v = (d0 * q0 + d1 * q1 + d2 * q2) / det
    if v < -TOL or u + v > 1.0 + TOL:
        return False
    t = (e20 * q0 + e21 * q1 + e22 * q2) / det
    return TOL_T < t < 1.0 - TOL_T


@njit(cache=True, nogil=True)
def segment_inside(g, x, i, j):
    """Whether the segment between rows i and j of ``x`` lies inside the mesh of grid ``g``.

    One end inside and no boundary triangle crossed: the other end is then inside too.
    """
    p0, p1, p2 = x[i, 0], x[i, 1], x[i, 2]
    if not point_inside(g, p0, p1, p2):
        return False
    return not _crosses_boundary(g, p0, p1, p2, x[j, 0] - p0, x[j, 1] - p1, x[j, 2] - p2)


@njit(cache=True, nogil=True)
def _crosses_boundary(g, p0, p1, p2, d0, d1, d2):
    """Whether p + t d, 0 < t < 1, meets a boundary triangle of grid ``g`` (:func:`_crosses`)."""
    lo, h, shape = g[0], g[1], g[2]
    fstart, faces, tri = g[7], g[8], g[9]
    n = max(1, int(np.ceil(np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) / h)))     # pieces no longer than a voxel
    for piece in range(n):
        ta, tb = piece / n, (piece + 1) / n
        i0 = max(0, int(np.floor((p0 + min(ta * d0, tb * d0) - lo[0]) / h)))
        i1 = min(shape[0] - 1, int(np.floor((p0 + max(ta * d0, tb * d0) - lo[0]) / h)))
        j0 = max(0, int(np.floor((p1 + min(ta * d1, tb * d1) - lo[1]) / h)))
        j1 = min(shape[1] - 1, int(np.floor((p1 + max(ta * d1, tb * d1) - lo[1]) / h)))
        k0 = max(0, int(np.floor((p2 + min(ta * d2, tb * d2) - lo[2]) / h)))
        k1 = min(shape[2] - 1, int(np.floor((p2 + max(ta * d2, tb * d2) - lo[2]) / h)))
        for vi in range(i0, i1 + 1):
            for vj in range(j0, j1 + 1):
                for vk in range(k0, k1 + 1):
                    v = (vi * shape[1] + vj) * shape[2] + vk
                    for q in range(fstart[v], fstart[v + 1]):
                        if _crosses(tri, faces[q], p0, p1, p2, d0, d1, d2):
                            return True
    return False


@njit(cache=True, nogil=True)
def _locate_many(g, p):
    out = np.empty(p.shape[0], dtype=np.int64)
    for n in range(p.shape[0]):
        out[n] = cell_of(g, p[n, 0], p[n, 1], p[n, 2])
    return out


@njit(cache=True, nogil=True)
def _segments_inside_many(g, a, b):
    out = np.empty(a.shape[0], dtype=np.bool_)
    pair = np.empty((2, 3))
    for n in range(a.shape[0]):
        for c in range(3):
            pair[0, c] = a[n, c]
            pair[1, c] = b[n, c]
        out[n] = segment_inside(g, pair, 0, 1)
    return out


# Entry points from Python take the grid's arrays one by one: numba types a tuple argument in Python on every
# call (~180 us for the eleven arrays), single arrays in C, and the repair calls these once per candidate move.
@njit(cache=True, nogil=True)
def _locate_flat(lo, h, shape, start, cells, origin, inv, fstart, faces, tri, state, p):
    return _locate_many((lo, h, shape, start, cells, origin, inv, fstart, faces, tri, state), p)


@njit(cache=True, nogil=True)
def _contains_flat(lo, h, shape, start, cells, origin, inv, fstart, faces, tri, state, p):
    g = (lo, h, shape, start, cells, origin, inv, fstart, faces, tri, state)
    out = np.empty(p.shape[0], dtype=np.bool_)
    for n in range(p.shape[0]):
        out[n] = point_inside(g, p[n, 0], p[n, 1], p[n, 2])
    return out


@njit(cache=True, nogil=True)
def _segments_inside_flat(lo, h, shape, start, cells, origin, inv, fstart, faces, tri, state, a, b):
    return _segments_inside_many((lo, h, shape, start, cells, origin, inv, fstart, faces, tri, state), a, b)


@njit(cache=True, nogil=True)
def _segments_cross_flat(lo, h, shape, start, cells, origin, inv, fstart, faces, tri, state, a, b):
    g = (lo, h, shape, start, cells, origin, inv, fstart, faces, tri, state)
    out = np.empty(a.shape[0], dtype=np.bool_)
    for n in range(a.shape[0]):
        out[n] = _crosses_boundary(g, a[n, 0], a[n, 1], a[n, 2], b[n, 0] - a[n, 0], b[n, 1] - a[n, 1],
                                   b[n, 2] - a[n, 2])
    return out
