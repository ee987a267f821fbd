"""A user's surface made fit for meshing: one closed, outward-oriented, non-intersecting body.

Segmented surfaces arrive with collapsed triangles, inward or mixed normals, small detached
islands and, sometimes, self-intersections. :func:`prepare_surface` drops triangles with a
repeated vertex, checks the surface is closed and manifold, keeps the largest body (or refuses
more than one, ``domain.keep_components: one``), orients every triangle consistently and
outward, and refuses a self-intersecting surface naming the first crossing pair.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components

from .surface import SurfaceError, check_closed_manifold, enclosed_volume, split_components
from .surface_intersect import first_intersecting_pair

KEEP_COMPONENTS = ("largest", "one")


@dataclass(frozen=True)
class PreparedSurface:
    points: np.ndarray             # (n, 3) mm, only the nodes of the kept body
    triangles: np.ndarray          # (m, 3), outward oriented
    volume: float                  # mm^3, enclosed by the kept body
    degenerate_dropped: int        # triangles with a repeated vertex
    reoriented: int                # triangles whose orientation was flipped
    dropped_volumes: list[float] = field(default_factory=list)   # mm^3, detached bodies not meshed


def orient_outward(triangles: np.ndarray, points: np.ndarray, name: str = "surface") -> tuple[np.ndarray, int]:
    """Triangles of a closed manifold surface, flipped where needed so that every edge is traversed in
    opposite directions by its two triangles and the enclosed volume is positive; and how many were flipped."""
    tris = np.asarray(triangles, np.int64)
    m = len(tris)
    directed = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    owner = np.tile(np.arange(m), 3)
    order = np.lexsort((directed.max(axis=1), directed.min(axis=1)))
    a, b = order[0::2], order[1::2]                      # the two triangles of every edge (closed manifold)
    same = directed[a, 0] == directed[b, 0]             # both traverse the edge the same way: one must flip
    graph = coo_matrix((np.ones(len(a)), (owner[a], owner[b])), shape=(m, m)).tocsr()
    # 1 per consistent shared edge, 3 per inconsistent one: a multiple of 3 means "flip relative to it"
    relation = coo_matrix((1.0 + 2.0 * same, (owner[a], owner[b])), shape=(m, m)).tocsr()
    relation = relation + relation.T
    flip = np.zeros(m, bool)
    n_parts, label = connected_components(graph, directed=False)
    for part in range(n_parts):
        visit, pred = breadth_first_order(graph, int(np.argmax(label == part)), directed=False,
                                          return_predecessors=True)
        later = visit[1:]
        rel = np.asarray(relation[later, pred[later]]).ravel() % 3 == 0
        for t, p, r in zip(later.tolist(), pred[later].tolist(), rel.tolist()):
            flip[t] = flip[p] ^ r
    fixed = np.where(flip[:, None], tris[:, ::-1], tris)
    directed = np.concatenate([fixed[:, [0, 1]], fixed[:, [1, 2]], fixed[:, [2, 0]]])
    if len(np.unique(directed, axis=0)) != len(directed):
        raise SurfaceError(f"{name}: the surface is not orientable (no consistent inside and outside)")
    if enclosed_volume(points, fixed) < 0:
        fixed, flip = fixed[:, ::-1], ~flip
    return fixed, int(flip.sum())


def prepare_surface(points: np.ndarray, triangles: np.ndarray, keep_components: str = "largest",
                    name: str = "surface", check_intersections: bool = True) -> PreparedSurface:
    """One closed, outward-oriented body of a user surface (see the module docstring); SurfaceError naming
    ``name`` and the defect otherwise."""
    if keep_components not in KEEP_COMPONENTS:
        raise SurfaceError(f"domain.keep_components must be one of {', '.join(KEEP_COMPONENTS)}, "
                           f"got {keep_components!r}")
    points = np.asarray(points, float)
    tris = np.asarray(triangles, np.int64)
    collapsed = (tris[:, 0] == tris[:, 1]) | (tris[:, 1] == tris[:, 2]) | (tris[:, 2] == tris[:, 0])
    tris = tris[~collapsed]
    check_closed_manifold(points, tris, name)
    parts = split_components(points, tris)
    dropped = [abs(enclosed_volume(points, tris[t])) for t in parts[1:]]
    if dropped and keep_components == "one":
        raise SurfaceError(f"{name}: {len(parts)} separate closed bodies (volumes "
                           f"{', '.join(f'{abs(enclosed_volume(points, tris[t])):.6g}' for t in parts)} mm^3) "
                           "but domain.keep_components = one")
    used, inverse = np.unique(tris[parts[0]], return_inverse=True)
    points, tris = points[used], inverse.reshape(-1, 3)
    tris, flipped = orient_outward(tris, points, name)
    if check_intersections:
        pair = first_intersecting_pair(points, tris)
        if pair is not None:
            i, j = pair
            raise SurfaceError(f"{name}: the surface intersects itself (triangles {i} and {j} of the kept body "
                               f"cross, near {np.round(points[tris[i]].mean(axis=0), 2).tolist()} mm)")
    return PreparedSurface(points, tris, enclosed_volume(points, tris), int(collapsed.sum()), flipped, dropped)
