"""In-organ (geodesic) distances and a Euclidean embedding of them, for grouping terminals.

In a non-convex organ two terminals close in space may be far apart through the tissue
(the two sides of the notch between the lobes). The initial topology groups terminals in
coordinates where Euclidean distance approximates the in-organ distance: shortest paths
along the mesh edges from ``n_landmarks`` farthest-point landmarks, embedded by landmark
multidimensional scaling (de Silva & Tenenbaum 2004, the landmark variant of Isomap).
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import ConvexHull

from ..mesh.domain import Mesh
from ..mesh.cell_grid import CellGrid


def edge_graph(mesh: Mesh):
    """Sparse symmetric graph of the mesh edges weighted by their length [mm]."""
    c = mesh.cells
    pairs = np.concatenate([c[:, [i, j]] for i in range(c.shape[1]) for j in range(i + 1, c.shape[1])])
    pairs = np.unique(np.sort(pairs, axis=1), axis=0)
    w = np.linalg.norm(mesh.points[pairs[:, 0]] - mesh.points[pairs[:, 1]], axis=1)
    n = len(mesh.points)
    return coo_matrix((w, (pairs[:, 0], pairs[:, 1])), shape=(n, n)).tocsr()


def landmark_distances(mesh: Mesh, n_landmarks: int) -> np.ndarray:
    """(L, n_nodes) in-organ distances from farthest-point landmarks; the first is the node farthest
    from the lowest-index node (deterministic)."""
    graph = edge_graph(mesh)
    d = dijkstra(graph, directed=False, indices=0)
    start = int(np.argmax(d))
    rows = []
    d_min = np.full(len(mesh.points), np.inf)
    node = start
    for _ in range(min(n_landmarks, len(mesh.points))):
        d = dijkstra(graph, directed=False, indices=node)
        if not np.all(np.isfinite(d)):
            raise ValueError("the mesh is not connected")
        rows.append(d)
        d_min = np.minimum(d_min, d)
        node = int(np.argmax(d_min))
    return np.array(rows)


def point_distances(mesh: Mesh, grid: CellGrid, node_distances: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(L, m) in-organ distances of points inside the mesh: through the best vertex of their cell."""
    cell = grid.locate(points)
    if np.any(cell < 0):
        raise ValueError(f"{int(np.sum(cell < 0))} points lie outside the mesh")
    verts = mesh.cells[cell]                                        # (m, 4)
    hop = np.linalg.norm(mesh.points[verts] - points[:, None, : mesh.dim], axis=2)   # (m, 4)
    return np.min(node_distances[:, verts] + hop[None], axis=2)


def landmark_mds(landmark_d: np.ndarray, point_d: np.ndarray, dim: int = 6) -> np.ndarray:
    """(m, k) coordinates of the points whose Euclidean distances approximate ``point_d``.

    landmark_d: (L, L) distances between landmarks; point_d: (L, m). Classical MDS of the
    landmarks, then distance-based triangulation of every point (k <= dim positive eigenvalues).
    """
    sq = landmark_d**2
    n = len(sq)
    centre = np.eye(n) - 1.0 / n
    b = -0.5 * centre @ sq @ centre
    vals, vecs = np.linalg.eigh(b)
    keep = np.argsort(vals)[::-1][:dim]
    keep = keep[vals[keep] > 1e-9 * vals.max()]
    pseudo = vecs[:, keep] / np.sqrt(vals[keep])                   # (L, k)
    return -0.5 * ((point_d**2 - sq.mean(axis=1)[:, None]).T @ pseudo)


def organ_coordinates(mesh: Mesh, grid: CellGrid, points: np.ndarray, n_landmarks: int = 24,
                      dim: int = 6) -> np.ndarray:
    """Embedding coordinates of ``points`` in which straight distances follow the organ."""
    node_d = landmark_distances(mesh, n_landmarks)
    landmark_nodes = np.argmin(node_d, axis=1)
    return landmark_mds(node_d[:, landmark_nodes], point_distances(mesh, grid, node_d, points), dim)


def hull_ratio(mesh: Mesh) -> float:
    """Convex-hull volume over mesh volume: 1 for a convex domain."""
    return float(ConvexHull(mesh.points).volume / mesh.volume())
