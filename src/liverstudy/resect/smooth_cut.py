"""A clean cut along a set of cells (territories, segments) of a 3D organ: the staircase of the kept cells made a
regular body, its cut faces smoothed, the remnant filled with tetrahedra (gmsh), and every remnant cell mapped to
the healthy cell that holds its centroid.

The kept cells first become a regular body: around every edge or node where the staircase surface touches itself,
the cells of the minority side (kept or removed) join the majority, then the largest face-connected piece is kept
(the surface is then a closed 2-manifold).
Its faces inside the healthy mesh (the cut) are smoothed by Taubin's lambda|mu filter (G. Taubin, "A signal
processing approach to fair surface design", SIGGRAPH 1995), which removes the steps without shrinking; nodes
on the organ's surface stay where they are, so the remnant keeps the healthy surface triangle for triangle.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components

from ..logs import get_logger
from ..mesh.cell_grid import boundary_faces, cell_faces
from ..mesh.domain import Mesh
from ..mesh.generate import MeshingError, fill_surface
from ..mesh.surface import directed_edges
from ..mesh.surface_clean import orient_outward
from ..mesh.surface_intersect import first_intersecting_pair
from .cut import ResectionError
from .remesh import healthy_cells_of

log = get_logger("resect")

TAUBIN_LAMBDA, TAUBIN_MU = 0.5, -0.53
SMOOTHING_ROUNDS = 20       # lambda|mu pairs
REGULARISING_ROUNDS = 20


def regular_cells(mesh: Mesh, cells_removed: np.ndarray) -> np.ndarray:
    """The removed cells (bool per cell) adjusted so that the kept ones form one regular body: around every
    non-manifold edge or node of its surface, the cells of the minority side (kept or removed) join the other
    side, until there is none; then its largest face-connected piece. Deciding by the majority keeps the
    removed volume close to the plan's (filling every such node would grow the remnant round by round)."""
    removed = np.array(cells_removed, bool)
    if removed.all():
        raise ResectionError("the cut removes the whole organ")
    n = len(mesh.points)
    incident = csr_matrix((np.ones(mesh.cells.size), (mesh.cells.ravel(), np.repeat(np.arange(len(mesh.cells)),
                                                                                     mesh.cells.shape[1]))),
                          shape=(n, len(mesh.cells)))
    for _ in range(REGULARISING_ROUNDS):
        bad = _singular_nodes(boundary_faces(mesh.cells[~removed]))
        if len(bad):
            around = incident[bad]
            carve = np.asarray(around @ (~removed)).ravel() <= np.asarray(around @ removed).ravel()
            removed[np.unique(incident[bad[carve]].indices)] = True
            removed[np.unique(incident[bad[~carve]].indices)] = False
        removed |= ~_largest_piece(mesh.cells, ~removed)
        if len(bad) == 0:
            return removed
    raise ResectionError(f"the kept cells do not form a regular body after {REGULARISING_ROUNDS} rounds of "
                         "resolving its non-manifold edges and nodes; set resection.remesh: false (a staircase)")


def _largest_piece(cells: np.ndarray, kept: np.ndarray) -> np.ndarray:
    """kept restricted to its face-connected piece of most cells."""
    idx = np.flatnonzero(kept)
    _, inverse, counts = cell_faces(cells[idx])
    n = len(idx)
    cell_of = np.tile(np.arange(n), cells.shape[1])
    order = np.argsort(inverse, kind="stable")
    shared = counts[inverse[order]] == 2
    pairs = cell_of[order][shared].reshape(-1, 2)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    out = np.zeros_like(kept)
    out[idx[label == np.argmax(np.bincount(label))]] = True
    return out


