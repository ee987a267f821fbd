"""Trees that stay inside the organ: constrained geometry, guarded moves and segments routed through tissue.

Whether a segment is inside is decided exactly (:class:`liverstudy.mesh.cell_grid.CellGrid`:
both ends in a cell, no boundary triangle crossed). The tree build keeps
this invariant at every step instead of repairing it at the end (docs/design.md, "Trees inside
the organ"):

- the global geometry is optimised with an active set: a node whose move would take one of its
  segments outside stays where it was, and the others are optimised again around it;
- any other move (minimum lengths, intersection repair, annealing) is undone where it takes a
  segment outside;
- a segment that is outside from the start (a root trunk across the visceral concavity, a
  first split that a concavity cuts) is routed through the tissue: the shortest path through
  cell and face centroids of the mesh, shortened greedily while it stays inside, becomes a
  chain of degree-2 nodes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ..mesh.cell_grid import CellGrid, cell_faces
from ..mesh.domain import Mesh
from .forest import levels
from .geometry import GeometryResult, optimize_geometry, weighted_length


def outside_segments(x, parent, grid: CellGrid) -> np.ndarray:
    """Distal nodes of the segments that leave the domain."""
    seg = np.flatnonzero(parent >= 0)
    return seg[~grid.segments_inside(x[parent[seg]], x[seg])]


def tree_segments_inside(x, parent, grid: CellGrid, lv=None) -> np.ndarray:
    """:meth:`CellGrid.segments_inside` of the segments (distal nodes ``flatnonzero(parent >= 0)``), found
    from the roots down: a node across a segment that crosses no boundary triangle is on the same side
    as its parent, so only the roots and the far ends of crossing segments are located (the crossing
    test is the cheap part). The same answer except for a node within round-off of the boundary."""
    n = len(parent)
    seg = np.flatnonzero(parent >= 0)
    lv = levels(parent) if lv is None else lv
    cross = np.zeros(n, bool)
    cross[seg] = grid.segments_cross(x[parent[seg]], x[seg])
    node_in = np.zeros(n, bool)
    located = np.concatenate([np.flatnonzero(parent < 0), seg[cross[seg]]])
    node_in[located] = grid.contains(x[located])
    for nodes in lv[1:]:
        same = nodes[~cross[nodes]]
        node_in[same] = node_in[parent[same]]
    return node_in[parent[seg]] & ~cross[seg]


def contained_geometry(x, parent, w, fixed, grid: CellGrid, tol: float, max_iter: int,
                       min_length: float, lv=None, passes: int = 8) -> tuple[GeometryResult, int]:
    """The optimal geometry among positions that take no segment outside that was inside at ``x``.

    Returns the geometry result and the number of nodes held at their start position.
    """
    seg = np.flatnonzero(parent >= 0)
    lv = levels(parent) if lv is None else lv
    was_in = tree_segments_inside(x, parent, grid, lv)
    held = np.asarray(fixed, bool).copy()
    start = x
    for _ in range(passes):
        g = optimize_geometry(start, parent, w, held, tol, max_iter, min_length, lv)
        now_in = tree_segments_inside(g.position, parent, grid, lv)
        broke = seg[was_in & ~now_in]
        if len(broke) == 0:
            return g, int(np.sum(held & ~fixed))
        nodes = np.unique(np.concatenate([broke, parent[broke]]))
        nodes = nodes[~held[nodes]]
        held[nodes] = True
        start = g.position.copy()
        start[nodes] = x[nodes]
    f = weighted_length(x, parent, w, min_length)         # no step taken: the cost where it started
    return GeometryResult(np.array(x, float, copy=True), f, f, g.iterations, False, 0.0), int(np.sum(~fixed))


def undo_outside(x_new, x_old, parent, grid: CellGrid) -> int:
    """Put back (in place) the nodes whose move took a segment outside; returns how many moved back."""
    seg = np.flatnonzero(parent >= 0)
    was_in = grid.segments_inside(x_old[parent[seg]], x_old[seg])
    back = 0
    for _ in range(len(seg)):
        broke = seg[was_in & ~grid.segments_inside(x_new[parent[seg]], x_new[seg])]
        if len(broke) == 0:
            return back
        nodes = np.unique(np.concatenate([broke, parent[broke]]))
        nodes = nodes[np.any(x_new[nodes] != x_old[nodes], axis=1)]
        x_new[nodes] = x_old[nodes]
        back += len(nodes)
    return back


@dataclass(frozen=True)
class TissueGraph:
    """Shortest paths through the mesh: graph nodes are cell centroids (first) and interior face centroids."""

    graph: object
    points: np.ndarray
    n_cells: int

    @classmethod
    def from_mesh(cls, mesh: Mesh) -> "TissueGraph":
        c = mesh.cells
        key, inverse, counts = cell_faces(c)
        owner = np.tile(np.arange(len(c)), c.shape[1])
        interior = counts[inverse] == 2
        face_id = np.cumsum(counts == 2) - 1                       # interior faces numbered 0..
        centroids = mesh.points[c].mean(axis=1)
        face_pts = mesh.points[key[counts == 2]].mean(axis=1)
        cells = owner[interior]
        fnode = len(c) + face_id[inverse[interior]]
        pts = np.vstack([centroids, face_pts])
        w = np.linalg.norm(pts[cells] - pts[fnode], axis=1)
        n = len(pts)
        graph = coo_matrix((w, (cells, fnode)), shape=(n, n)).tocsr()
        return cls(graph, np.pad(pts, ((0, 0), (0, 3 - mesh.dim))), len(c))

    def path(self, grid: CellGrid, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Interior points of a polyline from a to b inside the domain (a, b inside), greedily shortened."""
        ca, cb = grid.locate(np.array([a, b]))
        if ca < 0 or cb < 0:
            raise ValueError("both ends of a routed segment must be inside")
        _, pred = dijkstra(self.graph, directed=False, indices=int(ca), return_predecessors=True)
        chain = [int(cb)]
        while chain[-1] != ca:
            chain.append(int(pred[chain[-1]]))
            if chain[-1] < 0:
                raise ValueError("the mesh is not connected")
        poly = np.vstack([a, self.points[chain[::-1]], b])
        keep, i = [], 0
        while i < len(poly) - 1:
            j = len(poly) - 1
            ends = np.repeat(poly[i][None], j - i, axis=0)
            ok = np.flatnonzero(grid.segments_inside(ends, poly[i + 1: j + 1]))
            j = i + 1 + (int(ok[-1]) if len(ok) else 0)     # the farthest point reachable in a straight line
            if j < len(poly) - 1:
                keep.append(j)
            i = j
        return poly[keep]


def route_segments(x, parent, segs, tissue: TissueGraph, grid: CellGrid):
    """Replace each segment parent[s] -> s of ``segs`` by a polyline through the tissue.

    Returns (x, parent, source): the extended arrays and, for every new node, the distal node
    of the segment it was inserted into.
    """
    xs, parents, source = [x], [parent.copy()], []
    n = len(parent)
    for s in np.asarray(segs, dtype=np.int64).tolist():
        pts = tissue.path(grid, x[parent[s]], x[s])
        if len(pts) == 0:
            continue
        new = n + np.arange(len(pts))
        par = np.concatenate([[parents[0][s]], new[:-1]])
        parents[0][s] = new[-1]
        xs.append(pts)
        parents.append(par)
        source.append(np.full(len(pts), s))
        n += len(pts)
    src = np.concatenate(source) if source else np.zeros(0, np.int64)
    return np.vstack(xs), np.concatenate(parents), src