def _singular_nodes(faces: np.ndarray) -> np.ndarray:
    """Nodes of a triangulated surface where it is not a 2-manifold: on an edge of more than two triangles, or
    with more than one fan of triangles around them."""
    edges = np.sort(directed_edges(faces), axis=1)
    key, inverse, counts = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    bad = set(key[counts > 2].ravel().tolist())
    # wedges (face, corner): two wedges of one node are joined where their faces share an edge of that node
    face = np.tile(np.arange(len(faces)), 3)
    manifold = counts[inverse] == 2
    order = np.argsort(inverse[manifold], kind="stable")
    pair_face = face[manifold][order].reshape(-1, 2)
    pair_edge = key[inverse[manifold][order][::2]]

    def wedge_of(f: np.ndarray, v: np.ndarray) -> np.ndarray:
        corner = np.argmax(faces[f] == v[:, None], axis=1)
        return 3 * f + corner

    a, b = [], []
    for end in (0, 1):
        v = pair_edge[:, end]
        a.append(wedge_of(pair_face[:, 0], v))
        b.append(wedge_of(pair_face[:, 1], v))
    a, b = np.concatenate(a), np.concatenate(b)
    m = 3 * len(faces)
    _, fan = connected_components(coo_matrix((np.ones(len(a)), (a, b)), shape=(m, m)), directed=False)
    node = faces.ravel()
    fans = np.unique(np.stack([node, fan]), axis=1)[0]
    nodes, n_fans = np.unique(fans, return_counts=True)
    bad |= set(nodes[n_fans > 1].tolist())
    return np.array(sorted(bad), np.int64)


def taubin_smoothed(points: np.ndarray, triangles: np.ndarray, fixed: np.ndarray,
                    rounds: int = SMOOTHING_ROUNDS) -> np.ndarray:
    """Points of a surface after ``rounds`` lambda|mu steps of the umbrella operator (mean of the neighbours),
    the ``fixed`` (bool per point) ones unmoved."""
    e = np.unique(np.sort(directed_edges(triangles), axis=1), axis=0)
    n = len(points)
    rows, cols = np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]]
    adj = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)).tocsr()
    degree = np.asarray(adj.sum(axis=1)).ravel()
    free = (~fixed & (degree > 0))[:, None]
    x = np.array(points, float)
    for _ in range(rounds):
        for factor in (TAUBIN_LAMBDA, TAUBIN_MU):
            mean = (adj @ x) / np.maximum(degree, 1)[:, None]
            x = np.where(free, x + factor * (mean - x), x)
    return x


def smoothed_remnant(mesh: Mesh, cells_removed: np.ndarray, rounds: int = SMOOTHING_ROUNDS
                     ) -> tuple[Mesh, np.ndarray, dict]:
    """The remnant of a tetrahedral mesh without the ``cells_removed`` (regularised with regular_cells first),
    with its cut faces smoothed and meshed anew by gmsh; returns (remnant, source cell of every remnant cell
    in the healthy mesh, a record: kept cells' regular set, smoothing rounds used). Where the smoothed cut
    surface would cross itself or gmsh cannot fill it, the rounds are halved until it can (0: the staircase
    itself)."""
    if mesh.dim != 3:
        raise ValueError("a smoothed cut needs a 3D mesh")
    removed = regular_cells(mesh, cells_removed)
    organ_nodes = np.zeros(len(mesh.points), bool)
    organ_nodes[boundary_faces(mesh.cells)] = True
    faces = boundary_faces(mesh.cells[~removed])
    faces, _ = orient_outward(faces, mesh.points, "the remnant's staircase surface")
    used, faces = np.unique(faces, return_inverse=True)
    faces = faces.reshape(-1, 3)
    fixed = organ_nodes[used]
    while True:
        pts = taubin_smoothed(mesh.points[used], faces, fixed, rounds)
        why = "the cut surface crosses itself"
        if first_intersecting_pair(pts, faces) is None:
            try:
                remnant = fill_surface(pts, faces, name="the remnant after the cut")
                break
            except MeshingError as exc:
                why = str(exc)
        if rounds == 0:
            raise ResectionError(f"the remnant along the cut cannot be meshed ({why}); set resection.remesh: "
                                 "false (a staircase of the healthy cells)")
        log.info("%s after %d smoothing rounds: trying %d", why, rounds, rounds // 2)
        rounds //= 2
    return remnant, healthy_cells_of(mesh, remnant), {"regular_removed": removed, "smoothing_rounds": rounds}
